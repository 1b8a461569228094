"""Model predictive control over the joint acceleration with joint, rate and acceleration limits.

- :class:`MpcDescription` — the frozen problem (model, horizon, ``Ts``, limits, weights, scaling).
- :class:`LinearMpc` — OSQP on the design model, one workspace, warm-started (``"mpc"``).
- :class:`LtvMpc` — the same QP re-linearised along the predicted joint trajectory (``"mpc-ltv"``).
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
from .description import KINDS, MotorLimits, MpcDescription
from .linear import LinearMpc
from .ltv import LtvMpc
from .nmpc import Nmpc

__all__ = [
    "FALLBACK_KINDS", "KINDS", "LinearMpc", "LtvMpc", "MotorLimits", "MpcController", "MpcDescription", "Nmpc",
    "Plan", "SaturatedLqr", "VibrationLaw", "build_controller",
]


def build_controller(kind: str, description: MpcDescription, **options: Any) -> MpcController:
    """Build the controller ``kind`` (``"mpc"``, ``"mpc-ltv"`` or ``"nmpc"``) from a description.

    ``options`` go to the controller's constructor (e.g. ``osqp_settings``, ``iterations``, ``solver``).
    """
    from ..errors import InputError

    classes = {"mpc": LinearMpc, "mpc-ltv": LtvMpc, "nmpc": Nmpc}
    if kind not in classes:
        raise InputError(f"controller = {kind!r}: expected one of {list(KINDS)}")
    return classes[kind](description, **options)
