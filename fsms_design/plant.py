"""The continuous-time plant of the realistic loop: the FSMS model plus drive, friction and disturbances.

On top of :class:`~fsms_design.model.FsmsModel` (Eq. 14 with ``tau_r`` the joint torque):

- a DC permanent-magnet motor behind an ``n_m:1`` gear (Section 4), armature
  ``L_a di/dt = V − R_a i − K_e n_m dq_r`` and joint torque ``tau_r = n_m K_t i`` (the
  rotor inertia is already in ``M_rr`` through ``J_r``, the viscous friction ``B_r`` in
  ``B`` of Eq. 14);
- optional Coulomb friction ``−F_c tanh(dq_r / v_c)`` (smoothed so that a fixed-step
  integrator sees a Lipschitz right-hand side);
- a linear power amplifier ``V = sat(k_amp v_dac, ±V_max)`` with an optional current limit;
- disturbances (:class:`DisturbanceSpec`): an initial tip deflection ("pluck"), a doublet
  on the joint reference and a doublet tip force, both made of raised-cosine pulses so
  that the perfect acceleration servo of the ideal loop can follow them.

The electrical pole ``−R_a/L_a`` (−1000 1/s on the presets, arbitrarily fast for a small
``L_a``) makes the plant stiff.  :class:`~fsms_design.numerics.ExponentialRK4` integrates it with the
exponential time-differencing RK4 of Cox & Matthews (2002): the diagonal linear part
``λ ∘ y`` (the electrical pole, the sensors' analog filter poles) is integrated exactly,
the rest with RK4 weights; for ``λ = 0`` the scheme *is* classical RK4, for ``λ h → −∞``
it gives the quasi-static current, so it is stable for any ``L_a``.  Its order-4
convergence is checked in the tests against a tight implicit reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import Rig
from .errors import InputError
from .model import FsmsModel, equilibrium
from .numerics import ExponentialRK4, pluck_shape

Array = NDArray[np.float64]
DisturbanceKind = Literal["none", "pluck", "doublet", "tip-doublet"]
DISTURBANCES: tuple[str, ...] = ("none", "pluck", "doublet", "tip-doublet")
#: Relative agreement required between the structured dynamics and ``model.f_dynamics``
#: (both are exact; the difference is rounding in a 1e3-conditioned solve).
_STRUCTURE_RTOL = 1e-9


# --------------------------------------------------------------------------- disturbances
@dataclass(frozen=True)
class DisturbanceSpec:
    """An excitation of the closed loop.

    Parameters
    ----------
    kind
        ``"none"``, ``"pluck"`` (initial tip deflection, zero velocity), ``"doublet"``
        (joint-reference doublet) or ``"tip-doublet"`` (tip-force doublet).
    amplitude
        Metres of initial tip deflection (pluck), radians (joint doublet) or newtons
        (tip doublet); ``None`` takes the rig's ``[disturbance]`` value.
    width, start
        Width of each half of a doublet and its start time [s]; ``None``: the rig's.

    Notes
    -----
    A doublet is ``A [p(t − t0) − p(t − t0 − w)]`` with the raised-cosine pulse
    ``p(τ) = (1 − cos 2πτ/w)/2`` on ``0 ≤ τ < w``: the paper's doublet pulse (Section 5)
    with finite acceleration, so the ideal loop's perfect servo can follow it.
    """

    kind: DisturbanceKind = "pluck"
    amplitude: float | None = None
    width: float | None = None
    start: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCES:
            raise InputError(f"disturbance = {self.kind!r}: expected one of {list(DISTURBANCES)}")
        for name in ("amplitude", "width", "start"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(float(v)):
                raise InputError(f"disturbance {name} = {v!r}: expected a finite number")
        if self.width is not None and self.width <= 0:
            raise InputError(f"disturbance width = {self.width!r}: expected a number > 0 [s]")
        if self.start is not None and self.start < 0:
            raise InputError(f"disturbance start = {self.start!r}: expected a number >= 0 [s]")

    def resolved(self, model: FsmsModel) -> DisturbanceSpec:
        """A copy with every ``None`` replaced by the rig's ``[disturbance]`` value."""
        d = model.rig.disturbance
        default = {"none": 0.0, "pluck": d.pluck_deflection, "doublet": d.doublet_amplitude,
                   "tip-doublet": d.tip_force}[self.kind]
        return DisturbanceSpec(
            self.kind,
            float(default if self.amplitude is None else self.amplitude),
            float(d.pulse_width if self.width is None else self.width),
            float(d.start if self.start is None else self.start),
        )

    @property
    def end_time(self) -> float:
        """Time after which the excitation is over [s] (0 for a pluck or none)."""
        if self.kind in ("doublet", "tip-doublet"):
            return float(self.start or 0.0) + 2.0 * float(self.width or 0.0)
        return 0.0


