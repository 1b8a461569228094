"""The digital controller: vibration laws, reference generator and PID position servo.

Vibration laws turn the estimated state into a joint-acceleration demand ``ddq_r``
[rad/s^2] (docs/model.rst, conventions).  Every law satisfies :class:`VibrationLaw`
(``n_states``, ``reset()``, ``command(x_hat, t)``); laws that can also write themselves as
a CasADi expression — a method ``symbolic(x_hat, t, p) -> (command, singular_flag)`` with
its numbers in ``parameters()`` (:class:`LinearLaw`, :class:`Eq28Law`) — run in the
simulator's compiled sample function; any other law (e.g. MPC) runs in its Python sample
loop with the same plant, sensors and estimator.  A law that cannot act may raise
:class:`SingularLawError` (the run then ends as singular) and must not return NaN.

- :class:`LinearLaw`: ``u = −K (x − x_ref)`` from a design result.
- :class:`Eq28Law`: the paper's Eq. 28 taken literally,
  ``ddq_rd = M_rf(q_r)^+ (G_D dq_f + G_P q_f − N_fr dq_r)``, optionally plus a linear
  joint regulation.  Without it the joint drifts (docs/model.rst item 4);
  near ``cos q_r = 0`` the pseudo-inverse blows up and the law reports *singular*.

The servo (Section 3.2, "a position servomechanism with a PID control law"): the
reference generator integrates the acceleration demand exactly over the sample
(``q += Ts ω + Ts²/2 a``, ``ω += Ts a``); the PID acts on the potentiometer and
tachometer readings with model-based velocity and acceleration feed-forward and
back-calculation anti-windup.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol, runtime_checkable

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .errors import FsmsError, InputError
from .frozen import readonly
from .model import FsmsModel

Array = NDArray[np.float64]


class SingularLawError(FsmsError):
    """A law cannot compute a command (e.g. ``M_rf`` singular in Eq. 28); the run stops as singular."""


@runtime_checkable
class VibrationLaw(Protocol):
    """What the simulator needs from a vibration law."""

    n_states: int

    def reset(self) -> None:
        """Forget any internal state (called once before a run)."""
        ...

    def command(self, x_hat: np.ndarray, t: float) -> float:
        """Joint-acceleration demand [rad/s^2] for the estimated state ``x_hat`` at time ``t``."""
        ...


# --------------------------------------------------------------------------- laws
@dataclass(frozen=True, eq=False)
class LinearLaw:
    """Linear state feedback ``ddq_r = −K (x − x_ref)``.

    Parameters
    ----------
    K
        Gain row ``(2n+2,)`` in the state order of docs/model.rst.
    x_ref
        Operating point (default the origin).
    name
        Label for reports.
    """

    K: Array
    x_ref: Array | None = None
    name: str = "linear"

    def __post_init__(self) -> None:
        k = np.asarray(self.K, dtype=float).ravel()
        if k.size < 4 or k.size % 2 or not np.all(np.isfinite(k)):
            raise InputError(f"gain K of shape {np.shape(self.K)}: expected finite (2n+2,) with n >= 1")
        object.__setattr__(self, "K", readonly(k))
        ref = np.zeros_like(k) if self.x_ref is None else np.asarray(self.x_ref, float).ravel()
        if ref.shape != k.shape:
            raise InputError(f"x_ref of shape {ref.shape}: expected {k.shape}")
        object.__setattr__(self, "x_ref", readonly(ref))

    @property
    def n_states(self) -> int:
        """``2n + 2``."""
        return int(self.K.size)

    def reset(self) -> None:
        """Stateless."""

    def command(self, x_hat: np.ndarray, t: float) -> float:
        """``−K (x̂ − x_ref)``."""
        return -float(self.K @ (np.asarray(x_hat, float) - self.x_ref))

    def parameters(self) -> Array:
        """Numbers the compiled sample function takes as an input: ``[K, x_ref]``."""
        return np.r_[self.K, self.x_ref]

    def symbolic(self, x_hat: ca.SX, t: ca.SX, p: ca.SX | None = None) -> tuple[ca.SX, ca.SX]:
        """The command and a singular flag (always 0) as CasADi expressions.

        ``p`` (from :meth:`parameters`) replaces the gains by symbols, so that one compiled
        function serves every gain of the same size.
        """
        m = self.n_states
        k, ref = (ca.DM(self.K), ca.DM(self.x_ref)) if p is None else (p[:m], p[m : 2 * m])
        return -ca.dot(k, x_hat - ref), 0.0 * t

    def linear_gain(self, q_r0: float = 0.0) -> Array:
        """``K`` of the linearisation at ``q_r0`` (the law is linear: ``K`` itself)."""
        return self.K.copy()


def zero_law(n: int) -> LinearLaw:
    """No vibration control: the joint is held at its reference by the servo."""
    return LinearLaw(np.zeros(2 * n + 2), name="none")


@dataclass(frozen=True, eq=False)
class Eq28Law:
    """The paper's Eq. 28: ``ddq_rd = M_rf(q_r)^+ (G_D dq_f + G_P q_f − N_fr dq_r)``.

    Parameters
    ----------
    model
        The FSMS model (``M_rf`` of Eq. 16, ``N_fr`` of Eq. 18).
    G_P, G_D
        Modal gains ``(n, n)`` (Eq. 26), e.g. of an IMSC design.
    regulation
        Optional linear joint regulation ``−K_reg (x − x_ref)`` added to the demand, ``(2n+2,)``;
        ``None`` (zeros) is the literal law.  :func:`law_from_design` takes it from a design:
        ``K_reg = K − K_28`` with ``K_28`` the linearised Eq. 28 (:meth:`literal_gain`).
    x_ref
        Rest state the regulation returns to (default the origin).
    singular_cos
        ``|cos q_r|`` below which ``M_rf`` counts as singular (default the rig's
        ``simulation.singular_cos``).

    Notes
    -----
    ``M_fr = m_r L_r/2 cos q_r φ(L)`` is a column, its pseudo-inverse the row
    ``M_fr^T / |M_fr|^2``; with ``n > 1`` only the part of ``G_D dq_f + G_P q_f`` along
    ``φ(L)`` is realised (docs/model.rst item 5).  ``N_fr dq_r = −m_r L_r/2 φ(L) sin q_r dq_r^2``.
    """

    model: FsmsModel
    G_P: Array
    G_D: Array
    regulation: Array | None = None
    x_ref: Array | None = None
    singular_cos: float | None = None
    name: str = "eq28"
    _cos_min: float = field(init=False, repr=False, default=0.0)

    def __post_init__(self) -> None:
        n = self.model.n
        for nm in ("G_P", "G_D"):
            g = np.asarray(getattr(self, nm), dtype=float)
            if g.shape != (n, n) or not np.all(np.isfinite(g)):
                raise InputError(f"{nm} of shape {g.shape}: expected finite ({n}, {n})")
            object.__setattr__(self, nm, readonly(g))
        for nm in ("regulation", "x_ref"):
            v = np.zeros(2 * n + 2) if getattr(self, nm) is None else np.asarray(getattr(self, nm), float).ravel()
            if v.shape != (2 * n + 2,) or not np.all(np.isfinite(v)):
                raise InputError(f"{nm} of shape {v.shape}: expected finite ({2 * n + 2},)")
            object.__setattr__(self, nm, readonly(v))
        c = self.model.rig.simulation.singular_cos if self.singular_cos is None else float(self.singular_cos)
        if not 0 < c < 1:
            raise InputError(f"singular_cos = {c!r}: expected a number in (0, 1)")
        object.__setattr__(self, "_cos_min", c)

    @property
    def n_states(self) -> int:
        """``2n + 2``."""
        return 2 * self.model.n + 2

    def reset(self) -> None:
        """Stateless."""

    def parameters(self) -> Array:
        """Numbers the compiled sample function takes as an input: ``[G_P, G_D, K_reg, x_ref]``."""
        return np.r_[self.G_P.ravel(order="F"), self.G_D.ravel(order="F"), self.regulation, self.x_ref]

    def literal_gain(self, q_r0: float = 0.0) -> Array:
        """``K_28``: Eq. 28 alone linearised at rest at ``q_r0`` (``u = −K_28 x``).

        At rest ``N_fr dq_r`` is quadratic and drops out:
        ``u = φ^T (G_D dq_f + G_P q_f) / (m_r L_r/2 cos q_r0 |φ|^2)``.
        """
        n = self.model.n
        tip = self.model.tip
        scale = 1.0 / (self.model.coupling * np.cos(q_r0) * float(tip @ tip))
        k = np.zeros(2 * n + 2)
        k[1 : n + 1] = -scale * (tip @ self.G_P)
        k[n + 2 :] = -scale * (tip @ self.G_D)
        return k

    def linear_gain(self, q_r0: float = 0.0) -> Array:
        """``K`` of the whole law (Eq. 28 plus regulation) linearised at rest at ``q_r0``."""
        return self.literal_gain(q_r0) + self.regulation

    def _parts(self, x: Any, lib: Any, p: Any = None) -> tuple[Any, Any]:
        n = self.model.n
        tip = self.model.tip
        c = self.model.coupling
        q_r, q_f, dq_r, dq_f = x[0], x[1 : n + 1], x[n + 1], x[n + 2 :]
        if lib is ca:
            tip_v = ca.DM(tip)
            if p is None:
                gp, gd = ca.DM(self.G_P), ca.DM(self.G_D)
            else:
                gp, gd = ca.reshape(p[: n * n], n, n), ca.reshape(p[n * n : 2 * n * n], n, n)
            force = ca.mtimes(gd, dq_f) + ca.mtimes(gp, q_f) + c * lib.sin(q_r) * dq_r**2 * tip_v
            along = ca.dot(tip_v, force)
        else:
            force = self.G_D @ dq_f + self.G_P @ q_f + c * np.sin(q_r) * dq_r**2 * tip
            along = float(tip @ force)
        return lib.cos(q_r), along / (c * float(tip @ tip))

    def command(self, x_hat: np.ndarray, t: float) -> float:
        """Eq. 28 at ``x̂``; raises :class:`SingularLawError` where ``|cos q_r| < singular_cos``."""
        x = np.asarray(x_hat, float)
        cos_q, along = self._parts(x, np)
        if not abs(cos_q) >= self._cos_min:
            raise SingularLawError(
                f"M_rf singular: |cos q_r| = {abs(cos_q):.3g} < {self._cos_min:g} at q_r = {x[0]:.4g} rad"
            )
        return float(along / cos_q - self.regulation @ (x - self.x_ref))

    def symbolic(self, x_hat: ca.SX, t: ca.SX, p: ca.SX | None = None) -> tuple[ca.SX, ca.SX]:
        """The command (0 where singular) and the 0/1 singular flag as CasADi expressions.

        ``p`` (from :meth:`parameters`) replaces the gains by symbols.
        """
        n = self.model.n
        m = 2 * n + 2
        cos_q, along = self._parts(x_hat, ca, p)
        if p is None:
            reg, ref = ca.DM(self.regulation), ca.DM(self.x_ref)
        else:
            reg, ref = p[2 * n * n : 2 * n * n + m], p[2 * n * n + m : 2 * n * n + 2 * m]
        singular = ca.fabs(cos_q) < self._cos_min
        safe = ca.if_else(singular, 1.0, cos_q)
        cmd = along / safe - ca.dot(reg, x_hat - ref)
        return ca.if_else(singular, 0.0, cmd), singular


@dataclass(frozen=True, eq=False)
class PythonLaw:
    """Wrap a law so that the simulator treats it as an opaque Python law (plain sample loop)."""

    law: VibrationLaw

    @property
    def n_states(self) -> int:
        """Of the wrapped law."""
        return int(self.law.n_states)

    def reset(self) -> None:
        """Reset the wrapped law."""
        self.law.reset()

    def command(self, x_hat: np.ndarray, t: float) -> float:
        """The wrapped law's command."""
        return self.law.command(x_hat, t)


