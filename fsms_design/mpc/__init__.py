"""Model predictive control over the joint acceleration with joint, rate and acceleration limits.

- :class:`MpcDescription` — the frozen problem (model, horizon, ``Ts``, limits, weights, scaling).
- :class:`DenseMpc` — the design-model QP condensed into the N inputs, DAQP (dual active set),
  one workspace, warm-started (``"mpc"`` with ``[mpc] solver = "dense"``, or ``"auto"`` and N ≤ 200).
- :class:`LinearMpc` — the same QP in sparse form, one OSQP workspace, warm-started (``"mpc"``
  with ``solver = "osqp"``, or ``"auto"`` and longer horizons).
- :class:`DenseLtvMpc`, :class:`LtvMpc` — the same QPs re-linearised along the predicted joint
  trajectory (``"mpc-ltv"``, the solver picked the same way).
- :class:`Nmpc` — CasADi multiple shooting on the nonlinear model, IPOPT or SQP (``"nmpc"``).
- :class:`SaturatedLqr` — the unconstrained LQR of the same weights (fallback and reference).

All controllers implement the :class:`VibrationLaw` protocol (``reset``, ``command(x_hat, t)``,
``n_states``) and report :meth:`MpcController.stats`; the simulator (:mod:`fsms_design.sim`)
closes them in the realistic loop or, with ``ideal=True``, around the nonlinear accel-driven
model with ideal feedback (the sampled ideal loop, from an explicit ``initial_state``);
:mod:`.speed` times the steps for the benchmark.
"""

from __future__ import annotations

from typing import Any

from ..controller import VibrationLaw
from .controller import FALLBACK_KINDS, MpcController, Plan, SaturatedLqr
from .dense import DenseMpc, dense_selected
from .description import KINDS, MotorLimits, MpcDescription
from .linear import LinearMpc
from .ltv import DenseLtvMpc, LtvMpc
from .nmpc import Nmpc

__all__ = [
    "FALLBACK_KINDS", "KINDS", "DenseLtvMpc", "DenseMpc", "LinearMpc", "LtvMpc", "MotorLimits", "MpcController",
    "MpcDescription", "Nmpc", "Plan", "SaturatedLqr", "VibrationLaw", "build_controller", "dense_selected",
]


def build_controller(kind: str, description: MpcDescription, **options: Any) -> MpcController:
    """Build the controller ``kind`` (``"mpc"``, ``"mpc-ltv"`` or ``"nmpc"``) from a description.

    The linear and LTV MPC use the condensed QP (DAQP) or the sparse one (OSQP) as the
    description's ``[mpc] solver`` says (:func:`dense_selected`).  ``options`` go to the
    controller's constructor (e.g. ``daqp_settings``/``osqp_settings``, ``iterations``, ``solver``).
    """
    from ..errors import InputError

    if kind not in KINDS:
        raise InputError(f"controller = {kind!r}: expected one of {list(KINDS)}")
    if kind == "nmpc":
        return Nmpc(description, **options)
    dense = dense_selected(description)
    if kind == "mpc":
        return (DenseMpc if dense else LinearMpc)(description, **options)
    return (DenseLtvMpc if dense else LtvMpc)(description, **options)
