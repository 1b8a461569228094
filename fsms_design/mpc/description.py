"""The MPC problem description: model, horizon, sample time, limits, weights and scaling.

An :class:`MpcDescription` is a frozen, validated statement of the problem.  Controllers
(:mod:`.linear`, :mod:`.ltv`, :mod:`.nmpc`) are built from it once; nothing in it changes
while they run.

Problem (design model of DESIGN.md, input ``u = ddq_r``)
--------------------------------------------------------
The plant is the design linearisation at the home angle ``q_r0`` (``linearize(model, q_r0,
"design")``): the joint is a double integrator of ``u`` and the beam obeys
``M_ff ddq_f + B_f dq_f + K_ff q_f = −M_fr(q_r0) u`` (Eqs. 22–24 with Eq. 16 at ``q_r0``).
It is discretised exactly with a zero-order hold on the input at ``Ts``
(:func:`~fsms_design.numerics.zoh`, ``expm`` of the augmented matrix).

Scaled coordinates (why and how)
--------------------------------
The raw state is badly scaled: modal coordinates are ~1e-3 m while the joint angle is
~1 rad, and the beam frequencies span 15..2000 rad/s, so ``dq_f`` entries are up to 1e3
times the ``q_f`` ones.  A QP written in them is ill conditioned and OSQP hits its
iteration limit.  Every controller works in

    s = S (x − x_eq(q_r0)),   v = u / σ_u,

where ``S`` maps, block by block,

- ``q_r − q_r0``        → ``/ σ_q``,
- ``dq_r``              → ``/ σ_dq``,
- ``q_f, dq_f``         → modal energy coordinates ``(ω_k η_k, dη_k) / sqrt(2 E_ref)`` with
  ``η = Φ^T M_ff q_f`` (``Φ`` the mass-normalised locked modes, ``Φ^T M_ff Φ = I``,
  ``Φ^T K_ff Φ = diag(ω²)``),

``E_ref`` is the strain energy of a reference pluck (a static tip deflection
``deflection_scale`` made by a tip force), and ``(σ_q, σ_dq, σ_u)`` are the expected
magnitudes of the joint angle, rate and acceleration for that pluck: the peaks of the
unconstrained LQR of the same weights, kept within ``[0.1, 1]`` of the limits
(:attr:`MpcDescription.variable_scales`).  The beam's modal energy
``E = ½ dq_f^T M_ff dq_f + ½ q_f^T K_ff q_f`` is then exactly ``E_ref · |s_beam|²`` and
every entry of ``s`` and ``v`` is O(1) for a disturbance of the reference size.  (Scaling
the joint and input by their *limits* instead fails on rigs whose limits are far above what
the beam needs — a slow beam under a strong motor leaves the relevant motion at ~1e-3 and
the effort weight at ~1e6; OSQP then stalls.)  In these coordinates the linear prediction
model is block diagonal (joint block plus one 2×2 block per mode, coupled only through
``v``): ``Φ`` decouples ``M_ff``, ``K_ff`` and ``B_f`` (``B_f`` is built from ``Φ``, see
:mod:`fsms_design.model`).

Cost (per sample, defined in physical terms)
--------------------------------------------
    ℓ(x, u) = w_beam · E/E_ref + w_joint · ((q_r − q_r0)/q_lim)² + w_rate · (dq_r/dq_lim)²
              + w_effort · (u/a_max)²

summed over ``k = 0..N−1`` (in the scaled variables the weights become ``w (σ/limit)²``),
plus the terminal cost ``s_N^T P s_N`` with ``P`` the solution
of the discrete algebraic Riccati equation (``scipy.linalg.solve_discrete_are``) of the same
weights, plus the exact penalty ``ρ₁ Σ e + ρ₂ Σ e²`` of the soft-constraint slacks ``e``.

Constraints
-----------
Hard, on the input: ``|u| ≤ a_max`` (see :meth:`MpcDescription.accel_limit_value`).
Soft, on the predicted states ``k = 1..N`` (with slacks ``e ≥ 0``, so the problem is
feasible from any measured state): ``|q_r| ≤ joint_limit`` (absolute stops, symmetric
about zero), ``|dq_r| ≤ rate_limit``, and optionally ``|w_tip| ≤ tip_limit``; soft on each
planned move ``k = 0..N−1``: the quasi-static armature voltage (and current) the move
needs, including the beam's reaction torque (:attr:`MpcDescription.soft_function`).  All
are normalised by their limits; the QP controllers linearise them (the LTI one at rest,
the LTV one along the predicted trajectory), the NMPC uses them as they are.  The L1
weight is an exact penalty: when the hard-constrained problem is feasible and the
weight exceeds the largest multiplier of those constraints, the soft problem has the
same solution with zero slacks.  The multipliers grow with the disturbance: they scale
with the optimal cost, which is at least ``V(ŝ) = ŝᵀ P ŝ`` (the unconstrained optimum).
Measured in closed loop on four rigs (unitau and the heavy, stiff and point-mass-link
non-preset rigs of the tests), n = 2, joint limits 0.05..0.3 rad and plucks 0.02..0.2 m,
the multipliers of problems solved with zero slack stayed below ``0.5 · max(1, V(ŝ))`` in
all but one case (``1.4 · max(1, V(ŝ))``, point-mass link).  The L1 weight is therefore set
at every step to

    ρ₁(ŝ) = slack_l1 · max(1, V(ŝ)),   slack_l1 = 10 by default (≥ 7× the largest seen),

which keeps it exact for any disturbance size without making small problems stiff
(:meth:`MpcDescription.slack_weight`; the tests check the multipliers against it).

Proposed configuration keys
---------------------------
Each field below maps to a key ``mpc.<field>`` of a future ``[mpc]`` TOML section, with
the same unit and range check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigError, DesignError, InputError
from ..frozen import readonly
from ..linearize import LinearModel, linearize
from ..model import FsmsModel, equilibrium
from ..numerics import pluck_state, tip_compliance, zoh
from ..plant import drive_voltage

Array = NDArray[np.float64]

#: Lower bound of the variable scales as a fraction of their limits (see ``variable_scales``).
SCALE_FLOOR = 0.1

#: Controller kinds and the module that builds them.
KINDS: tuple[str, ...] = ("mpc", "mpc-ltv", "nmpc")


def _meta(unit: str, low: float | None, high: float | None, doc: str, *, integer: bool = False,
          low_open: bool = True, high_open: bool = False) -> dict[str, Any]:
    return {"unit": unit, "low": low, "high": high, "doc": doc, "integer": integer,
            "low_open": low_open, "high_open": high_open}


def _fld(default: Any, unit: str, low: float | None, high: float | None, doc: str, **kw: Any) -> Any:
    return field(default=default, metadata=_meta(unit, low, high, doc, **kw))


def rest_energy_scale(model: FsmsModel, deflection: float) -> float:
    """Strain energy of a static tip deflection ``deflection`` made by a tip force [J].

    ``q_f = K_ff⁻¹ φ(L) F`` gives ``w = φ^T K_ff⁻¹ φ F``, hence ``V = ½ w² / (φ^T K_ff⁻¹ φ)``.
    """
    return 0.5 * deflection**2 / tip_compliance(model)


@dataclass(frozen=True)
class MotorLimits:
    """Joint-side actuator limits derived from the DC motor and the amplifier.

    Attributes
    ----------
    rate_limit
        Joint rate limit used [rad/s].
    no_load_rate
        ``V / (K_e n_m)``: the joint rate at which the back-emf uses the whole supply [rad/s].
    current
        Current available at the rate limit, ``min((V − K_e n_m ω_max)/R_a, I_max)`` [A].
    torque
        Peak joint torque at the rate limit, ``n_m K_t · current`` [N m].
    accel_limit
        ``((1 − margin) · torque − B_r ω_max − τ_c) / M_rr`` [rad/s²].
    """

    rate_limit: float
    no_load_rate: float
    current: float
    torque: float
    accel_limit: float


@dataclass(frozen=True)
class MpcDescription:
    """A frozen, validated MPC problem (see the module docstring for the formulation).

    Parameters
    ----------
    model
        The nonlinear model (any ``n``); the linear MPC uses its design linearisation at ``q_r0``.
    q_r0
        Home joint angle: linearisation point and target of the joint return [rad].
    horizon
        Prediction horizon ``N`` [samples].
    sample_time
        MPC sample time ``Ts`` [s]; a faster loop holds the last move between MPC samples.
    joint_limit
        Joint stops ``|q_r| ≤ joint_limit`` (soft) [rad]; default π/4 keeps at least
        ``cos(π/4) ≈ 71 %`` of the coupling ``M_rf`` (Eq. 16) and stays far from ``cos q_r = 0``.
    rate_limit
        ``|dq_r| ≤ rate_limit`` (soft) [rad/s]; ``None``: half the usable joint rate
        (:func:`usable_joint_rate`: the no-load rate ``V/(K_e n_m)`` lowered by the joint
        friction and the torque reserve), which leaves at least half the torque at rest for
        acceleration.
    accel_limit
        ``|u| ≤ accel_limit`` (hard) [rad/s²]; ``None``: derived from the motor (:attr:`motor_limits`).
    torque_margin
        Fraction of the peak torque kept in reserve for the beam's reaction ``M_rf ddq_f``
        and the servo's corrections when deriving ``accel_limit`` [1].
    tip_limit
        Optional ``|w_tip| ≤ tip_limit`` (soft) [m]; ``None``: no tip constraint.
    amplifier_limits
        Soft limits on the quasi-static armature voltage (and current, if the motor has a
        current limit) the demanded motion needs, including the beam's reaction torque
        (:attr:`soft_function`).
    beam_weight, joint_weight, rate_weight, effort_weight
        Stage-cost weights on ``E/E_ref``, ``((q_r − q_r0)/joint_limit)²``, ``(dq_r/rate_limit)²``
        and ``(u/accel_limit)²`` [1].  ``effort_weight=None`` picks it so that the unconstrained
        LQR of these weights (:attr:`lqr_gain`) damps the first mode with ``damping_target``.
    damping_target
        First-mode damping ratio that fixes a default ``effort_weight`` [1]; this makes the
        default aggressiveness independent of the rig's motor (``a_max``) and beam.
    deflection_scale
        Reference tip deflection defining ``E_ref`` [m]; ``None``: 1 % of the beam length.
    slack_l1, slack_l2
        Exact-penalty weights on the scaled slacks [1]: the L1 weight is
        ``slack_l1 · max(1, ŝᵀPŝ)`` (module docstring), the quadratic one ``slack_l2``.
    """

    model: FsmsModel
    q_r0: float = _fld(0.0, "rad", -math.pi / 2, math.pi / 2, "home joint angle q_r0", high_open=True)
    horizon: int = _fld(50, "1", 1, 2000, "prediction horizon N", integer=True, low_open=False)
    sample_time: float = _fld(0.01, "s", 0.0, 1.0, "MPC sample time Ts")
    joint_limit: float = _fld(math.pi / 4, "rad", 0.0, math.pi / 2, "joint stops |q_r| <= limit",
                              high_open=True)
    rate_limit: float | None = _fld(None, "rad/s", 0.0, None, "joint rate limit (default half the usable rate)")
    accel_limit: float | None = _fld(None, "rad/s^2", 0.0, None, "joint acceleration limit (default: motor)")
    torque_margin: float = _fld(0.1, "1", 0.0, 1.0, "torque reserve fraction", low_open=False,
                                high_open=True)
    tip_limit: float | None = _fld(None, "m", 0.0, None, "tip deflection limit (default none)")
    amplifier_limits: bool = field(default=True, metadata={"doc": "soft limits on armature voltage and current"})
    beam_weight: float = _fld(1.0, "1", 0.0, None, "weight on beam energy E/E_ref", low_open=False)
    joint_weight: float = _fld(1.0, "1", 0.0, None, "weight on ((q_r-q_r0)/joint_limit)^2", low_open=False)
    rate_weight: float = _fld(0.1, "1", 0.0, None, "weight on (dq_r/rate_limit)^2", low_open=False)
    effort_weight: float | None = _fld(None, "1", 0.0, None, "weight on (u/accel_limit)^2 (default: damping_target)")
    damping_target: float = _fld(0.1, "1", 0.0, 1.0, "first-mode damping ratio of the unconstrained LQR",
                                 high_open=True)
    deflection_scale: float | None = _fld(None, "m", 0.0, None, "reference tip deflection of E_ref")
    slack_l1: float = _fld(10.0, "1", 0.0, None, "L1 exact-penalty weight on slacks, per unit of max(1, V(s))")
    slack_l2: float = _fld(1.0e2, "1", 0.0, None, "quadratic weight on slacks", low_open=False)

    @classmethod
    def from_rig(cls, model: FsmsModel, **overrides: Any) -> MpcDescription:
        """The description from the rig's ``[mpc]`` section, with ``overrides`` on top.

        Absent optional keys stay ``None`` (derived here: motor limits, effort weight, scale).
        """
        from dataclasses import asdict

        kw = asdict(model.rig.mpc)
        kw.update(overrides)
        return cls(model, **kw)

    def __post_init__(self) -> None:
        if not isinstance(self.model, FsmsModel):
            raise InputError(f"model = {self.model!r}: expected an FsmsModel")
        for f in fields(self):
            if f.name == "model":
                continue
            if f.name == "amplifier_limits":
                if not isinstance(self.amplifier_limits, bool):
                    raise ConfigError("mpc.amplifier_limits", self.amplifier_limits, "true or false")
                continue
            object.__setattr__(self, f.name, _check(f.name, getattr(self, f.name), f.metadata))
        if abs(self.q_r0) >= self.joint_limit:
            raise ConfigError("mpc.q_r0", self.q_r0, f"a home angle inside the joint limit ±{self.joint_limit:g} rad")
        if self.joint_weight + self.beam_weight <= 0.0:
            raise ConfigError("mpc.beam_weight", self.beam_weight, "a positive weight (or a positive joint_weight)")
        self.motor_limits  # noqa: B018 - validate the derived limits now
        omega1 = float(self.model.locked_modes[0][0])
        if omega1 * self.sample_time >= math.pi:
            raise ConfigError("mpc.sample_time", self.sample_time,
                              f"a sample time below the first mode's Nyquist limit pi/omega_1 = "
                              f"{math.pi / omega1:.4g} s")
        if self.effort_weight is None:
            self.effort_weight_value  # noqa: B018 - fail now if the damping target is out of reach

    # ------------------------------------------------------------------ derived limits
    @cached_property
    def motor_limits(self) -> MotorLimits:
        """Derive the joint rate and acceleration limits from the motor and amplifier.

        At joint rate ``ω`` the armature sees ``V = R_a i + K_e n_m ω`` (quasi-static: the
        electrical time constant ``L_a/R_a`` is far below ``Ts``), so the current available
        at the rate limit is ``i_max = min((V_lim − K_e n_m ω_max)/R_a, I_lim)`` (``V_lim`` the
        drive voltage :func:`~fsms_design.plant.drive_voltage`, which the DA converter and
        amplifier may hold below the supply) and the peak
        joint torque ``τ_max = n_m K_t i_max``.  The joint row of Eq. 14 reads
        ``M_rr ddq_r + M_rf ddq_f + B_r dq_r + τ_c sign(dq_r) = τ``; reserving the fraction
        ``torque_margin`` of ``τ_max`` for the beam reaction ``M_rf ddq_f`` gives
        ``a_max = ((1 − margin) τ_max − B_r ω_max − τ_c) / M_rr`` (Eq. 15 for ``M_rr``).  Any
        ``|u| ≤ a_max`` at any ``|dq_r| ≤ ω_max`` is then within the voltage and current limits
        as long as the beam's reaction stays within the reserve; the soft amplifier limits
        (:attr:`soft_function`) cover the rest.

        The default ``ω_max`` is half the usable rate :func:`usable_joint_rate` (the rate at
        which the torque less the reserve only balances the friction; ``V/(K_e n_m)`` for a
        frictionless joint), so ``a_max`` is at least half its value at rest.
        """
        mot = self.model.rig.motor
        link = self.model.rig.link
        v_max = drive_voltage(self.model.rig)
        no_load = v_max / (mot.back_emf_constant * mot.gear_ratio)
        usable = usable_joint_rate(self.model, self.torque_margin)
        rate = 0.5 * usable if self.rate_limit is None else self.rate_limit
        current = (v_max - mot.back_emf_constant * mot.gear_ratio * rate) / mot.resistance
        if mot.current_limit is not None:
            current = min(current, mot.current_limit)
        torque = mot.gear_ratio * mot.torque_constant * current
        avail = (1.0 - self.torque_margin) * torque - link.viscous_friction * rate - link.coulomb_friction
        accel = avail / self.model.M_rr
        if self.accel_limit is None and accel <= 0.0:
            raise ConfigError("mpc.rate_limit", rate,
                              f"a joint rate below the motor's usable range (< {usable:g} rad/s, where the "
                              "torque less the reserve still exceeds the joint friction)")
        return MotorLimits(rate_limit=rate, no_load_rate=no_load, current=current, torque=torque,
                           accel_limit=accel)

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
        return self.motor_limits.accel_limit if self.accel_limit is None else float(self.accel_limit)

    @property
    def deflection_scale_value(self) -> float:
        """Reference tip deflection [m]."""
        if self.deflection_scale is None:
            return 0.01 * self.model.rig.beam.length
        return float(self.deflection_scale)

    @cached_property
    def energy_scale(self) -> float:
        """``E_ref`` [J], see :func:`rest_energy_scale`."""
        return rest_energy_scale(self.model, self.deflection_scale_value)

    @cached_property
    def x_eq(self) -> Array:
        """Rest state at the home angle."""
        return readonly(equilibrium(self.n, self.q_r0))

    # ------------------------------------------------------------------ scaling
    def _scaling_for(self, sigma_q: float, sigma_dq: float) -> tuple[Array, Array]:
        """``S`` and ``S⁻¹`` for joint-angle and joint-rate scales (beam: modal energy coordinates)."""
        n = self.n
        omega, phi = self.model.locked_modes
        to_eta = phi.T @ self.model.M_ff_locked  # η = Φ^T M_ff q_f
        e = math.sqrt(2.0 * self.energy_scale)
        s = np.zeros((self.nx, self.nx))
        s[0, 0] = 1.0 / sigma_q
        s[1 : n + 1, 1 : n + 1] = np.diag(omega) @ to_eta / e
        s[n + 1, n + 1] = 1.0 / sigma_dq
        s[n + 2 :, n + 2 :] = to_eta / e
        t = np.zeros((self.nx, self.nx))  # exact inverse: (Φ^T M_ff)⁻¹ = Φ
        t[0, 0] = sigma_q
        t[1 : n + 1, 1 : n + 1] = e * phi @ np.diag(1.0 / omega)
        t[n + 1, n + 1] = sigma_dq
        t[n + 2 :, n + 2 :] = e * phi
        return s, t

    def _problem_for(self, scales: tuple[float, float, float], r: float) -> tuple[Array, Array, Array, float]:
        """Scaled ``(A_d, B_d, Q, R)`` for variable scales ``(σ_q, σ_dq, σ_u)`` and effort weight ``r``.

        The cost is fixed in physical terms (module docstring); in scaled variables its weights
        are ``w_joint (σ_q/q_lim)²``, ``w_rate (σ_dq/dq_lim)²``, ``w_beam`` and ``r (σ_u/a_max)²``.
        """
        sq, sdq, su = scales
        s, t = self._scaling_for(sq, sdq)
        ad, bd, _ = zoh(self.design_model.A, self.design_model.B, self.sample_time)
        n = self.n
        q = np.zeros(self.nx)
        q[0] = self.joint_weight * (sq / self.joint_limit) ** 2
        q[1 : n + 1] = self.beam_weight
        q[n + 1] = self.rate_weight * (sdq / self.rate_limit_value) ** 2
        q[n + 2 :] = self.beam_weight
        return s @ ad @ t, s @ bd * su, np.diag(q), r * (su / self.accel_limit_value) ** 2

    @property
    def _limit_scales(self) -> tuple[float, float, float]:
        return self.joint_limit, self.rate_limit_value, self.accel_limit_value

    @cached_property
    def variable_scales(self) -> tuple[float, float, float]:
        """Scales ``(σ_q, σ_dq, σ_u)`` of the joint angle [rad], rate [rad/s] and input [rad/s²].

        The *expected magnitudes*: the peaks of the unconstrained, saturated LQR of the same
        weights after the reference pluck (a static tip deflection ``deflection_scale``),
        each kept within ``[SCALE_FLOOR, 1] = [0.1, 1]`` of its limit.  With limits far above
        what the disturbance needs (a slow beam, a strong motor), scaling by the limits would
        leave the relevant joint motion and input at ~1e-3 and the effort weight at ~1e6, which
        stalls OSQP; scaled by the expected magnitudes every variable and weight is O(1).  The
        floor keeps the large transients (recovery from beyond a stop, where the input runs
        at its limit) within an order of magnitude too: measured over four rigs, floors of
        1e-3, 0.03 and 0.1 gave the same closed loops and 0.1 the fewest OSQP iterations.
        """
        lim = self._limit_scales
        a, b, q, r = self._problem_for(lim, self.effort_weight_value)
        p = _dare_matrices(a, b, q, r)
        k = np.linalg.solve(np.array([[r]]) + b.T @ p @ b, b.T @ p @ a)[0]
        s_lim, _ = self._scaling_for(lim[0], lim[1])
        x0 = pluck_state(self.model, self.deflection_scale_value, self.q_r0)
        s = s_lim @ (x0 - self.x_eq)
        n = self.n
        omega1 = float(self.model.locked_modes[0][0])
        steps = min(20000, math.ceil(10.0 / (self.damping_target * omega1 * self.sample_time)))
        peak = np.zeros(3)
        for _ in range(steps):
            v = float(np.clip(-(k @ s), -1.0, 1.0))
            peak = np.maximum(peak, [abs(s[0]), abs(s[n + 1]), abs(v)])
            s = a @ s + b[:, 0] * v
        return tuple(float(lm * np.clip(pk, SCALE_FLOOR, 1.0)) for lm, pk in zip(lim, peak, strict=True))

    @cached_property
    def _scalings(self) -> tuple[Array, Array]:
        sq, sdq, _ = self.variable_scales
        s, t = self._scaling_for(sq, sdq)
        return readonly(s), readonly(t)

    @property
    def scaling(self) -> Array:
        """``S`` with ``s = S (x − x_eq)`` (module docstring and :attr:`variable_scales`), (nx, nx)."""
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
    def _problem(self) -> tuple[Array, Array, Array, float]:
        a, b, q, r = self._problem_for(self.variable_scales, self.effort_weight_value)
        return readonly(a), readonly(b), readonly(q), r

    @property
    def scaled_model(self) -> tuple[Array, Array]:
        """ZOH-discretised design model in scaled coordinates ``(A_d, B_d)``: ``s⁺ = A_d s + B_d v``."""
        return self._problem[0], self._problem[1]

    @property
    def stage_weights(self) -> tuple[Array, float]:
        """Diagonal stage weight ``Q`` (nx, nx) on ``s`` and ``R`` on ``v`` (module docstring)."""
        return self._problem[2], self._problem[3]

    @cached_property
    def effort_weight_value(self) -> float:
        """Effort weight in use: given, or tuned to :attr:`damping_target` (bisection in log r)."""
        if self.effort_weight is not None:
            return float(self.effort_weight)
        grid, zeta = _effort_scan(self)
        ok = np.isfinite(zeta)
        above = ok & (zeta > self.damping_target)
        below = ok & (zeta <= self.damping_target)
        pairs = [i for i in range(grid.size - 1) if above[i] and below[i + 1]]
        if not pairs:
            reach = (f"{np.nanmin(zeta):.3g}..{np.nanmax(zeta):.3g}" if ok.any() else "none")
            raise ConfigError("mpc.damping_target", self.damping_target,
                              f"a first-mode damping ratio the LQR reaches on this rig (found {reach})")
        lo, hi = grid[pairs[0]], grid[pairs[0] + 1]
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            z_mid = _first_mode_damping(self, 10.0**mid)
            if not math.isfinite(z_mid):
                break
            if z_mid > self.damping_target:
                lo = mid
            else:
                hi = mid
        return 10.0 ** (0.5 * (lo + hi))

    @cached_property
    def terminal_weight(self) -> Array:
        """DARE solution ``P`` of the scaled model with the stage weights (terminal cost)."""
        a, b, q, r = self._problem
        return readonly(_dare_matrices(a, b, q, r))

    @cached_property
    def lqr_gain(self) -> Array:
        """Unconstrained discrete LQR gain ``K`` (scaled, ``v = −K s``) of the same weights, (1, nx)."""
        a, b = self.scaled_model
        _, r = self.stage_weights
        p = self.terminal_weight
        k = np.linalg.solve(np.array([[r]]) + b.T @ p @ b, b.T @ p @ a)
        return readonly(k)

    @property
    def lqr_gain_physical(self) -> Array:
        """The same LQR in physical units: ``u = −K (x − x_eq)`` with ``K = σ_u K_s S``, (nx,)."""
        return self.input_scale * (self.lqr_gain @ self.scaling)[0]

    def slack_weight(self, s0: ArrayLike) -> float:
        """L1 exact-penalty weight ``ρ₁ = slack_l1 · max(1, s0ᵀ P s0)`` for scaled state ``s0``."""
        s0 = np.asarray(s0, float)
        v = float(s0 @ self.terminal_weight @ s0)
        return self.slack_l1 * max(1.0, v) if math.isfinite(v) else self.slack_l1

    def lqr_v(self, s: ArrayLike) -> float:
        """Saturated LQR move in scaled units for scaled state ``s``."""
        v = -float((self.lqr_gain @ np.asarray(s, float))[0])
        return float(np.clip(v, -self.input_bound, self.input_bound))

    def lqr_command(self, x: ArrayLike) -> float:
        """Saturated LQR joint acceleration for state ``x`` [rad/s²] (the last fallback)."""
        return self.lqr_v(self.to_scaled(x)) * self.input_scale

    # ------------------------------------------------------------------ soft constraints
    @property
    def soft_names(self) -> tuple[str, ...]:
        """Names of the soft constraints, in the order of :attr:`soft_function`'s outputs."""
        names = ["joint", "rate"]
        if self.tip_limit is not None:
            names.append("tip")
        if self.amplifier_limits:
            names.append("voltage")
            if self.model.rig.motor.current_limit is not None:
                names.append("current")
        return tuple(names)

    @property
    def soft_mixed(self) -> Array:
        """Which soft constraints depend on the input (voltage, current): applied at ``k = 0..N−1``.

        The state-only ones (joint, rate, tip) apply to the predicted states ``k = 1..N``.
        """
        return np.array([nm in ("voltage", "current") for nm in self.soft_names])

    @cached_property
    def soft_function(self) -> ca.Function:
        """CasADi ``y(x, u)``: every soft-constrained output divided by its limit (``|y_j| ≤ 1``).

        ``joint = q_r/joint_limit``, ``rate = dq_r/rate_limit``, ``tip = w_tip/tip_limit``, and with
        ``amplifier_limits`` the quasi-static armature voltage and current of the motion
        (``τ = M_rr u + M_rf(q_r) ddq_f(x, u) + B_r dq_r``, the joint row of Eq. 14 with
        ``ddq_f`` from the flexible rows, Eqs. 15–16 and 22; ``i = τ/(n_m K_t)``,
        ``V = R_a i + K_e n_m dq_r``) divided by what is left of the limits after the Coulomb
        friction ``τ_c`` (which flips with the sign of ``dq_r`` and is kept as a reserve).
        The amplifier limits bound the torque the beam's reaction ``M_rf ddq_f`` needs on top
        of ``M_rr u``; they are met at the MPC samples (the voltage between samples follows
        the beam's motion).
        """
        model, rig = self.model, self.model.rig
        n = self.n
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u")
        outs = [x[0] / self.joint_limit, x[n + 1] / self.rate_limit_value]
        if self.tip_limit is not None:
            outs.append(ca.dot(ca.DM(model.tip), x[1 : n + 1]) / self.tip_limit)
        if self.amplifier_limits:
            mot = rig.motor
            dx = model.f_accel_dynamics(x, ca.vertcat(u, 0.0))
            m_rf = model.coupling * ca.cos(x[0]) * ca.DM(model.tip)
            tau = model.M_rr * u + ca.dot(m_rf, dx[n + 2 :]) + rig.link.viscous_friction * x[n + 1]
            current = tau / (mot.gear_ratio * mot.torque_constant)
            voltage = mot.resistance * current + mot.back_emf_constant * mot.gear_ratio * x[n + 1]
            i_c = rig.link.coulomb_friction / (mot.gear_ratio * mot.torque_constant)
            outs.append(voltage / (drive_voltage(rig) - mot.resistance * i_c))
            if mot.current_limit is not None:
                outs.append(current / (mot.current_limit - i_c))
        return ca.Function("soft_outputs", [x, u], [ca.vertcat(*outs)])

    @cached_property
    def _soft_jacobian(self) -> ca.Function:
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u")
        y = self.soft_function(x, u)
        return ca.Function("soft_jac", [x, u], [y, ca.jacobian(y, x), ca.jacobian(y, u)])

    def soft_linear(self, xbar: ArrayLike, ubar: float) -> tuple[Array, Array, Array]:
        """Soft outputs linearised at ``(x̄, ū)`` in scaled coordinates: ``y ≈ C s + D v + y₀``.

        Returns
        -------
        C, D, y0
            Shapes ``(ns, nx)``, ``(ns,)``, ``(ns,)``.
        """
        xbar = np.asarray(xbar, float)
        y, jx, ju = (np.asarray(a, float) for a in self._soft_jacobian(xbar, float(ubar)))
        c = jx @ self.unscaling
        d = ju[:, 0] * self.input_scale
        y0 = y[:, 0] - jx @ (xbar - self.x_eq) - ju[:, 0] * float(ubar)
        return c, d, y0

    @cached_property
    def soft_rows(self) -> tuple[Array, Array, Array, Array]:
        """LTI soft-constraint rows at ``(x_eq, 0)``: ``lb ≤ C s + D v ≤ ub`` (``y₀`` moved into the bounds)."""
        c, d, y0 = self.soft_linear(self.x_eq, 0.0)
        c[np.abs(c) < 1e-14 * max(1.0, float(np.max(np.abs(c))))] = 0.0
        return readonly(c), readonly(d), readonly(-1.0 - y0), readonly(1.0 - y0)

    def violations(self, x: ArrayLike, u: ArrayLike) -> Array:
        """Violation of each soft constraint (fraction of its limit) at states ``(K, nx)`` and inputs ``(K,)``."""
        x = np.atleast_2d(np.asarray(x, float))
        u = np.broadcast_to(np.asarray(u, float), x.shape[:1])
        y = np.asarray(self.soft_function.map(x.shape[0])(x.T, u[None, :]), float).T
        return np.maximum(0.0, np.abs(y) - 1.0)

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
        return float(np.sum(self.stage_cost(x, u)) + self.slack_l1 * viol.sum() + self.slack_l2 * (viol**2).sum())

    def with_values(self, **kw: Any) -> MpcDescription:
        """A copy with some fields replaced (validated again)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(kw) - set(data)
        if unknown:
            key = sorted(unknown)[0]
            raise ConfigError(f"mpc.{key}", kw[key], f"one of the keys {sorted(set(data) - {'model'})}")
        data.update(kw)
        return MpcDescription(**data)

    def describe(self) -> dict[str, Any]:
        """Every field and derived limit as plain values (for JSON output and reports)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "model"}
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