def _pulse(tau: ca.SX, width: float) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Raised-cosine pulse ``p(τ)`` on ``[0, w)`` and its first two derivatives."""
    inside = ca.logic_and(tau >= 0, tau < width)
    arg = 2.0 * math.pi * tau / width
    p = ca.if_else(inside, 0.5 * (1.0 - ca.cos(arg)), 0.0)
    dp = ca.if_else(inside, math.pi / width * ca.sin(arg), 0.0)
    ddp = ca.if_else(inside, 2.0 * math.pi**2 / width**2 * ca.cos(arg), 0.0)
    return p, dp, ddp


def doublet(t: ca.SX, amplitude: float, width: float, start: float) -> tuple[ca.SX, ca.SX, ca.SX]:
    """A raised-cosine doublet of ``amplitude`` and its first two time derivatives (CasADi)."""
    p1 = _pulse(t - start, width)
    p2 = _pulse(t - start - width, width)
    return tuple(amplitude * (a - b) for a, b in zip(p1, p2, strict=True))  # type: ignore[return-value]


def disturbance_signals(spec: DisturbanceSpec, t: ca.SX, amplitude: ca.SX | None = None) -> dict[str, ca.SX]:
    """Time signals of a resolved disturbance at time ``t`` (CasADi expressions).

    Parameters
    ----------
    spec
        The resolved disturbance (its kind, width and start).
    t
        Time [s].
    amplitude
        If given, replaces ``spec.amplitude``: the signals of unit amplitude times
        ``amplitude``.  The simulator passes a symbolic input here, so that a compiled sample
        function takes the amplitude as a parameter and a new amplitude needs no new build.

    Returns
    -------
    dict
        ``q_d, dq_d, ddq_d`` (joint-reference doublet [rad, rad/s, rad/s^2]) and
        ``f_tip`` [N]; zeros where the kind does not apply.
    """
    if amplitude is not None:
        unit = DisturbanceSpec(spec.kind, 1.0, spec.width, spec.start)
        return {k: amplitude * v for k, v in disturbance_signals(unit, t).items()}
    zero = 0.0 * t
    out = {"q_d": zero, "dq_d": zero, "ddq_d": zero, "f_tip": zero}
    if spec.kind == "doublet":
        out["q_d"], out["dq_d"], out["ddq_d"] = doublet(t, spec.amplitude, spec.width, spec.start)
    elif spec.kind == "tip-doublet":
        out["f_tip"] = doublet(t, spec.amplitude, spec.width, spec.start)[0]
    return out


def initial_mechanical_state(model: FsmsModel, spec: DisturbanceSpec, q_r0: float = 0.0) -> Array:
    """Mechanical state at ``t = 0``: rest at ``q_r0``, deflected by a pluck if ``spec`` is one."""
    x = equilibrium(model.n, q_r0)
    if spec.kind == "pluck":
        x[1 : model.n + 1] = float(spec.amplitude or 0.0) * pluck_shape(model)
    return x


# --------------------------------------------------------------------------- the plant
def drive_voltage(rig: Rig) -> float:
    """Largest voltage the amplifier puts on the motor: ``min(voltage_limit, amplifier_gain · dac_range)`` [V].

    The DA converter's full scale times the amplifier gain can fall short of the supply
    (a 48 V supply behind unitau's 2.4 V/V amplifier reaches 24 V only).
    """
    m = rig.motor
    return min(m.voltage_limit, m.amplifier_gain * rig.sensors.dac_range)


@dataclass(frozen=True)
class Plant:
    """FSMS mechanics plus DC motor, gear, friction and amplifier (continuous time).

    State ``x_p = [q_r, q_f, dq_r, dq_f, i_a]`` (``2n + 3``).  The right-hand side is split
    as ``dx_p/dt = λ ∘ x_p + N(x_p, V, F_tip)`` for :class:`ExponentialRK4`, with
    ``λ = [0, ..., 0, −R_a/L_a]``.

    Parameters
    ----------
    model
        The nonlinear FSMS model (any ``n``).
    modal
        Whether the flexible coordinates of the state are the amplitudes ``η`` of the model's
        mass-normalised locked-joint modes, ``q_f = Φ η`` (:attr:`basis`), instead of the
        assumed-mode coordinates.  The same Ritz model of Eq. 14 in another basis: there
        ``M_ff = I`` and ``K_ff``, ``B_f`` are diagonal (``ω²``, ``2ζω``; :attr:`FsmsModel.B_f`
        is built that way), so a right-hand side costs a third of the dense one.  The
        realistic loop integrates its truth plant so over each held interval
        (:meth:`to_internal` before, :meth:`to_physical` after).
    """

    model: FsmsModel
    _check: bool = field(default=True, repr=False)
    modal: bool = False

    @property
    def n(self) -> int:
        """Number of assumed modes."""
        return self.model.n

    @property
    def n_states(self) -> int:
        """``2n + 3``: mechanical state and armature current."""
        return 2 * self.n + 3

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the plant state."""
        from .model import state_names

        return (*state_names(self.n), "i_a")

    @cached_property
    def lam(self) -> Array:
        """Diagonal linear part ``λ`` [1/s]: only the electrical pole ``−R_a/L_a``."""
        lam = np.zeros(self.n_states)
        lam[-1] = -self.model.rig.motor.resistance / self.model.rig.motor.inductance
        return lam

    @property
    def max_voltage(self) -> float:
        """Largest amplifier output: :func:`drive_voltage` [V]."""
        return drive_voltage(self.model.rig)

    # ----------------------------------------------------------------- mechanics
    @cached_property
    def basis(self) -> Array:
        """``Φ`` with ``q_f = Φ η`` for the state's flexible coordinates ``η`` (the identity unless :attr:`modal`)."""
        return self.model.locked_modes[1] if self.modal else np.eye(self.n)

    @cached_property
    def _basis_inverse(self) -> Array:
        """``Φ⁻¹ = Φᵀ M_ff`` (``Φ`` is mass-normalised)."""
        return self.basis.T @ self.model.M_ff_locked

    def to_physical(self, x_mech: ca.SX) -> ca.SX:
        """Mechanical state ``[q_r, q_f, dq_r, dq_f]`` (CasADi) in assumed-mode coordinates from the state's."""
        return self._change_basis(x_mech, self.basis) if self.modal else x_mech

    def to_internal(self, x_mech: ca.SX) -> ca.SX:
        """The state's coordinates of a mechanical state ``[q_r, q_f, dq_r, dq_f]`` (CasADi).

        ``η = Φ^T M_ff q_f`` (the inverse of a mass-normalised ``Φ``).
        """
        return self._change_basis(x_mech, self._basis_inverse) if self.modal else x_mech

    def _change_basis(self, x_mech: ca.SX, mat: Array) -> ca.SX:
        n, t = self.n, ca.DM(mat)
        return ca.vertcat(x_mech[0], ca.mtimes(t, x_mech[1 : n + 1]), x_mech[n + 1],
                          ca.mtimes(t, x_mech[n + 2 : 2 * n + 2]))

    @cached_property
    def _blocks(self) -> dict[str, Array | float]:
        m = self.model
        if self.modal:  # M_ff = I; K_ff, B_f diagonal (FsmsModel.B_f is diagonal in these modes by construction)
            omega = m.locked_modes[0]
            tip = self.basis.T @ m.tip
            zeta = np.asarray(m.rig.beam.damping_ratios(self.n), float)
            return {"u": tip, "g": float(tip @ tip), "tip": tip, "k": omega**2,
                    "b": 2.0 * zeta * omega}
        minv = np.linalg.inv(m.M_ff_locked)
        minv = 0.5 * (minv + minv.T)
        u = minv @ m.tip
        return {"Minv": minv, "u": u, "g": float(m.tip @ u), "tip": m.tip, "k": m.K_ff, "b": m.B_f}

    def _elastic(self, q_f: ca.SX, dq_f: ca.SX) -> ca.SX:
        """``B_f dq_f + K_ff q_f`` in the state's coordinates (elementwise when :attr:`modal`)."""
        b = self._blocks
        if self.modal:
            return ca.DM(b["b"]) * dq_f + ca.DM(b["k"]) * q_f
        return ca.mtimes(ca.DM(b["b"]), dq_f) + ca.mtimes(ca.DM(b["k"]), q_f)

    def _minv(self, r_f: ca.SX) -> ca.SX:
        """``M_ff^{-1} r_f`` in the state's coordinates."""
        return r_f if self.modal else ca.mtimes(ca.DM(self._blocks["Minv"]), r_f)

    @cached_property
    def structured(self) -> bool:
        """Whether the cheap block solve matches ``model.f_dynamics`` (checked once).

        The block solve uses Eqs. 14–18's structure (constant ``M_ff``, ``M_rf ∝ cos q_r``,
        velocity terms only in the flexible rows); if the model ever grows terms outside
        it (e.g. the tip slope, docs/model.rst item 7) this check fails and the generic
        CasADi solve of ``model.f_dynamics`` is used instead.
        """
        if not self._check:
            return True
        rng = np.random.default_rng(0)
        n = self.n
        x = ca.SX.sym("x", 2 * n + 2)
        uu = ca.SX.sym("u", 2)
        f = ca.Function("s", [x, uu], [ca.vertcat(self.to_physical(x)[n + 1 :], self._ddq_structured(x, uu[0], uu[1]))])
        scale = np.r_[1.0, 0.05 * np.ones(n), 2.0, 0.5 * np.ones(n)]
        for _ in range(4):
            xs = rng.uniform(-1.0, 1.0, 2 * n + 2) * scale  # physical coordinates
            us = rng.uniform(-1.0, 1.0, 2)
            a = np.asarray(f(self.to_internal(ca.DM(xs)), us)).ravel()
            a[n + 2 :] = self.basis @ a[n + 2 :]
            b = self.model.dynamics(xs, us[0], us[1])
            if not np.allclose(a, b, rtol=_STRUCTURE_RTOL, atol=_STRUCTURE_RTOL * np.abs(b).max()):
                return False
        return True

    def _ddq_structured(self, x: ca.SX, tau: ca.SX, f_tip: ca.SX) -> ca.SX:
        """``ddq`` of Eq. 14 by block elimination with the constant ``M_ff^{-1}``."""
        m = self.model
        n = self.n
        b = self._blocks
        q_r, q_f, dq_r, dq_f = x[0], x[1 : n + 1], x[n + 1], x[n + 2 :]
        c = m.coupling
        mc = c * ca.cos(q_r)
        # Right-hand sides of Eq. 14: joint row (no velocity term) and flexible rows (Eq. 18).
        r_r = tau - m.rig.link.viscous_friction * dq_r
        r_f = (f_tip + c * ca.sin(q_r) * dq_r**2) * ca.DM(b["tip"]) - self._elastic(q_f, dq_f)
        y = self._minv(r_f)
        schur = m.M_rr - mc**2 * b["g"]
        ddq_r = (r_r - mc * ca.dot(ca.DM(b["u"]), r_f)) / schur
        ddq_f = y - mc * ca.DM(b["u"]) * ddq_r
        return ca.vertcat(ddq_r, ddq_f)

    def mechanics(self, x: ca.SX, tau: ca.SX, f_tip: ca.SX) -> ca.SX:
        """``ddq`` for joint torque ``tau`` [N m] and tip force ``f_tip`` [N] (CasADi)."""
        if self.structured:
            return self._ddq_structured(x, tau, f_tip)
        ddq = self.model.f_dynamics(self.to_physical(x), ca.vertcat(tau, f_tip))[self.n + 1 :]
        return self._flex_internal(ddq)

    def _flex_internal(self, ddq: ca.SX) -> ca.SX:
        """``[ddq_r, ddq_f]`` with the flexible part in the state's coordinates (``Φ^{-1} = Φ^T M_ff``)."""
        if not self.modal:
            return ddq
        inv = ca.DM(self._basis_inverse)
        return ca.vertcat(ddq[0], ca.mtimes(inv, ddq[1:]))

    def accel_mechanics(self, x: ca.SX, ddq_r: ca.SX, f_tip: ca.SX) -> ca.SX:
        """``ddq_f`` with the joint acceleration prescribed (the ideal servo), CasADi."""
        m = self.model
        n = self.n
        if not self.structured:
            ddq = m.f_accel_dynamics(self.to_physical(x), ca.vertcat(ddq_r, f_tip))[n + 1 :]
            return self._flex_internal(ddq)[1:]
        q_r, q_f, dq_r, dq_f = x[0], x[1 : n + 1], x[n + 1], x[n + 2 :]
        c = m.coupling
        r_f = (f_tip + c * ca.sin(q_r) * dq_r**2 - c * ca.cos(q_r) * ddq_r) * ca.DM(self._blocks["tip"]) - \
            self._elastic(q_f, dq_f)
        return self._minv(r_f)

    # ----------------------------------------------------------------- drive
    def friction_torque(self, dq_r: ca.SX) -> ca.SX:
        """Smoothed Coulomb friction at the joint ``−F_c tanh(dq_r / v_c)`` [N m]."""
        fc = self.model.rig.link.coulomb_friction
        if fc == 0.0:
            return 0.0 * dq_r
        return -fc * ca.tanh(dq_r / self.model.rig.simulation.coulomb_velocity)

    def joint_torque(self, current: ca.SX, dq_r: ca.SX) -> ca.SX:
        """``tau_r = n_m K_t i_a`` plus Coulomb friction [N m] (gear assumed lossless)."""
        m = self.model.rig.motor
        return m.gear_ratio * m.torque_constant * current + self.friction_torque(dq_r)

    def amplifier(self, v_dac: ca.SX) -> ca.SX:
        """Linear power amplifier with output saturation: ``sat(k_amp v_dac, ±voltage_limit)`` [V]."""
        m = self.model.rig.motor
        return ca.fmin(ca.fmax(m.amplifier_gain * v_dac, -m.voltage_limit), m.voltage_limit)

    def nonlinear(self, xp: ca.SX, voltage: ca.SX, f_tip: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``N(x_p, V, F_tip)`` of the split right-hand side, and the tip acceleration [m/s^2]."""
        n = self.n
        m = self.model.rig.motor
        x, cur = xp[: 2 * n + 2], xp[2 * n + 2]
        ddq = self.mechanics(x, self.joint_torque(cur, x[n + 1]), f_tip)
        di = (voltage - m.back_emf_constant * m.gear_ratio * x[n + 1]) / m.inductance
        a_tip = ca.dot(ca.DM(self._blocks["tip"]), ddq[1:])
        return ca.vertcat(x[n + 1 :], ddq, di), a_tip

    def rhs(self, xp: ca.SX, voltage: ca.SX, f_tip: ca.SX) -> ca.SX:
        """Full ``dx_p/dt`` (for references and checks)."""
        return ca.DM(self.lam) * xp + self.nonlinear(xp, voltage, f_tip)[0]

    # ----------------------------------------------------------------- integration
    def steady_current(self, dq_r: ca.SX, voltage: ca.SX) -> ca.SX:
        """Quasi-static armature current ``(V − K_e n_m dq_r)/R_a`` [A]."""
        m = self.model.rig.motor
        return (voltage - m.back_emf_constant * m.gear_ratio * dq_r) / m.resistance

    def deviation_nonlinear(self, yp: ca.SX, voltage: ca.SX, f_tip: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``N`` in deviation coordinates ``e = i_a − (V − K_e n_m dq_r)/R_a`` (``V`` held).

        ``de/dt = −(R_a/L_a) e + (K_e n_m/R_a) ddq_r``: the stiff pole acts on a variable whose
        equilibrium (0) does not move, so every stage of :class:`ExponentialRK4` sees the
        current consistent with its own joint rate.  In current coordinates the stages would
        lag the moving quasi-static current and, for ``R_a h/L_a >> 1``, lose the order
        (first order instead of four; checked in the tests).
        """
        n = self.n
        m = self.model.rig.motor
        x, dev = yp[: 2 * n + 2], yp[2 * n + 2]
        cur = dev + self.steady_current(x[n + 1], voltage)
        ddq = self.mechanics(x, self.joint_torque(cur, x[n + 1]), f_tip)
        a_tip = ca.dot(ca.DM(self._blocks["tip"]), ddq[1:])
        return ca.vertcat(x[n + 1 :], ddq, m.back_emf_constant * m.gear_ratio / m.resistance * ddq[0]), a_tip

    def integrate(self, scheme: ExponentialRK4, y: ca.SX, t0: ca.SX, voltage: ca.SX,
                  f_tip: Callable[[ca.SX], ca.SX], substeps: int,
                  extra: Callable[[ca.SX, ca.SX, ca.SX], ca.SX] | None = None) -> tuple[ca.SX, ca.SX]:
        """Integrate ``substeps`` steps of ``scheme`` with the voltage held.

        Parameters
        ----------
        scheme
            The stepper; its ``λ`` covers the plant state and then any extra states.
        y
            ``[x_p, z]``: plant state (current coordinates) and extra states ``z``.
        f_tip
            Tip force as a function of time.
        extra
            ``N_z(y_p_in_deviation_coordinates, a_tip, z)`` of the extra states (e.g. the
            sensors' analog filters), or ``None``.

        Returns
        -------
        (y, limited)
            The state after the steps and the number of substeps at the current limit.
        """
        limited = 0.0
        t = t0
        for sub in self.graded_steps(scheme, substeps):
            y, flag = self.substep(sub, y, t, voltage, f_tip, extra)
            limited = limited + flag
            t = t + sub.h
        return y, limited

    def substep(self, sub: ExponentialRK4, y: ca.SX, t: ca.SX, voltage: ca.SX, f_tip: Callable[[ca.SX], ca.SX],
                extra: Callable[[ca.SX, ca.SX, ca.SX], ca.SX] | None = None) -> tuple[ca.SX, ca.SX]:
        """One step of :meth:`integrate` (arguments as there): the state after it and the current-limit flag."""
        n_p = self.n_states
        k = 2 * self.n + 2

        def nonlinear(yy: ca.SX, tt: ca.SX) -> ca.SX:
            n_plant, a_tip = self.deviation_nonlinear(yy[:n_p], voltage, f_tip(tt))
            if extra is None:
                return n_plant
            return ca.vertcat(n_plant, extra(yy[:n_p], a_tip, yy[n_p:]))

        i_ss = self.steady_current(y[self.n + 1], voltage)
        y = ca.vertcat(y[:k], y[k] - i_ss, y[n_p:])
        y = sub.step(nonlinear, y, t)
        y = ca.vertcat(y[:k], y[k] + self.steady_current(y[self.n + 1], voltage), y[n_p:])
        xp, flag = self.limit_current(y[:n_p])
        return ca.vertcat(xp, y[n_p:]), flag

    def graded_steps(self, scheme: ExponentialRK4, substeps: int) -> list[ExponentialRK4]:
        """The steps of one held-voltage interval: ``substeps`` of ``h``, the first one graded if stiff.

        A voltage step starts a current boundary layer of width ``L_a/R_a``; the mechanics feel
        it through RK4 weights, which resolve it only if the step is not much longer.  When
        ``h R_a/L_a > 1`` the first step is split geometrically,
        ``h/2^m, h/2^m, h/2^(m−1), …, h/2`` with ``2^m >= h R_a/L_a``, so the layer is resolved
        (its remainder ``e^{−R_a t/L_a}`` is negligible by the time the steps have grown) at the
        cost of ``m`` extra steps; otherwise the steps are uniform.
        """
        h = scheme.h
        stiff = h * self.model.rig.motor.resistance / self.model.rig.motor.inductance
        if stiff <= 1.0:
            return [scheme] * substeps
        m = math.ceil(math.log2(stiff))
        sizes = [h / 2**m] + [h / 2 ** (m - j) for j in range(m)]
        graded = [ExponentialRK4(scheme.lam, hs) for hs in sizes]
        return graded + [scheme] * (substeps - 1)

    def limit_current(self, xp: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Apply the amplifier current limit (if any) to a state; returns it and a 0/1 flag."""
        lim = self.model.rig.motor.current_limit
        if lim is None:
            return xp, 0.0 * xp[0]
        cur = xp[-1]
        flag = ca.fabs(cur) > lim
        clipped = ca.fmin(ca.fmax(cur, -lim), lim)
        return ca.vertcat(xp[:-1], clipped), flag

    @cached_property
    def f_rhs(self) -> ca.Function:
        """CasADi ``dx_p/dt = f(x_p, V, F_tip)``."""
        xp = ca.SX.sym("xp", self.n_states)
        v = ca.SX.sym("V")
        f = ca.SX.sym("F")
        return ca.Function("plant_rhs", [xp, v, f], [self.rhs(xp, v, f)], ["xp", "V", "F"], ["dxp"])


def motor_effort(model: FsmsModel, x: ArrayLike, u: ArrayLike,
                 f_tip: ArrayLike = 0.0) -> tuple[float, float] | tuple[Array, Array]:
    """Quasi-static armature voltage [V] and current [A] for states ``x`` and joint accelerations ``u``.

    The joint row of Eq. 14 gives the joint torque ``τ = M_rr u + M_rf(q_r) ddq_f + B_r dq_r
    + τ_c sign(dq_r)`` with ``ddq_f`` from the flexible rows (``f_accel_dynamics``, with the
    tip force ``f_tip`` [N]); then ``i = τ/(n_m K_t)`` and ``V = R_a i + K_e n_m dq_r`` (the
    armature inductance neglected).

    Parameters
    ----------
    x
        One state ``(2n+2,)`` or states ``(N, 2n+2)``.
    u, f_tip
        Joint acceleration [rad/s^2] and tip force [N], scalars or one per state.

    Returns
    -------
    voltage, current
        Floats for one state, arrays ``(N,)`` for several.
    """
    n = model.n
    xs = np.asarray(x, float)
    rows = xs.reshape(-1, 2 * n + 2)
    k = rows.shape[0]
    acc = np.broadcast_to(np.asarray(u, float), (k,))
    force = np.broadcast_to(np.asarray(f_tip, float), (k,))
    dx = np.asarray(model.f_accel_dynamics.map(k)(rows.T, np.vstack([acc, force])), float).T
    rig = model.rig
    q_r, dq_r = rows[:, 0], rows[:, n + 1]
    m_rf = model.M_rf(q_r[:, None])  # (N, n)
    tau = (model.M_rr * acc + np.einsum("ij,ij->i", m_rf, dx[:, n + 2 :]) + rig.link.viscous_friction * dq_r
           + rig.link.coulomb_friction * np.sign(dq_r))
    mot = rig.motor
    current = tau / (mot.gear_ratio * mot.torque_constant)
    voltage = mot.resistance * current + mot.back_emf_constant * mot.gear_ratio * dq_r
    if xs.ndim == 1:
        return float(voltage[0]), float(current[0])
    return voltage, current


# --------------------------------------------------------------------------- truth plant order
#: Most assumed modes of a truth plant (the model's range, :data:`~fsms_design.config.MAX_MODES`).
MAX_PLANT_MODES = 12
#: Fewest unmodelled modes a default truth plant carries beyond the design's ``n``.
EXTRA_PLANT_MODES = 3


@dataclass(frozen=True)
class PlantOrder:
    """How many modes the truth plant has, and why (:func:`truth_plant_modes`).

    Attributes
    ----------
    modes
        ``P``, the truth plant's number of assumed modes.
    below_nyquist
        Number of beam modes (exact cantilever with the tip mass) below the Nyquist
        frequency ``π/Ts`` of the sensors' sampling.
    capped
        Whether :data:`MAX_PLANT_MODES` made ``P`` smaller than the rule asked for.
    left_out_rad_s
        Frequencies of the beam modes below the Nyquist frequency the cap leaves out [rad/s].
    given
        Whether ``P`` was given (``--plant-modes``) rather than chosen by the rule.
    """

    modes: int
    below_nyquist: int
    capped: bool
    left_out_rad_s: tuple[float, ...]
    given: bool

    def describe(self) -> str:
        """One line for reports and the audit."""
        how = "given" if self.given else (f"every mode below the Nyquist frequency ({self.below_nyquist}), at "
                                          f"least n + {EXTRA_PLANT_MODES}")
        line = f"truth plant: {self.modes} modes ({how})"
        if self.capped:
            line += f"; capped at {MAX_PLANT_MODES}"
            if self.left_out_rad_s:
                left = ", ".join(f"{w:.4g}" for w in self.left_out_rad_s)
                line += f", beam modes below the Nyquist frequency left out: {left} rad/s"
            else:
                line += ", fewer than 3 unmodelled modes (none below the Nyquist frequency is left out)"
        return line

    def to_json(self) -> dict[str, object]:
        """Plain values."""
        return {"modes": self.modes, "below_nyquist": self.below_nyquist, "capped": self.capped,
                "left_out_rad_s": list(self.left_out_rad_s), "given": self.given}


def truth_plant_modes(rig: Rig, design_modes: int, sample_time: float, given: int | None = None,
                      key: str = "plant_modes") -> PlantOrder:
    """The truth plant's order ``P`` for a design of ``n`` modes sampled at ``Ts`` (docs/model.rst item 8).

    Default: every beam mode below the Nyquist frequency ``π/Ts`` (counted on the exact
    cantilever with the locked-joint tip mass, :func:`~fsms_design.modes.cantilever_tip_mass_frequencies`),
    at least ``n + 3``, at most :data:`MAX_PLANT_MODES`.  ``given`` (``--plant-modes``) must be
    ``>= n``; ``key`` names it in the error.
    """
    from .modes import cantilever_tip_mass_frequencies

    nyquist = math.pi / float(sample_time)
    count = MAX_PLANT_MODES + 8
    exact = cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, count)
    below = int(np.sum(exact < nyquist))
    if given is not None:
        ok = isinstance(given, int | np.integer) and not isinstance(given, bool)
        if not (ok and design_modes <= int(given) <= MAX_PLANT_MODES):
            raise InputError(f"{key} = {given!r}: expected an integer in [{design_modes}, {MAX_PLANT_MODES}] "
                             f"(the design's {design_modes} mode{'s' if design_modes > 1 else ''} at least)")
        return PlantOrder(int(given), below, False, (), True)
    wanted = max(below, design_modes + EXTRA_PLANT_MODES)
    p = min(wanted, MAX_PLANT_MODES)
    left = tuple(float(w) for w in exact[p:below])
    return PlantOrder(p, below, wanted > MAX_PLANT_MODES, left, False)
