"""The MPC problem description: the design model at the home angle, the ``[mpc]`` settings and what they imply.

An :class:`MpcDescription` is a frozen, validated statement of the problem.  Controllers
(:mod:`.linear`, :mod:`.ltv`, :mod:`.nmpc`) are built from it once; nothing in it changes
while they run.

Problem (design model of docs/model.rst, input ``u = ddq_r``)
-------------------------------------------------------------
The plant is the design linearisation at the home angle ``q_r0`` (``linearize(model, q_r0,
"design")``): the joint is a double integrator of ``u`` and the beam obeys
``M_ff ddq_f + B_f dq_f + K_ff q_f = −M_fr(q_r0) u`` (Eqs. 22–24 with Eq. 16 at ``q_r0``).
It is discretised exactly with a zero-order hold on the input at ``Ts``
(:func:`~fsms_design.numerics.zoh`, ``expm`` of the augmented matrix).  Every controller
minimises, over the horizon ``N``, the stage cost of :mod:`.weights` plus the DARE terminal
cost, in the scaled coordinates of :mod:`.scaling`, subject to the hard input limit
``|u| ≤ a_max`` of :mod:`.limits` and the soft constraints of :mod:`.soft`.

Settings
--------
Every number a user sets is a key of the rig's ``[mpc]`` section, :class:`fsms_design.config.Mpc`
(one definition: unit, range and description there; ``settings`` here).  How they enter:
``horizon`` ``N`` and ``sample_time`` ``Ts`` (a faster loop holds the last move between MPC
samples); ``joint_limit``, ``rate_limit`` and ``tip_limit`` the soft stops; ``accel_limit`` the
hard input bound; ``torque_margin`` the torque reserve of the derived limits; the weights
``beam_weight``, ``joint_weight``, ``rate_weight`` and ``effort_weight`` (or ``damping_target``,
which picks it); ``deflection_scale`` the reference pluck of the scaling; ``slack_l1`` and
``slack_l2`` the exact penalty.  Absent optional keys are derived here: rate and acceleration
limits from the motor, the effort weight from ``damping_target``, the reference deflection as
1 % of the beam length.  Only what is not a rig setting is a field of its own: the model,
the home angle ``q_r0`` and the switch ``amplifier_limits``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import Check, Mpc, build_section, check_fields, setting
from ..errors import ConfigError, InputError
from ..frozen import readonly
from ..linearize import LinearModel, linearize
from ..model import FsmsModel, equilibrium
from ..numerics import zoh
from . import scaling, soft, weights
from .limits import MotorLimits, motor_limits

Array = NDArray[np.float64]

#: Controller kinds and the module that builds them.
KINDS: tuple[str, ...] = ("mpc", "mpc-ltv", "nmpc")

#: Home angles away from the singular ``cos q_r = 0`` (further limited by the joint stops).
HOME_ANGLE = Check(low=-math.pi / 2, high=math.pi / 2, low_open=True, high_open=True)

#: Fields of the description that are not ``[mpc]`` settings.
OWN_FIELDS = ("q_r0", "amplifier_limits")


def mpc_settings(base: Mpc, overrides: Mapping[str, Any]) -> Mpc:
    """``base`` with ``overrides`` on top, checked like the ``[mpc]`` section of a file.

    ``None`` for an optional key means absent (derived); errors name ``mpc.<key>``.
    """
    optional = {f.name for f in fields(Mpc) if f.metadata.get("optional")}
    data = {**asdict(base), **overrides}
    return build_section("mpc", Mpc, {k: v for k, v in data.items() if v is not None or k not in optional})


def _require_model(model: Any) -> FsmsModel:
    if not isinstance(model, FsmsModel):
        raise InputError(f"model = {model!r}: expected an FsmsModel")
    return model


@dataclass(frozen=True)
class MpcDescription:
    """A frozen, validated MPC problem (see the module docstring for the formulation).

    Parameters
    ----------
    model
        The nonlinear model (any ``n``); the linear MPC uses its design linearisation at ``q_r0``.
    settings
        The ``[mpc]`` settings (checked again here); :meth:`from_rig` takes the rig's.
    q_r0
        Home joint angle: linearisation point and target of the joint return [rad].
    amplifier_limits
        Soft limits on the quasi-static armature voltage (and current, if the motor has a
        current limit) the demanded motion needs, including the beam's reaction torque
        (:func:`~fsms_design.mpc.soft.soft_function`); ``False`` leaves only the state limits
        (a formulation switch for checks, not a rig setting).
    """

    model: FsmsModel
    settings: Mpc
    q_r0: float = setting("rad", HOME_ANGLE, "home joint angle q_r0", default=0.0)
    amplifier_limits: bool = True

    @classmethod
    def from_rig(cls, model: FsmsModel, **overrides: Any) -> MpcDescription:
        """The description from the rig's ``[mpc]`` section, with ``overrides`` on top.

        ``overrides`` are ``[mpc]`` keys (checked like a file: an error names ``mpc.<key>``)
        and the description's own ``q_r0`` and ``amplifier_limits``.  Absent optional keys
        stay ``None`` (derived here: motor limits, effort weight, scale).
        """
        own = {k: overrides.pop(k) for k in OWN_FIELDS if k in overrides}
        return cls(_require_model(model), mpc_settings(model.rig.mpc, overrides), **own)

    def with_values(self, **kw: Any) -> MpcDescription:
        """A copy with some settings (or ``q_r0``, ``amplifier_limits``) replaced, validated again."""
        own = {k: kw.pop(k, getattr(self, k)) for k in OWN_FIELDS}
        return MpcDescription(self.model, mpc_settings(self.settings, kw), **own)

    def __post_init__(self) -> None:
        _require_model(self.model)
        if not isinstance(self.settings, Mpc):
            raise InputError(f"settings = {self.settings!r}: expected the [mpc] settings (fsms_design.config.Mpc)")
        check_fields(self.settings, "mpc.")
        check_fields(self, "mpc.")
        if not isinstance(self.amplifier_limits, bool):
            raise ConfigError("mpc.amplifier_limits", self.amplifier_limits, "true or false")
        st = self.settings
        if abs(self.q_r0) >= st.joint_limit:
            raise ConfigError("mpc.q_r0", self.q_r0, f"a home angle inside the joint limit ±{st.joint_limit:g} rad")
        if st.joint_weight + st.beam_weight <= 0.0:
            raise ConfigError("mpc.beam_weight", st.beam_weight, "a positive weight (or a positive joint_weight)")
        self.motor_limits  # noqa: B018 - validate the derived limits now
        omega1 = float(self.model.locked_modes[0][0])
        if omega1 * st.sample_time >= math.pi:
            raise ConfigError("mpc.sample_time", st.sample_time,
                              f"a sample time below the first mode's Nyquist limit pi/omega_1 = "
                              f"{math.pi / omega1:.4g} s")
        if st.effort_weight is None:
            self.effort_weight_value  # noqa: B018 - fail now if the damping target is out of reach

    # ------------------------------------------------------------------ derived limits
    @cached_property
    def motor_limits(self) -> MotorLimits:
        """Joint rate and acceleration limits from the motor and amplifier (:func:`~.limits.motor_limits`)."""
        return motor_limits(self.model, self.settings)

    @property
    def n(self) -> int:
        """Number of assumed modes."""
        return self.model.n

    @property
    def nx(self) -> int:
        """State dimension ``2n + 2``."""
        return 2 * self.model.n + 2

    @property
    def rate_limit_value(self) -> float:
        """Joint rate limit in use [rad/s]."""
        return self.motor_limits.rate_limit

    @property
    def accel_limit_value(self) -> float:
        """Joint acceleration limit in use [rad/s²] (hard input bound)."""
        given = self.settings.accel_limit
        return self.motor_limits.accel_limit if given is None else float(given)

    @property
    def deflection_scale_value(self) -> float:
        """Reference tip deflection [m]."""
        given = self.settings.deflection_scale
        return 0.01 * self.model.rig.beam.length if given is None else float(given)

    @cached_property
    def energy_scale(self) -> float:
        """``E_ref`` [J], see :func:`~.scaling.rest_energy_scale`."""
        return scaling.rest_energy_scale(self.model, self.deflection_scale_value)

    @cached_property
    def x_eq(self) -> Array:
        """Rest state at the home angle."""
        return readonly(equilibrium(self.n, self.q_r0))

    # ------------------------------------------------------------------ scaling
    @property
    def limit_scales(self) -> tuple[float, float, float]:
        """The limits ``(q_lim, dq_lim, a_max)`` as variable scales (where the LQR's poles are computed)."""
        return self.settings.joint_limit, self.rate_limit_value, self.accel_limit_value

    def problem_for(self, scales: tuple[float, float, float], r: float) -> tuple[Array, Array, Array, float]:
        """Scaled ``(A_d, B_d, Q, R)`` for variable scales ``(σ_q, σ_dq, σ_u)`` and effort weight ``r``.

        The cost is fixed in physical terms (:mod:`.weights`); in scaled variables its weights
        are ``w_joint (σ_q/q_lim)²``, ``w_rate (σ_dq/dq_lim)²``, ``w_beam`` and ``r (σ_u/a_max)²``.
        """
        sq, sdq, su = scales
        s, t = scaling.modal_scaling(self.model, self.energy_scale, sq, sdq)
        ad, bd = self._discrete_design
        q, rs = weights.scaled_weights(self.settings, self.n, scales, self.rate_limit_value,
                                       self.accel_limit_value, r)
        return s @ ad @ t, s @ bd * su, q, rs

    @cached_property
    def variable_scales(self) -> tuple[float, float, float]:
        """Scales ``(σ_q, σ_dq, σ_u)`` [rad, rad/s, rad/s²]: expected magnitudes (:func:`~.scaling.variable_scales`)."""
        return scaling.variable_scales(self)

    @cached_property
    def _scalings(self) -> tuple[Array, Array]:
        sq, sdq, _ = self.variable_scales
        s, t = scaling.modal_scaling(self.model, self.energy_scale, sq, sdq)
        return readonly(s), readonly(t)

    @property
    def scaling(self) -> Array:
        """``S`` with ``s = S (x − x_eq)`` (:mod:`.scaling`), (nx, nx)."""
        return self._scalings[0]

    @property
    def unscaling(self) -> Array:
        """``S⁻¹`` (exact, from the modal blocks: ``(Φ^T M_ff)⁻¹ = Φ``)."""
        return self._scalings[1]

    @property
    def input_scale(self) -> float:
        """``σ_u`` [rad/s²]: the scaled input is ``v = u / σ_u``."""
        return self.variable_scales[2]

    @property
    def input_bound(self) -> float:
        """Hard bound on the scaled input, ``|v| ≤ a_max / σ_u``."""
        return self.accel_limit_value / self.input_scale

    def to_scaled(self, x: ArrayLike) -> Array:
        """``s = S (x − x_eq)`` for states ``(..., nx)``."""
        return (np.asarray(x, float) - self.x_eq) @ self.scaling.T

    def to_physical(self, s: ArrayLike) -> Array:
        """``x = x_eq + S⁻¹ s`` for scaled states ``(..., nx)``."""
        return self.x_eq + np.asarray(s, float) @ self.unscaling.T

    # ------------------------------------------------------------------ model and cost
    @cached_property
    def design_model(self) -> LinearModel:
        """``linearize(model, q_r0, "design")``."""
        return linearize(self.model, self.q_r0, "design")

    @cached_property
    def _discrete_design(self) -> tuple[Array, Array]:
        ad, bd, _ = zoh(self.design_model.A, self.design_model.B, self.settings.sample_time)
        return readonly(ad), readonly(bd)

    @cached_property
    def _problem(self) -> tuple[Array, Array, Array, float]:
        a, b, q, r = self.problem_for(self.variable_scales, self.effort_weight_value)
        return readonly(a), readonly(b), readonly(q), r

    @cached_property
    def scaled_model(self) -> LinearModel:
        """ZOH-discretised design model in scaled coordinates, ``s⁺ = A s + B v`` (``sample_time`` = ``Ts``)."""
        return scaling.scaled_linear_model(self, self._problem[0], self._problem[1])

    @property
    def stage_weights(self) -> tuple[Array, float]:
        """Diagonal stage weight ``Q`` (nx, nx) on ``s`` and ``R`` on ``v`` (:mod:`.weights`)."""
        return self._problem[2], self._problem[3]

    @cached_property
    def effort_weight_value(self) -> float:
        """Effort weight in use: given, or tuned to ``damping_target`` (:func:`~.weights.effort_weight`)."""
        given = self.settings.effort_weight
        return weights.effort_weight(self) if given is None else float(given)

    @cached_property
    def terminal_weight(self) -> Array:
        """DARE solution ``P`` of the scaled model with the stage weights (terminal cost)."""
        a, b, q, r = self._problem
        return readonly(weights.dare(a, b, q, r))

    @cached_property
    def lqr_gain(self) -> Array:
        """Unconstrained discrete LQR gain ``K`` (scaled, ``v = −K s``) of the same weights, (1, nx)."""
        a, b, _, r = self._problem
        return readonly(weights.lqr_gain(a, b, self.terminal_weight, r))

    @property
    def lqr_gain_physical(self) -> Array:
        """The same LQR in physical units: ``u = −K (x − x_eq)`` with ``K = σ_u K_s S``, (nx,)."""
        return self.input_scale * (self.lqr_gain @ self.scaling)[0]

    def lqr_v(self, s: ArrayLike) -> float:
        """Saturated LQR move in scaled units for scaled state ``s``."""
        v = -float((self.lqr_gain @ np.asarray(s, float))[0])
        return float(np.clip(v, -self.input_bound, self.input_bound))

    def lqr_command(self, x: ArrayLike) -> float:
        """Saturated LQR joint acceleration for state ``x`` [rad/s²] (the last fallback)."""
        return self.lqr_v(self.to_scaled(x)) * self.input_scale

    def stage_cost(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Stage cost ℓ of states ``(..., nx)`` and inputs ``(...)`` [rad/s²], without slacks."""
        s = self.to_scaled(x)
        q, r = self.stage_weights
        v = np.asarray(u, float) / self.input_scale
        return np.einsum("...i,ij,...j->...", s, q, s) + r * v**2

    def closed_loop_cost(self, x: ArrayLike, u: ArrayLike) -> float:
        """Closed-loop cost of a trajectory sampled at ``Ts``: Σ ℓ + slack_l1 Σ viol + slack_l2 Σ viol².

        The violations are charged with the base weights (not the state-dependent ``ρ₁``), so
        the metric is the same for every controller and every trajectory.

        Parameters
        ----------
        x
            States ``(K, nx)`` at the MPC samples.
        u
            Inputs ``(K,)`` applied over each sample [rad/s²].
        """
        x = np.asarray(x, float)
        viol = self.violations(x, u)
        st = self.settings
        return float(np.sum(self.stage_cost(x, u)) + st.slack_l1 * viol.sum() + st.slack_l2 * (viol**2).sum())

    # ------------------------------------------------------------------ soft constraints (see .soft)
    @property
    def soft_names(self) -> tuple[str, ...]:
        """Names of the soft constraints, in the order of :attr:`soft_function`'s outputs."""
        return soft.soft_names(self)

    @property
    def soft_mixed(self) -> Array:
        """Which soft constraints depend on the input (voltage, current): applied at ``k = 0..N−1``.

        The state-only ones (joint, rate, tip) apply to the predicted states ``k = 1..N``.
        """
        return np.array([nm in soft.MIXED for nm in self.soft_names])

    @cached_property
    def soft_function(self) -> ca.Function:
        """CasADi ``y(x, u)``: every soft-constrained output over its limit (:func:`~.soft.soft_function`)."""
        return soft.soft_function(self)

    @cached_property
    def soft_jacobian(self) -> ca.Function:
        """CasADi ``(y, ∂y/∂x, ∂y/∂u)`` of :attr:`soft_function`."""
        return soft.soft_jacobian(self)

    def soft_linear(self, xbar: ArrayLike, ubar: float) -> tuple[Array, Array, Array]:
        """Soft outputs linearised at ``(x̄, ū)`` in scaled coordinates, ``(C, D, y₀)`` (:func:`~.soft.soft_linear`)."""
        return soft.soft_linear(self, xbar, ubar)

    @cached_property
    def soft_rows(self) -> tuple[Array, Array, Array, Array]:
        """LTI soft-constraint rows at ``(x_eq, 0)``: ``lb ≤ C s + D v ≤ ub`` (``y₀`` moved into the bounds)."""
        c, d, lb, ub = soft.lti_soft_rows(self)
        return readonly(c), readonly(d), readonly(lb), readonly(ub)

    def violations(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Violation of each soft constraint (fraction of its limit) at states ``(K, nx)`` and inputs ``(K,)``."""
        return soft.violations(self, x, u)

    def slack_weight(self, s0: ArrayLike) -> float:
        """L1 exact-penalty weight ``ρ₁ = slack_l1 · max(1, s0ᵀ P s0)`` for scaled state ``s0``."""
        return soft.slack_weight(self.settings.slack_l1, self.terminal_weight, s0)

    def describe(self) -> dict[str, Any]:
        """Every setting, the own fields and the derived limits as plain values (for JSON output and reports)."""
        out: dict[str, Any] = {**asdict(self.settings), "q_r0": self.q_r0, "amplifier_limits": self.amplifier_limits}
        out.update(
            n=self.n,
            rate_limit_used=self.rate_limit_value,
            accel_limit_used=self.accel_limit_value,
            variable_scales=dict(zip(("joint_rad", "rate_rad_s", "input_rad_s2"), self.variable_scales, strict=True)),
            deflection_scale_used=self.deflection_scale_value,
            energy_scale_j=self.energy_scale,
            peak_joint_torque_nm=self.motor_limits.torque,
        )
        return out