def _dare_matrices(a: Array, b: Array, q: Array, r: float) -> Array:
    """Symmetrised solution of the discrete algebraic Riccati equation; DesignError if none."""
    # The input is rescaled to unit weight (b / sqrt(r), weight 1): the same P (it depends on
    # b r^-1 b^T only), but the Schur reordering no longer fails when r is many decades from q
    # (a strong motor, whose acceleration limit makes the effort weight ~1e9, on a slow beam).
    try:
        p = sla.solve_discrete_are(a, b / math.sqrt(r), q, np.eye(1))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"the MPC's Riccati equation (terminal cost) has no solution: {exc}") from None
    if not np.all(np.isfinite(p)):
        raise DesignError("the MPC's Riccati equation (terminal cost) returned non-finite values")
    return 0.5 * (p + p.T)


#: Scan of ``log10 r`` for the effort weight: the first decades, then the widening steps.
EFFORT_GRID = np.linspace(-6.0, 10.0, 17)
#: Furthest the scan widens the grid, decade by decade, on either side [log10 r].
EFFORT_GRID_LIMITS = (-20.0, 40.0)


def _effort_scan(desc: MpcDescription) -> tuple[Array, Array]:
    """``log10 r`` and the first-mode damping of the LQR there, until the target is bracketed.

    The effort weight is relative to ``(u/a_max)²``, so the ``r`` that gives a damping target
    grows with the motor's acceleration limit over what the beam needs (``a_max`` of a strong
    motor on a slow beam is ~1e4 rad/s² and ``r`` ~1e11).  The scan starts on
    :data:`EFFORT_GRID` and widens a decade at a time, upwards while every damping found is
    above the target and downwards while every one is at or below it, up to
    :data:`EFFORT_GRID_LIMITS`.
    """
    target = desc.damping_target
    grid = list(EFFORT_GRID)
    zeta = [_first_mode_damping(desc, 10.0**g) for g in grid]

    def finite() -> list[float]:
        return [z for z in zeta if math.isfinite(z)]

    while grid[-1] < EFFORT_GRID_LIMITS[1] and finite() and min(finite()) > target:
        grid.append(grid[-1] + 1.0)
        zeta.append(_first_mode_damping(desc, 10.0 ** grid[-1]))
    while grid[0] > EFFORT_GRID_LIMITS[0] and finite() and max(finite()) <= target:
        grid.insert(0, grid[0] - 1.0)
        zeta.insert(0, _first_mode_damping(desc, 10.0 ** grid[0]))
    return np.asarray(grid), np.asarray(zeta)


