"""The joint servo's PID gains as variables of the loop-aware optimisation (``optimize(..., servo=True)``).

:mod:`fsms_design.design.optimize` (its module docstring, "Servo") states the problem; this module
holds its pieces: the log-gain parametrisation of the PID (:class:`ServoSpace`), the loop as a
function of the law's gains and the servo's (:class:`ServoLoop`, with the derivatives of the
one-period map in the servo's gains by central differences of the map), the problem with the
servo-alone constraints (:class:`ServoProblem`) and the stage that solves it (:func:`servo_stage`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controller import ServoGains
from ..errors import InputError
from ..model import FsmsModel
from ..prediction import LoopParts, one_period_map
from .loop_family import SHARPNESS, LoopEval, LoopFamily
from .optimize import RATE_SHARE, TARGET_TOL, _accepted, _Problem, _Setup, _solve
from .optimized import RobustSpec
from .result import DesignResult, _thaw

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Each PID gain stays within this factor of the designed one, either way (the box of the log-gains).
#: Measured on ``unitau`` at 10 ms, ``n = 1``, target 0.1: with a factor 4 the optimiser softens the
#: servo (``K_p`` / 3.5) until a servo pair sits at the first beam mode; the pairs then share the beam
#: and the linear loop's tip decay fits ζ 0.134 against the named mode's 0.114 (the realised damping
#: follows the fit); with 2 the fit is 7 % off, with 1.5 within 1.5 % (and the law's effort still
#: 31 % below the K-only optimum's).
SERVO_RANGE = 1.5
#: Relative step of the central differences of the one-period map in the servo's gains.  With one
#: servo sample per controller sample the map is affine in ``K_p``, ``K_i``, ``K_d`` (the difference is
#: then exact; its rounding is ~1e-16/step of the map's entries); with ``m > 1`` it is a polynomial of
#: degree ``m`` and the truncation error is ~step² of the second derivative (1e-8 relative).
FD_STEP = 1.0e-4
#: The PID gains the optimiser moves (the feed-forwards are the model's, :meth:`ServoGains.with_pid`).
SERVO_VARIABLES: tuple[str, ...] = ("kp", "ki", "kd")
#: Two fixed servo log-gain offsets: the poles of the loop without vibration gain that neither moves
#: are the ones no servo gain moves (the reference generator, the estimator, the sensors it only reads).
_PROBES = (np.array([0.31, -0.23, 0.27]), np.array([-0.26, 0.35, -0.21]))


# --------------------------------------------------------------------------- the servo's variables
@dataclass(frozen=True)
class ServoSpace:
    """The PID gains as log-gains ``s`` relative to the designed servo.

    ``K_p = K_p0 e^{s_1}``, ``K_i = K_i0 e^{s_2}`` and ``K_d + b_v = (K_d0 + b_v) e^{s_3}``: the
    proportional and integral gains stay positive; the third variable is the servo-held joint's
    whole rate coefficient ``K_d + b_v`` (the PID's derivative gain plus the motor's own damping,
    the ``s²`` coefficient of the servo's polynomial, :class:`~fsms_design.controller.ServoGains`),
    which stays positive when the designed ``K_d`` is 0; its lower bound keeps ``K_d >= 0`` (no
    positive rate feedback).  ``s = 0`` is the designed servo; the box is ``±ln`` :data:`SERVO_RANGE`.
    """

    designed: ServoGains

    @property
    def offset(self) -> float:
        """``b_v`` [V s/rad] (0 if the motor has no damping of its own)."""
        return max(float(self.designed.b_v), 0.0)

    def slope(self, s: Array) -> Array:
        """``∂(K_p, K_i, K_d)/∂s`` (diagonal): ``(K_p, K_i, K_d + b_v)`` at ``s``."""
        g = self.designed
        base = np.array([g.kp, g.ki, g.kd + self.offset], float)
        return base * np.exp(np.asarray(s, float))

    def gains(self, s: Array) -> ServoGains:
        """The servo at log-gains ``s``."""
        kp, ki, kd_total = self.slope(s)
        return self.designed.with_pid(kp, ki, max(kd_total - self.offset, 0.0))

    def bounds(self) -> tuple[tuple[float, float], ...]:
        """``±ln SERVO_RANGE`` each; ``K_d >= 0`` on the third (fixed where ``K_d0 + b_v = 0``)."""
        r = math.log(SERVO_RANGE)
        g = self.designed
        total = g.kd + self.offset
        if total <= 0.0:
            return (-r, r), (-r, r), (0.0, 0.0)
        low = math.log(self.offset / total) if self.offset > 0.0 else -r
        return (-r, r), (-r, r), (max(-r, low), r)


# --------------------------------------------------------------------------- the loop in (p, s)
@dataclass(frozen=True)
class ServoLoop:
    """The sampled loop as a function of ``x = [p, s]`` (law's energy-coordinate gains, servo log-gains).

    Attributes
    ----------
    fam
        The affine family in ``p`` at the designed servo (ready: fixed poles, soft-max sharpness).
    space
        The servo's variables.
    alone_fixed
        Eigenvalues of the loop without vibration gain that no servo gain moves.
    sigma_servo
        Decay rate the servo's own poles must keep without vibration gain [1/s].
    alone_zeta
        ``ζ_k`` of each plant mode without vibration gain at the designed servo.
    affine
        With one servo sample per controller sample: ``∂M/∂(K_p, K_i, K_d)`` ``(3, N, N)``, constant
        (the map is then affine in the servo's gains, with no product of them with ``K``); else ``None``.
    s_unit
        The optimiser's servo variables are ``u = s · s_unit`` (``‖p_0‖``: a unit of ``u`` then moves a
        servo gain by about as much, relatively, as a unit of ``p`` moves the law; SLSQP's first
        steps and its Hessian estimate start from the identity).
    """

    fam: LoopFamily
    space: ServoSpace
    alone_fixed: CArray
    sigma_servo: float
    alone_zeta: Array
    affine: Array | None = None
    s_unit: float = 1.0

    @property
    def nk(self) -> int:
        """Number of law gains ``p``."""
        return int(self.fam.e.shape[0])

    def log_gains(self, x: Array) -> Array:
        """``s`` of the optimiser's variables ``x = [p, u]``."""
        return np.asarray(x, float)[self.nk :] / self.s_unit

    def parts(self, x: Array) -> LoopParts:
        """The loop's parts at ``x = [p, u]``: the law's ``K = p T⁻¹`` and the servo at ``s = u / s_unit``."""
        x = np.asarray(x, float)
        return replace(self.fam.parts, gain=self.fam.gain(x[: self.nk]), servo=self.space.gains(self.log_gains(x)))

    def family_at(self, s: Array) -> LoopFamily:
        """The affine family in ``p`` with the servo at ``s`` (``M_0(s)``, ``E_i(s)``; fixed poles kept)."""
        parts0 = replace(self.fam.parts, gain=np.zeros(self.fam.tinv.shape[1]), servo=self.space.gains(s))
        if self.affine is not None:  # M_0(s) = M_0 + Σ (g(s) − g_0)_j F_j, the E_i unchanged (exact, m = 1)
            dg = _pid(parts0.servo) - _pid(self.space.designed)
            return replace(self.fam, m0=self.fam.m0 + np.tensordot(dg, self.affine, axes=1), parts=parts0)
        m0 = one_period_map(parts0)
        e = np.stack([one_period_map(replace(parts0, gain=np.asarray(row, float))) - m0 for row in self.fam.tinv])
        return replace(self.fam, m0=m0, e=e, parts=parts0)

    def servo_derivative(self, parts: LoopParts, s: Array) -> Array:
        """``∂M/∂s_j`` at ``parts`` (its law gain) and ``s``: central differences of the map (:data:`FD_STEP`)."""
        g, slope = parts.servo, self.space.slope(s)
        if self.affine is not None:
            return slope[:, None, None] * self.affine
        out = []
        for j, name in enumerate(SERVO_VARIABLES):
            d = FD_STEP * slope[j]
            up = {k: getattr(g, k) + (d if k == name else 0.0) for k in SERVO_VARIABLES}
            dn = {k: getattr(g, k) - (d if k == name else 0.0) for k in SERVO_VARIABLES}
            m_up = one_period_map(replace(parts, servo=g.with_pid(**up)))
            m_dn = one_period_map(replace(parts, servo=g.with_pid(**dn)))
            out.append((m_up - m_dn) / (2.0 * FD_STEP))
        return np.stack(out)

    def tangent(self, x: Array) -> tuple[LoopFamily, LoopFamily]:
        """Families exact at ``x`` with exact first derivatives there: the loop in ``[p, u]``, and without law in ``u``.

        ``M(p, s) = M_0(s) + Σ p_i E_i(s)`` is affine in ``p``; in ``s`` its tangent
        ``M(x) + Σ (s_j' − s_j) ∂M/∂s_j`` is used, so :meth:`LoopFamily.evaluate` at ``x`` gives
        the eigenvalues of ``M(x)`` itself and their derivatives ``wᴴ (∂M/∂x_j) v / wᴴ v``.
        """
        x = np.asarray(x, float)
        s, u = self.log_gains(x), x[self.nk :]
        fs = self.family_at(s)
        d = self.servo_derivative(self.parts(x), s) / self.s_unit
        d0 = self.servo_derivative(fs.parts, s) / self.s_unit
        with_law = replace(fs, m0=fs.m0 - np.tensordot(u, d, axes=1), e=np.concatenate([fs.e, d]))
        alone = replace(fs, m0=fs.m0 - np.tensordot(u, d0, axes=1), e=d0, fixed=self.alone_fixed,
                        sharpness=SHARPNESS / self.sigma_servo)
        return with_law, alone


def _pid(g: ServoGains) -> Array:
    return np.array([g.kp, g.ki, g.kd], float)


def servo_loop(fam: LoopFamily, s_unit: float = 1.0) -> ServoLoop:
    """The :class:`ServoLoop` around a ready family at the designed servo: the servo-alone poles and margin.

    ``σ_servo`` is :data:`~fsms_design.design.optimize.RATE_SHARE` of the slowest decay rate of the
    movable non-beam poles of the loop without vibration gain and with the designed servo (the
    servo holding the joint by itself): the rule of ``σ_min`` applied to the servo alone.
    """
    space = ServoSpace(fam.parts.servo)
    probe = ServoLoop(fam, space, np.zeros(0, complex), 1.0, np.zeros(0))
    if fam.parts.servo_steps == 1:  # affine: the central differences at s = 0 are its exact derivative
        zero3 = np.zeros(len(SERVO_VARIABLES))
        probe = replace(probe, affine=probe.servo_derivative(fam.parts, zero3) / space.slope(zero3)[:, None, None])
    zero = np.zeros(len(SERVO_VARIABLES))
    sets = [np.linalg.eigvals(probe.family_at(s).m0) for s in (zero, *_PROBES)]
    fixed = [f for f in sets[0] if all(np.min(np.abs(o - f)) <= 1e-4 * max(1.0, abs(f)) for o in sets[1:])]
    alone = replace(probe.family_at(zero), e=np.zeros((len(SERVO_VARIABLES), *fam.m0.shape)),
                    fixed=np.asarray(fixed, complex), sharpness=1e6)
    ev = alone.evaluate(zero, grad=False)
    if not ev.max_rate < 0.0:
        raise InputError("servo", True, "a rig whose designed servo holds the joint stably by itself in the sampled "
                                        f"loop (its slowest pole without vibration gain decays at {-ev.max_rate:.3g} "
                                        "1/s)")
    return replace(probe, alone_fixed=np.asarray(fixed, complex), sigma_servo=RATE_SHARE * -ev.max_rate,
                   alone_zeta=ev.zeta, s_unit=float(s_unit))


# --------------------------------------------------------------------------- the problem
class ServoProblem(_Problem):
    """:class:`~fsms_design.design.optimize._Problem` over ``x = [p, u]`` with the servo-alone constraints.

    One :class:`ServoLoop` per plant (the nominal first; a robust design adds its scenarios: the
    servo's gains, like the law's, are the same on every plant).  The effort is the law's
    (``‖p‖²/‖p_0‖²``; the servo's log-gains cost nothing, their box bounds them).  Added
    constraints, per plant, on the loop without vibration gain (the servo by itself): each plant
    mode keeps ``ζ_k(0, s) >= RATE_SHARE ζ_k(0, 0)`` and the soft-max decay rate of the movable
    non-beam poles is ``<= −σ_servo``.
    """

    def __init__(self, loops: ServoLoop | Sequence[ServoLoop], open_zeta: Array | Sequence[Array], target: float,
                 sigma_min: float, p_scale: float, maxmin: bool = False) -> None:
        loops = [loops] if isinstance(loops, ServoLoop) else list(loops)
        opens = [open_zeta] if isinstance(open_zeta, np.ndarray) else list(open_zeta)
        super().__init__([lp.fam for lp in loops], opens, target, sigma_min, p_scale, maxmin)
        self.loops, self.loop = loops, loops[0]
        self._alone: list[LoopEval] = []

    def evals(self, p: Array) -> list[LoopEval]:
        key = np.asarray(p, float).tobytes()
        if key != self._key:
            x = np.asarray(p, float)
            tangents = [lp.tangent(x) for lp in self.loops]
            self._evals = [with_law.evaluate(x) for with_law, _ in tangents]
            self._alone = [alone.evaluate(x[self.loop.nk :]) for _, alone in tangents]
            self._key = key
            self.calls += 1
        return self._evals

    def alone(self, x: Array, which: int = 0) -> LoopEval:
        """The loop without vibration gain at the servo of ``x`` (plant ``which``, 0: nominal)."""
        self.evals(x)
        return self._alone[which]

    def objective(self, x: Array) -> tuple[float, Array]:
        if self.maxmin:
            return super().objective(x)
        nk, s2 = self.loop.nk, self.p_scale**2
        g = np.zeros(x.size)
        g[:nk] = 2.0 * x[:nk] / s2
        return float(x[:nk] @ x[:nk]) / s2, g

    def constraints(self, x: Array) -> Array:
        v, _ = self.split(x)
        out = [super().constraints(x)]
        for k, lp in enumerate(self.loops):
            a = self.alone(v, k)
            scale = np.maximum(RATE_SHARE * lp.alone_zeta, 1e-4)
            out += [(a.zeta - RATE_SHARE * lp.alone_zeta) / scale, [-a.rate / lp.sigma_servo - 1.0]]
        return np.concatenate(out)

    def jacobian(self, x: Array) -> Array:
        v, _ = self.split(x)
        nk, blocks = self.loop.nk, [super().jacobian(x)]
        for k, lp in enumerate(self.loops):
            a = self.alone(v, k)
            assert a.zeta_grad is not None and a.rate_grad is not None
            rows = np.zeros((a.zeta.size + 1, x.size))
            rows[:-1, nk : v.size] = a.zeta_grad / np.maximum(RATE_SHARE * lp.alone_zeta, 1e-4)[:, None]
            rows[-1, nk : v.size] = -a.rate_grad / lp.sigma_servo
            blocks.append(rows)
        return np.vstack(blocks)

    def effort(self, p: Array) -> float:
        return float(np.linalg.norm(np.asarray(p, float)[: self.loop.nk]) / self.p_scale)

    def parts(self, p: Array) -> LoopParts:
        return self.loop.parts(p)

    def extra(self, p: Array) -> dict[str, Any]:
        return {"servo_log_gains": self.loop.log_gains(p).tolist()}


# --------------------------------------------------------------------------- the stage
@dataclass(frozen=True)
class ServoOutcome:
    """What the servo stage found: the gains, the loop at them and the facts the result reports."""

    p: Array
    s: Array
    servo: ServoGains
    designed: ServoGains
    family: LoopFamily
    block: dict[str, Any]


def servo_stage(model: FsmsModel, su: _Setup, zeta: float, p_nom: Array, max_iter: int,
                history: list[dict[str, Any]]) -> ServoOutcome:
    """Least effort at the target over the law's gains and the servo's (module docstring of ``optimize``).

    From the K-only optimum ``p_nom`` with the designed servo (itself found from the best
    classical start: feasible, on the target); where no iterate of that run is confirmed by the
    loop prediction, again from the classical start with the designed servo.  The
    confirmed answer is taken unless its effort is above the K-only optimum's (a local optimum;
    the problem is not convex): then the K-only optimum itself, with the designed servo.
    """
    loop = servo_loop(su.fam, su.p_scale)
    prob = ServoProblem(loop, su.open_zeta, zeta, su.sigma_min, su.p_scale)
    bounds = _bounds(su, loop)
    zero = np.zeros(len(SERVO_VARIABLES))
    k_only = np.r_[p_nom, zero]
    found: list[Array] = []
    for x0, stage in ((k_only, "servo, from the K-only optimum"), (np.r_[su.p0, zero], "servo, from the start")):
        x, its = _solve(prob, x0, bounds, max_iter, history, stage)
        got = _accepted(prob, su.fam, [x, *its], zeta)
        if got is not None:
            found.append(got)
        if found:  # a confirmed answer: the K-only optimum is the fallback below, not another run
            break
    best = min(found, key=prob.effort) if found else k_only
    if prob.effort(best) > prob.effort(k_only):
        best = k_only
    return _outcome(model, prob, best, k_only)


def _bounds(su: _Setup, loop: ServoLoop) -> list[tuple[float, float]]:
    """The law's box and the servo's, in the optimiser's variables ``[p, u]``."""
    return [*su.bounds, *((lo * loop.s_unit, hi * loop.s_unit) for lo, hi in loop.space.bounds())]


def _outcome(model: FsmsModel, prob: ServoProblem, best: Array, k_only: Array) -> ServoOutcome:
    """The :class:`ServoOutcome` of the variables ``best`` (``k_only``: the K-only optimum beside it)."""
    loop = prob.loop
    p, s = best[: loop.nk], loop.log_gains(best)
    fam_s = replace(loop.family_at(s), sharpness=loop.fam.sharpness)
    return ServoOutcome(p, s, loop.space.gains(s), loop.space.designed, fam_s, _block(model, loop, prob, best, k_only))


def robust_servo_stage(model: FsmsModel, su: _Setup, zeta: float, spec: RobustSpec, scen: Mapping[str, Any],
                       p_nom: Array, p_rob: Array, robust_out: Mapping[str, Any], max_iter: int,
                       history: list[dict[str, Any]]) -> tuple[ServoOutcome, dict[str, Any]]:
    """The robust design with the servo: least effort with the damping constraints on every scenario.

    From the K-only robust optimum ``p_rob`` with the designed servo (where it met the target;
    otherwise it is kept: the worst case could not be raised by ``K`` alone and the servo is not
    searched).  An iterate meeting every constraint (to ``TARGET_TOL``) below the K-only robust
    effort is taken, else the K-only robust optimum.  The validation set is drawn again from the
    same seed (the same samples as the K-only robust design's) and the nominal design (K-only,
    designed servo) is validated beside the result.
    """
    from ..robustness import sample_factors
    from .optimize import _spreads, _validate

    loops = [servo_loop(f, su.p_scale) for f in [su.fam, *scen["families"]]]
    prob = ServoProblem(loops, [su.open_zeta, *scen["open"]], zeta, su.sigma_min, su.p_scale)
    zero = np.zeros(len(SERVO_VARIABLES))
    k_only, best = np.r_[p_rob, zero], np.r_[p_rob, zero]
    if robust_out["met"]:
        x, its = _solve(prob, k_only, _bounds(su, loops[0]), max_iter, history, "robust, servo")
        ok = [c for c in [x, *its] if prob.violation(c) <= TARGET_TOL]
        if ok and prob.effort(min(ok, key=prob.effort)) < prob.effort(k_only):
            best = min(ok, key=prob.effort)
    rng = np.random.default_rng(spec.seed)
    sample_factors(_spreads(model, spec), int(spec.scenarios), rng)  # the training draws: rng as the K-only's was
    out = _validate(model, su.plant.n, su.tinv, su.fam.sample_time, su.estimator, su.dm.q_r0, spec,
                    {**scen, "rng": rng}, np.r_[p_nom, zero], best, prob, bool(robust_out["met"]),
                    servo=loops[0].space.gains(loops[0].log_gains(best)))
    out["k_only"] = {"training_worst": robust_out["training_worst"],
                     "validation_min": robust_out["validation"]["robust"]["min"]}
    return _outcome(model, prob, best, k_only), out


def _block(model: FsmsModel, loop: ServoLoop, prob: ServoProblem, x: Array, k_only: Array) -> dict[str, Any]:
    """The result's ``servo`` object: both servos (gains, rigid-joint poles), the log-gains, the efforts."""
    s = loop.log_gains(x)
    a = prob.alone(x)
    opt, des = loop.space.gains(s), loop.space.designed

    def gains(g: ServoGains) -> dict[str, Any]:
        poles = rigid_joint_poles(model, g)
        return {**g.to_json(), "rigid_joint_poles": [[float(z.real), float(z.imag)] for z in poles]}

    return {"optimised": gains(opt), "designed": gains(des),
            "log_gain_ratio": dict(zip(SERVO_VARIABLES, s.tolist(), strict=True)),
            "sample_time_s": float(loop.fam.parts.servo_sample_time), "range": SERVO_RANGE,
            "effort_rel": prob.effort(x), "k_only_effort_rel": prob.effort(k_only),
            "alone_zeta": a.zeta.tolist(), "alone_zeta_designed": loop.alone_zeta.tolist(),
            "alone_slowest_rate_1_s": -a.max_rate, "sigma_servo_1_s": loop.sigma_servo,
            "derivatives": "exact in K; central differences of the one-period map in the servo's gains"}


def rigid_joint_poles(model: FsmsModel, g: ServoGains) -> CArray:
    """Roots of the servo's closed-loop polynomial on the rigid joint (:class:`~fsms_design.controller.ServoGains`).

    ``(L_a M_rr/k) s⁴ + ((L_a B_r + R_a M_rr)/k) s³ + (b_v + K_d) s² + K_p s + K_i`` with
    ``k = n_m K_t``: continuous time, the servo's sampling and filters left out [1/s].
    """
    mot, b_r = model.rig.motor, model.rig.link.viscous_friction
    k = mot.gear_ratio * mot.torque_constant
    poly = [mot.inductance * model.M_rr / k, (mot.inductance * b_r + mot.resistance * model.M_rr) / k, g.b_v + g.kd,
            g.kp, g.ki]
    return np.roots(poly).astype(complex)


def attach(design: DesignResult, out: ServoOutcome) -> DesignResult:
    """The design with its servo in ``info["servo"]`` (what a gains file carries and ``simulate --gains`` reads)."""
    info = _thaw(design.info)
    info["servo"] = {"gains": out.servo.to_record(), "designed": out.designed.to_record(),
                     "sample_time_s": out.block["sample_time_s"]}
    return replace(design, info=info)