def is_symbolic(law: object) -> bool:
    """Whether the law can run in the compiled sample function (it has ``symbolic``)."""
    return callable(getattr(law, "symbolic", None))


def law_from_design(design: Any, kind: str = "linear", *, q_r0: float = 0.0, model: FsmsModel | None = None,
                    joint_regulation: bool = False) -> VibrationLaw:
    """A law from a design result (``K``, ``G_P``, ``G_D`` as in ``fsms_design.design``).

    ``kind="linear"``: ``LinearLaw(K)`` about the rest state at ``q_r0``.  ``kind="eq28"``: the
    literal Eq. 28 with the design's ``G_P``, ``G_D``; with ``joint_regulation`` it also keeps
    the rest of the design's row, ``K_reg = K − K_28`` (the joint regulation), so that its
    linearisation at ``q_r0`` is exactly ``K``.
    """
    k = np.asarray(design.K, float).ravel()
    x_ref = np.zeros_like(k)
    x_ref[0] = q_r0
    method = str(getattr(design, "method", "linear"))
    if kind == "linear":
        return LinearLaw(k, x_ref, name=method)
    if kind == "eq28":
        if model is None:
            raise InputError("an Eq. 28 law needs the model")
        literal = Eq28Law(model, np.asarray(design.G_P, float), np.asarray(design.G_D, float), name="eq28")
        if not joint_regulation:
            return literal
        return Eq28Law(model, literal.G_P, literal.G_D, k - literal.literal_gain(q_r0), x_ref,
                       name=f"eq28+{method}-joint")
    raise InputError(f"law kind = {kind!r}: expected 'linear' or 'eq28'")