def usable_joint_rate(model: FsmsModel, torque_margin: float = 0.0) -> float:
    """Joint rate at which the motor's torque, less the reserve, only balances the friction [rad/s].

    The available torque ``(1 − m) n_m K_t i(ω) − B_r ω − τ_c`` with
    ``i(ω) = min((V_lim − K_e n_m ω)/R_a, I_lim)`` falls linearly on each piece; its root is
    the smaller of the two pieces' roots.  Without friction and current limit it is the
    no-load rate ``V_lim/(K_e n_m)``; viscous friction lowers it (a direct drive with
    ``B_r`` comparable to ``n_m² K_t K_e/R_a`` loses half of it).

    Raises
    ------
    ConfigError
        If even at rest the torque less the reserve does not exceed the Coulomb friction.
    """
    mot, link = model.rig.motor, model.rig.link
    v_max = drive_voltage(model.rig)
    keep = 1.0 - torque_margin
    k_drive = mot.gear_ratio * mot.torque_constant
    stall = keep * k_drive * v_max / mot.resistance
    if mot.current_limit is not None:
        stall = min(stall, keep * k_drive * mot.current_limit)
    if stall <= link.coulomb_friction:
        raise ConfigError("link.coulomb_friction", link.coulomb_friction,
                          f"a friction torque below the motor's stall torque less the reserve ({stall:.4g} N m)")
    slope = keep * k_drive * mot.back_emf_constant * mot.gear_ratio / mot.resistance + link.viscous_friction
    rate = (keep * k_drive * v_max / mot.resistance - link.coulomb_friction) / slope
    if mot.current_limit is not None and link.viscous_friction > 0.0:
        rate = min(rate, (keep * k_drive * mot.current_limit - link.coulomb_friction) / link.viscous_friction)
    return float(rate)


def _first_mode_damping(desc: MpcDescription, r: float) -> float:
    """Damping ratio of the closed-loop pole nearest the open-loop first mode (LQR with effort ``r``).

    Computed in limit-scaled coordinates (the gain, hence the poles, do not depend on the
    scaling).  NaN where the Riccati equation cannot be solved (extreme ``r``).
    """
    a, b, q, rs = desc._problem_for(desc._limit_scales, r)
    try:
        p = _dare_matrices(a, b, q, rs)
    except DesignError:
        return math.nan
    k = np.linalg.solve(np.array([[rs]]) + b.T @ p @ b, b.T @ p @ a)
    lam = np.log(np.linalg.eigvals(a - b @ k).astype(complex)) / desc.sample_time
    omega, _ = desc.model.locked_modes
    zeta0 = desc.model.rig.beam.damping_ratios(desc.n)[0]
    ref = complex(-zeta0 * omega[0], omega[0] * math.sqrt(1.0 - zeta0**2))
    pole = lam[np.argmin(np.abs(lam - ref))]
    return float(-pole.real / abs(pole))


def _check(name: str, value: Any, meta: dict[str, Any]) -> Any:
    """Type- and range-check one field; raise :class:`ConfigError` naming ``mpc.<name>``."""
    if value is None:
        if name in ("rate_limit", "accel_limit", "tip_limit", "deflection_scale", "effort_weight"):
            return None
        raise ConfigError(f"mpc.{name}", value, "a value")
    key = f"mpc.{name}"
    lo, hi = meta["low"], meta["high"]
    parts = []
    if lo is not None:
        parts.append(("> " if meta["low_open"] else ">= ") + f"{lo:g}")
    if hi is not None:
        parts.append(("< " if meta["high_open"] else "<= ") + f"{hi:g}")
    expected = ("an integer " if meta["integer"] else "a finite number ") + " and ".join(parts)
    expected += f" [{meta['unit']}] ({meta['doc']})"
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigError(key, value, expected)
    if meta["integer"]:
        if float(value) != int(value):
            raise ConfigError(key, value, expected)
        v: float | int = int(value)
    else:
        v = float(value)
    if not math.isfinite(v):
        raise ConfigError(key, value, expected)
    if lo is not None and (v <= lo if meta["low_open"] else v < lo):
        raise ConfigError(key, value, expected)
    if hi is not None and (v >= hi if meta["high_open"] else v > hi):
        raise ConfigError(key, value, expected)
    return v