# --------------------------------------------------------------------------- servo
#: Smallest ratio of the armature's closed-loop pole to the servo bandwidth (:class:`ServoGains`):
#: at 2 the armature stays out of the servo's band, so the sampled loop (tachometer filter, hold)
#: keeps its damping: measured on 40 drawn rigs, the least-damped sampled servo pole went from
#: zeta = -0.03 (unstable) to >= 0.39, except where the motor itself resonates (zeta_em ~ 0.06).
ELECTRICAL_POLE_RATIO = 2.0


@dataclass(frozen=True)
class ServoGains:
    """PID gains of the joint position servo (volts out).

    Designed on the rigid joint with the motor and its armature inductance: with
    ``k = n_m K_t``, ``(L_a s + R_a)(M_rr s + B_r)/k · s q + K_e n_m s q = V``, so the PID
    ``V = −(K_p + K_i/s + K_d s) q`` gives the closed-loop polynomial

        (L_a M_rr/k) s^4 + ((L_a B_r + R_a M_rr)/k) s^3 + (b_v + K_d) s^2 + K_p s + K_i

    with ``b_v = K_e n_m + R_a B_r/k`` [V s/rad].  Its top two coefficients are the plant's:
    the four poles sum to ``−(R_a/L_a + B_r/M_rr)``.  The PID puts them at the double servo
    pole ``−ω_s``, the integral pole ``−ω_i`` and the armature's pole, moved to
    ``−p_e = −(R_a/L_a + B_r/M_rr − 2ω_s − ω_i)``; ``ω_s`` is capped so that ``p_e >=``
    :data:`ELECTRICAL_POLE_RATIO` ``· ω_s`` (a slow armature, ``L_a/R_a`` comparable to
    ``1/ω_s``, would otherwise leave the loop lightly damped or, sampled, unstable).  Where
    the motor's own damping ``b_v`` already exceeds what that placement needs (``K_d < 0``,
    i.e. positive rate feedback, which the sampled loop with its tachometer filter does not
    tolerate), ``K_d = 0`` and the poles are ``−ω_s``, ``−ω_i`` and the pair the motor's
    damping then fixes (faster than ``ω_s``).  For ``L_a → 0`` this is the rigid-joint
    design ``J_v (s + ω_s)^2 (s + ω_i)`` with ``J_v = R_a M_rr/k`` [V s^2/rad].  The
    feed-forward is ``V_ff = k_v ω_ref + k_a a_ref + k_c tanh(ω_ref/v_c)``; the last term is the
    voltage of the joint's Coulomb friction ``R_a τ_c/k`` (smoothed like the plant's, over
    ``simulation.coulomb_velocity``), which the PID would otherwise have to build from a
    tracking error ``k_c/K_p`` at every reversal of the joint (a large share of the motion on
    a light joint with a strong friction, where the realised beam damping fell by 40 %).

    The slow integral pole ``ω_i`` (``servo.integral_rate``) matters for the beam: seen
    from the beam, the servo-held joint has the impedance ``K_p + jω(K_d + b_v) − jK_i/ω``,
    and where ``K_i/ω_1^2 > K_d + b_v`` (e.g. a triple pole at ``ω_s > 1.7 ω_1``) the joint
    *feeds* the first mode (negative damping).  A stiff servo (``ω_s >> ω_1``) with a slow
    integral makes the joint nearly locked, as the paper's ~40 s open-loop decay requires.

    Attributes
    ----------
    bandwidth
        ``ω_s`` in use [rad/s]: ``servo.bandwidth`` capped at ``servo.max_bandwidth_sampling / Ts``
        and by the armature pole (above).
    kp, ki, kd
        [V/rad], [V/(rad s)], [V s/rad].
    kv, ka
        Feed-forward gains [V s/rad], [V s^2/rad] (model values times the configured fractions).
    kc, coulomb_velocity
        Coulomb-friction feed-forward [V] (``velocity_feedforward`` times ``R_a τ_c/(n_m K_t)``) and
        its smoothing rate [rad/s].
    tracking_time
        Back-calculation anti-windup time constant ``sqrt(T_i T_d)`` (``T_i`` if ``K_d = 0``) [s].
    """

    bandwidth: float
    kp: float
    ki: float
    kd: float
    kv: float
    ka: float
    tracking_time: float
    j_v: float
    b_v: float
    kc: float = 0.0
    coulomb_velocity: float = 1.0e-3

    def to_json(self) -> dict[str, float]:
        """Plain numbers with units in the keys."""
        return {"bandwidth_rad_s": self.bandwidth, "kp_v_per_rad": self.kp, "ki_v_per_rad_s": self.ki,
                "kd_v_s_per_rad": self.kd, "kv_v_s_per_rad": self.kv, "ka_v_s2_per_rad": self.ka,
                "kc_v": self.kc, "tracking_time_s": self.tracking_time}

    def with_pid(self, kp: float, ki: float, kd: float) -> ServoGains:
        """The same servo with other PID gains (e.g. optimised with the vibration law).

        The feed-forwards ``k_v``, ``k_a``, ``k_c`` are the model's (the rigid joint's voltage
        per rate and per acceleration, the Coulomb voltage): they do not depend on the PID and
        stay.  The anti-windup time ``T_t = sqrt(T_i T_d)`` follows the new gains.  ``bandwidth``
        keeps the designed ``ω_s`` (a retuned PID places no double pole; it is reported for
        reference only and no computation reads it).

        Parameters
        ----------
        kp, ki, kd : float
            [V/rad] (> 0), [V/(rad s)] (> 0), [V s/rad] (>= 0).

        Returns
        -------
        ServoGains
        """
        kp, ki, kd = float(kp), float(ki), float(kd)
        return replace(self, kp=kp, ki=ki, kd=kd, tracking_time=tracking_time(kp, ki, kd))

    def to_record(self) -> dict[str, float]:
        """Every field by name (what a gains file stores; :meth:`from_record` reads it back)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_record(cls, obj: Any, key: str = "servo") -> ServoGains:
        """A servo from :meth:`to_record`'s object, validated.

        Raises
        ------
        InputError
            Not an object, a field missing, unknown or not a finite number, ``kp``, ``ki`` or
            ``tracking_time`` not positive, ``kd`` negative (one line naming ``key.field``).
        """
        if not isinstance(obj, Mapping):
            raise InputError(key, type(obj).__name__, "an object with the servo's gains (as `tune --out` writes)")
        known = {f.name for f in fields(cls)}
        extra = sorted(str(k) for k in obj if k not in known)
        if extra:  # a misspelt gain would otherwise be ignored and the recorded one used without a word
            raise InputError(f"{key}.{extra[0]}", obj[extra[0]], f"one of the servo's fields {sorted(known)}")
        values = {}
        for f in fields(cls):
            v = obj.get(f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise InputError(f"{key}.{f.name}", v, "a finite number")
            values[f.name] = float(v)
        for name, low in (("kp", 0.0), ("ki", 0.0), ("tracking_time", 0.0), ("coulomb_velocity", 0.0)):
            if not values[name] > low:
                raise InputError(f"{key}.{name}", values[name], "a number > 0")
        if values["kd"] < 0.0:
            raise InputError(f"{key}.kd", values["kd"], "a number >= 0 (no positive rate feedback)")
        return cls(**values)


def tracking_time(kp: float, ki: float, kd: float) -> float:
    """Anti-windup time ``sqrt(T_i T_d)``, ``T_i = K_p/K_i``, ``T_d = K_d/K_p`` (``T_i`` if ``K_d = 0``)."""
    ti = kp / ki
    return math.sqrt(ti * kd / kp) if kd > 0 else ti


def design_servo(model: FsmsModel, sample_time: float) -> ServoGains:
    """PID and feed-forward gains for the rig at sample time ``Ts`` (see :class:`ServoGains`)."""
    rig = model.rig
    m = rig.motor
    sv = rig.servo
    k_drive = m.gear_ratio * m.torque_constant  # joint torque per ampere [N m/A]
    j_v = m.resistance * model.M_rr / k_drive
    b_v = m.back_emf_constant * m.gear_ratio + m.resistance * rig.link.viscous_friction / k_drive
    pole_sum = m.resistance / m.inductance + rig.link.viscous_friction / model.M_rr
    w = min(sv.bandwidth, sv.max_bandwidth_sampling / sample_time)
    w = min(w, (pole_sum - min(sv.integral_rate, w)) / (2.0 + ELECTRICAL_POLE_RATIO))
    if sv.integral_rate > w:  # the integral pole follows the capped bandwidth down
        w = min(w, pole_sum / (3.0 + ELECTRICAL_POLE_RATIO))
    wi = min(sv.integral_rate, w)
    lead = m.inductance * model.M_rr / k_drive  # coefficient of s^4 [V s^4/rad]
    p_e = pole_sum - 2.0 * w - wi
    poly = np.poly([-w, -w, -wi, -p_e]).real
    kd = lead * poly[2] - b_v
    if kd < 0.0:  # the motor damps more than the placement needs: K_d = 0, the rest placed
        kd = 0.0
        s1 = pole_sum - w - wi
        prod = b_v / lead - w * wi - (w + wi) * s1
        poly = np.polymul(np.poly([-w, -wi]).real, [1.0, s1, prod])
    kp = lead * poly[3]
    ki = lead * poly[4]
    tt = tracking_time(kp, ki, kd)
    kc = sv.velocity_feedforward * m.resistance * rig.link.coulomb_friction / k_drive
    return ServoGains(w, kp, ki, kd, sv.velocity_feedforward * b_v, sv.acceleration_feedforward * j_v, tt,
                      j_v, b_v, kc, rig.simulation.coulomb_velocity)


@dataclass(frozen=True)
class ServoStep:
    """Symbolic outputs of one servo sample (see :func:`servo_step`)."""

    v_unsat: ca.SX
    v_sat: ca.SX
    saturated: ca.SX
    integrator: ca.SX


def servo_step(gains: ServoGains, sample_time: float, v_max: float, *, q_ref: ca.SX, w_ref: ca.SX,
               a_ref: ca.SX, q_meas: ca.SX, w_meas: ca.SX, integrator: ca.SX) -> ServoStep:
    """One PID sample with feed-forward and back-calculation anti-windup (CasADi).

    ``V = K_p e + z + K_d (ω_ref − ω_meas) + k_v ω_mid + k_a a_ref + k_c tanh(ω_mid/v_c)`` with
    ``ω_mid = ω_ref + a_ref Ts/2`` (the mean reference rate over the held sample),
    ``V_sat = sat(V, ±v_max)`` and ``z ← z + Ts (K_i e + (V_sat − V)/T_t)``.
    """
    e = q_ref - q_meas
    w_mid = w_ref + 0.5 * sample_time * a_ref
    v = gains.kp * e + integrator + gains.kd * (w_ref - w_meas) + gains.kv * w_mid + gains.ka * a_ref
    if gains.kc:
        v = v + gains.kc * ca.tanh(w_mid / gains.coulomb_velocity)
    v_sat = ca.fmin(ca.fmax(v, -v_max), v_max)
    z_next = integrator + sample_time * (gains.ki * e + (v_sat - v) / gains.tracking_time)
    return ServoStep(v, v_sat, ca.fabs(v) > v_max, z_next)


def reference_step(q_ref: ca.SX, w_ref: ca.SX, accel: ca.SX, sample_time: float) -> tuple[ca.SX, ca.SX]:
    """Integrate the held acceleration demand exactly over one sample."""
    return q_ref + sample_time * w_ref + 0.5 * sample_time**2 * accel, w_ref + sample_time * accel
