"""Closed-loop-aware gain optimisation: meet the damping target on the sampled loop the rig runs.

The classical methods (:mod:`~fsms_design.design.imsc`, ``place``, ``lqr``, ``lmi``) place the
poles of the ideal design model ``A − B K``.  On the rig the servo's lag and bandwidth cap,
sampling and hold, the anti-alias filters, the estimator and the unmodelled modes move them.
This method optimises the gain row ``K`` over the *exact linear prediction of the whole
sampled loop* (:mod:`fsms_design.prediction`: truth plant of ``P`` modes, motor, PID servo,
sensors, estimator, one controller period ``X⁺ = M(K) X``) instead.

**Variables.**  The gains in the energy coordinates of the design model
(:mod:`fsms_design.design.analysis`), ``p = K T`` (``u = −K x = −p ξ``): every entry is then
the acceleration per square root of a joule of one state, so the entries are comparable.

**The loop is affine in the gains.**  The law's demand ``a = −K x̂`` enters the one-period map
linearly (:func:`~fsms_design.prediction.one_period_map`), so

    M(p) = M_0 + Σ_i p_i E_i,     E_i = M(K = T⁻¹_i) − M_0

exactly; ``M_0`` and the ``E_i`` are built once by :func:`~fsms_design.prediction.one_period_map`
itself (``2n + 3`` calls), and every evaluation is one eigen-decomposition (checked against
:func:`~fsms_design.prediction.predict_loop` to 1e-9 in the tests).

**Derivatives are exact.**  For a simple eigenvalue ``z`` of ``M`` with right and left
eigenvectors ``v``, ``w``: ``∂z/∂p_i = wᴴ E_i v / wᴴ v``; with ``λ = ln z / Ts`` (on the branch
:func:`~fsms_design.modal.beam_modes` names), ``ζ = −Re λ/|λ|`` and
``∂ζ = −Re ∂λ/|λ| + Re λ · Re(λ̄ ∂λ)/|λ|³``.  A mode that became overdamped (two real
eigenvalues) is differentiated by central differences.

**Problem** (SLSQP, :func:`scipy.optimize.minimize`)::

    minimise   ‖p‖² / ‖p_0‖²                                  (effort)
    subject to ζ_k(p) ≥ ζ_target               k = 1..n      (the modes the design knows)
               ζ_k(p) ≥ 0.95 ζ_k(0)            k = n+1..P    (unmodelled: hardly worse than without the law)
               smax_i Re s_i(p) ≤ −σ_min                     (every other pole that moves decays)

The effort ``‖p‖ = ‖K T‖`` bounds the joint acceleration per unit of beam-and-joint energy
(``|u| ≤ ‖p‖ ‖ξ‖``, Cauchy–Schwarz), hence per millimetre of tip deflection; the exact peak
acceleration and angle per mm are reported (``peak_accel_per_mm``, design model, and
``loop_peak_accel_per_mm``, the sampled loop).  At the least effort the least-damped designed
mode sits on its constraint: ``ζ = target``.

**Peak stage.**  The bound is not the peak: the least-``‖p‖`` design can need more peak
acceleration per mm after a pluck than a classical design at the same loop damping (measured
at 10 ms on ``unitau``: +5.8 % at ζ = 0.05 against ``lqr`` retuned to it).  From the SLSQP
answer, COBYLA (no derivatives: the peak over time switches between samples) then minimises
the loop's peak joint acceleration after a pluck over :data:`PEAK_PERIODS` periods of the first
mode under the same constraints and a peak joint angle no larger than the classical start's
(the joint's swing is what the nonlinear loop does not follow: the coupling falls as
``cos q_r``).  It is kept only when the loop prediction confirms it, the whole-decay peak is
lower and the tip still shows the named mode (:data:`PEAK_FIT_TOL`); else the SLSQP answer
stands (history stage ``peak`` when kept).

**Non-smoothness.**  The least damping over modes and the spectral abscissa are not smooth
(they switch between eigenvalues).  Each mode's damping is therefore a *separate* constraint
(fixed dimension: plant mode ``k`` by its locked-mode identity, smooth while that mode's
eigenvalue is simple), and the decay of the other poles is one smooth *soft-max*
(log-sum-exp, sharpness ``β = 20/σ_min``) over their continuous-time decay rates
``Re s_i = ln|z_i| / Ts``; the soft-max is above the max by at most ``ln N / β``, so the
constraint is conservative.  The poles the law cannot move (eigenvalues of ``M`` that are
uncontrollable or unobservable through ``a = −K x̂``: the estimator's own error dynamics,
whose sensitivity ``wᴴ E_i v`` vanishes) are left out: no gain changes them.

The naming of the beam modes (:func:`~fsms_design.modal.beam_modes`, by modal participation)
is itself not smooth where a beam mode and a servo pair share the beam about equally (slow
sampling: at 32 ms the capped servo, 9.4 rad/s, sits below the first mode): the constraint on
"mode 1" then switches between two eigenvalues, and SLSQP can end on the side of the switch
where the well-damped pair carries the name.  The answer is therefore accepted only when the
loop prediction (:func:`~fsms_design.prediction.predict_parts`, its own eigen-decomposition
and naming) confirms it: stable, least design-mode damping at the target; otherwise the
least-effort iterate that passes is taken (its damping may be above the target: the warnings
say so), and with none the result carries the target-missed warning.  Even a confirmed design
is then not what the tip shows: the decay of the pluck response is the mixture of the pairs
sharing the beam.  The result therefore also fits the linear loop's own pluck response
(:func:`linear_fit_damping`, ``info["linear_fit_zeta"]``, started as the simulator starts) and
warns where it is more than :data:`FIT_GAP` from the named mode's damping (measured at 32 ms on
``unitau``: 0.426 for a named 0.514, and the nonlinear simulation realises 0.425: it follows
the fit).

**Tip-decay prediction.**  Where that gap exceeds :data:`FIT_GAP` the prediction (the number
compared with the target and with the realised damping: ``info["predicted_zeta"]``,
``info["prediction_basis"] = "tip decay"``) is the tip fit, and the design is searched for it:
the target of the inner problem (the named mode's damping, above) runs over a geometric grid
from ``ζ(K = 0)`` upwards (:data:`TIP_GRID`), and from the first designs whose fit is above the
target (:data:`TIP_STARTS`) COBYLA lowers the effort under ``fit ≥ target`` and the other
constraints; the first design whose fit is within :data:`TIP_TOL` of the target is taken.  The
fit is not a smooth function of the inner target (the inner problem has several local optima
at slow sampling and the fit switches between them), so this is a search, not a root: with no
design within :data:`TIP_TOL` the nearest is returned with a warning that gives the range of
fits found.  A fit of one pole pair measures at most ζ 0.439 (four half-cycle peaks above 1 %,
:func:`~fsms_design.design.loop_check.measurable_zeta`).

**Stability margin and joint bandwidth.**  ``σ_min`` is half the slowest decay rate of the
movable non-beam poles of the starting design (its joint regulation pair, typically): every
non-beam pole of the loop keeps decaying at least at half the rate the classical design has,
a margin on stability in the loop itself and a floor on the joint regulation's bandwidth (the
effort objective would otherwise let the joint drift).  The design model's gain and phase
margins at the plant input are reported (not constrained).

**Start.**  The classical designs ``imsc``, ``place`` and ``lqr`` at the target, the one whose
loop prediction is nearest the target (``lmi`` is left out: its SDP takes seconds).

**Reachable range.**  The lower end is the least damped design mode of the loop with zero
vibration gain ``ζ(K = 0)`` (the servo holding the joint, which alone damps the beam at slow
sampling); the upper end the largest least design-mode damping found by maximising it
(``max t`` s.t. ``ζ_k ≥ t``, same other constraints) from each classical start.  A target
outside it is an :class:`~fsms_design.errors.InputError` that states the range.

**Robust** (:class:`RobustSpec`).  Scenario plants are drawn from the robustness study's
uncertainty (:mod:`fsms_design.robustness`: payload, stiffness, damping, motor; uniform
within the spreads); the estimator and the servo stay designed on the nominal rig (the
controller does not know the sample).  The worst-case damping over the scenarios (and the
nominal plant) is raised to the target at least effort: the damping constraints hold on
every scenario; where no gain brings the worst case to the target, the worst case is
maximised instead (verdict ``target-missed``).  The result is then evaluated on a *fresh*
validation set (drawn after the training scenarios from the same seeded generator) beside
the nominal optimised design.  Caps: :data:`MAX_SCENARIOS` scenarios,
:data:`MAX_VALIDATION` validation samples, :data:`MAX_ITERATIONS` SLSQP iterations.

**Servo** (``servo=True``).  The joint servo's PID gains ``K_p``, ``K_i``, ``K_d``
(:class:`~fsms_design.controller.ServoGains`) become variables beside ``p``
(:mod:`~fsms_design.design.servo_opt`).  They enter as log-gains relative to the designed servo,
``K_p = K_p0 e^{s_1}``, ``K_i = K_i0 e^{s_2}``, ``K_d + b_v = (K_d0 + b_v) e^{s_3}`` (``b_v`` the
motor's own damping: the third is the servo-held joint's whole rate coefficient, the ``s²``
coefficient of the servo's polynomial), so ``K_p, K_i > 0``; the bounds are a factor
:data:`~fsms_design.design.servo_opt.SERVO_RANGE` either way and ``K_d >= 0``.  The optimiser's
servo variables are ``u = ‖p_0‖ s`` (a unit of ``u`` moves a gain about as much, relatively, as a
unit of ``p`` moves the law).  The feed-forwards ``k_v``, ``k_a``, ``k_c`` are the model's (the rigid
joint's voltage per rate, per acceleration, the Coulomb voltage) and stay; the anti-windup time
follows the gains (:meth:`~fsms_design.controller.ServoGains.with_pid`).

``M`` is affine in ``p`` at every servo, ``M(p, g) = M_0(g) + Σ p_i E_i(g)``, but not in the
log-gains.  Its derivatives in the servo's gains are central differences *of the map*
(:data:`~fsms_design.design.servo_opt.FD_STEP` relative): with one servo sample per controller
sample (``m = 1``, every preset) the map is affine in ``(K_p, K_i, K_d)`` too, with no product of
a PID gain and the law's demand (the demand reaches the voltage through the fixed feed-forwards
only), so the difference is exact, computed once, and ``M_0(g)`` follows without rebuilding the
map (checked against the map built block by block to 1e-11 in the tests); with ``m > 1`` the map
is a polynomial of degree ``m`` in the gains and is rebuilt at each servo, the differences then
carrying a truncation error ~1e-8 relative.  The eigenvalue derivatives are the same exact
formula ``wᴴ (∂M/∂x_j) v / wᴴ v``: each evaluation uses the family that is exact at the iterate
and tangent to ``M`` in ``u`` there.

Constraints: those of the problem above on the loop with the law (the damping of each mode,
the unmodelled modes' 95 % with ``ζ_k(0)`` of the *designed* servo, the decay ``σ_min`` of the
other movable poles: the joint regulation's bandwidth and margin), and the servo *by itself*,
the loop without vibration gain: each plant mode keeps :data:`RATE_SHARE` of its damping with
the designed servo, and the movable non-beam poles (those some servo gain moves: not the
reference generator's, the estimator's, the filters it only reads) decay at least at
``σ_servo``, :data:`RATE_SHARE` of the slowest of them with the designed servo.  The objective is
the law's effort ``‖p‖²/‖p_0‖²`` (the servo's gains cost nothing: its box bounds them).  The run
starts from the K-only optimum (itself found from the best classical start) with the designed
servo, and again from the classical start where no iterate is confirmed by the loop prediction;
an answer above the K-only optimum's effort (a local optimum) gives way to the K-only optimum
with the designed servo, so the effort is never above it.  The result's ``servo`` block has
both servos (gains and rigid-joint poles), the log-gains, both efforts and the servo-alone
facts; ``info["servo"]`` carries the gains into the gains file, which ``simulate --gains`` and
``loop --gains`` read (:func:`~fsms_design.design.optimized.loop_servo`: at its servo rate only); the realistic check
simulates the design with its servo.  With ``robust`` the servo's gains are shared by every
scenario plant (the constraints, servo-alone ones included, hold on each), the run starts from
the K-only robust optimum with the designed servo and keeps it unless an iterate meeting every
constraint needs less effort; the validation set is drawn again from the seed (the K-only robust
design's own samples) and the K-only robust result is stated beside it (``robust["k_only"]``).
The servo stage starts from the SLSQP answer: the peak stage and the tip-decay search (above)
are not run with ``servo`` (its target is the named mode's damping).

**Realistic check** (``realistic=True``).  The design and the classical start are simulated
in the realistic nonlinear loop (:func:`fsms_design.sim.simulate`: default truth plant,
converters, noise, the chosen estimator) after a pluck, and the damping is fitted to the tip
decay (:func:`fsms_design.decay.decay_damping` with a cubic baseline: the joint regulation's
slow pair rides under the decay).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.optimize as so
from numpy.typing import NDArray

from ..checks import check_zeta
from ..controller import ServoGains
from ..errors import InputError
from ..model import FsmsModel
from ..prediction import LoopParts, LoopPrediction, plant_chain_model, predict_loop, predict_parts
from ..status import Status
from .analysis import prepare
from .loop_check import FIT_GAP, linear_fit_damping, measurable_zeta, pluck_duration, realised_damping
from .loop_family import LoopEval, LoopFamily, fixed_poles, loop_family, loop_peak_accel, ready_family
from .optimized import OptimizedDesign, RobustSpec
from .options import OPTIMIZE, DesignOptions
from .result import TARGET_WARNING, DesignResult, _thaw

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Most SLSQP iterations per stage (the work cap).
MAX_ITERATIONS = 200
#: Classical methods tried as the start (``lmi`` is left out: its SDP takes seconds).
START_METHODS: tuple[str, ...] = ("imsc", "place", "lqr")
#: SLSQP iterations of the search for the largest reachable damping.
REACH_ITERATIONS = 60
#: ``σ_min`` as a share of the starting design's slowest movable non-beam decay rate.
RATE_SHARE = 0.5
#: Share of its damping in the loop without vibration gain an unmodelled mode must keep.  The
#: classical designs lose 2-3 % of it on ``unitau`` (spillover); a strict 1 costs several times
#: the effort for a mode the law can hardly move.
UNMODELLED_SHARE = 0.95
#: A design meets its target when its least design-mode damping is within this share of it.
TARGET_TOL = 2.0e-3
#: Box on each energy-coordinate gain, in multiples of the start's largest one.
BOX = 1.0e3
#: Tip-decay prediction (module docstring): inner targets on the grid, the accepted gap between the
#: linear loop's tip fit and the target (the issue's 2 %), and the designs the effort is lowered from.
TIP_GRID = 10
TIP_TOL = 0.02
TIP_STARTS = 3
#: Peak-acceleration stage: the response horizon of its objective in periods of the first mode (the
#: peak after a pluck comes in the first cycles; the reported peak runs to the decay).
PEAK_PERIODS = 10
#: ... and the largest gap it accepts between the linear loop's tip fit and the named mode's damping: the
#: realised damping must be within 3 % of the prediction and its noise alone spreads it by ~2 % (seeds, 10 ms).
PEAK_FIT_TOL = 0.01


# --------------------------------------------------------------------------- the optimisation problem
class _Problem:
    """Objective and constraints over one or several loop families (scenarios), with a cache per ``p``."""

    def __init__(self, fams: Sequence[LoopFamily], open_zeta: Sequence[Array], target: float, sigma_min: float,
                 p_scale: float, maxmin: bool = False) -> None:
        self.fams, self.open_zeta, self.target, self.sigma_min = list(fams), list(open_zeta), target, sigma_min
        self.p_scale, self.maxmin = p_scale, maxmin
        self.n = fams[0].design_modes
        self._key: bytes | None = None
        self._evals: list[LoopEval] = []
        self.calls = 0

    def evals(self, p: Array) -> list[LoopEval]:
        key = np.asarray(p, float).tobytes()
        if key != self._key:
            self._evals = [f.evaluate(p) for f in self.fams]
            self._key = key
            self.calls += 1
        return self._evals

    def split(self, x: Array) -> tuple[Array, float]:
        return (x[:-1], float(x[-1])) if self.maxmin else (x, self.target)

    def objective(self, x: Array) -> tuple[float, Array]:
        if self.maxmin:  # maximise t (scaled by the target scale)
            g = np.zeros(x.size)
            g[-1] = -1.0 / self.target
            return -float(x[-1]) / self.target, g
        s = self.p_scale**2
        return float(x @ x) / s, 2.0 * x / s

    def constraints(self, x: Array) -> Array:
        p, t = self.split(x)
        out = []
        for ev, z0 in zip(self.evals(p), self.open_zeta, strict=True):
            out.append(ev.zeta[: self.n] / self.target - t / self.target)
            zo = UNMODELLED_SHARE * z0[self.n :]
            out.append((ev.zeta[self.n :] - zo) / np.maximum(zo, 1e-4))
            out.append([-ev.rate / self.sigma_min - 1.0])
        return np.concatenate(out)

    def jacobian(self, x: Array) -> Array:
        p, _ = self.split(x)
        rows = []
        for ev, z0 in zip(self.evals(p), self.open_zeta, strict=True):
            rows.append(ev.zeta_grad[: self.n] / self.target)
            rows.append(ev.zeta_grad[self.n :] / np.maximum(UNMODELLED_SHARE * z0[self.n :], 1e-4)[:, None])
            rows.append(-ev.rate_grad[None, :] / self.sigma_min)
        jac = np.vstack(rows)
        if self.maxmin:
            col = np.zeros((jac.shape[0], 1))
            col[np.concatenate([np.r_[np.ones(self.n), np.zeros(f.plant.n - self.n + 1)]
                                for f in self.fams]).astype(bool)] = -1.0 / self.target
            jac = np.hstack([jac, col])
        return jac

    def violation(self, x: Array) -> float:
        """Largest constraint violation (relative units, 0 when feasible)."""
        return float(max(0.0, -np.min(self.constraints(x))))

    def worst(self, p: Array) -> float:
        """Least design-mode damping over the families."""
        return float(min(np.min(ev.zeta[: self.n]) for ev in self.evals(p)))

    def effort(self, p: Array) -> float:
        """``‖p‖ / ‖p_0‖`` of the law's gains (the variables without ``t``)."""
        return float(np.linalg.norm(p) / self.p_scale)

    def parts(self, p: Array) -> LoopParts:
        """The loop's parts at the variables ``p`` (the nominal family's)."""
        fam = self.fams[0]
        return replace(fam.parts, gain=fam.gain(p))

    def extra(self, p: Array) -> dict[str, Any]:
        """More of an iterate for the history (none here; the servo problem adds its log-gains)."""
        return {}


def _solve(prob: _Problem, x0: Array, bounds: Sequence[tuple[float, float]], max_iter: int,
           history: list[dict[str, Any]], stage: str) -> tuple[Array, list[Array]]:
    """SLSQP from ``x0``; one history entry per iterate (objective, least damping, violation).

    Returns the solution and every iterate (the reach stage keeps the best feasible one).
    """
    iterates: list[Array] = []

    def record(x: Array) -> None:
        x = np.array(x, float)
        p, _ = prob.split(x)
        iterates.append(x)
        history.append({"stage": stage, "iteration": len(history), "objective": prob.objective(x)[0],
                        "least_design_zeta": prob.worst(p), "violation": prob.violation(x),
                        "effort": prob.effort(p), **prob.extra(p)})

    record(x0)
    res = so.minimize(prob.objective, x0, jac=True, method="SLSQP", bounds=bounds, callback=record,
                      constraints=[{"type": "ineq", "fun": prob.constraints, "jac": prob.jacobian}],
                      options={"maxiter": int(max_iter), "ftol": 1e-10})
    x = np.asarray(res.x, float)
    if not np.all(np.isfinite(x)):
        return np.asarray(x0, float), iterates
    iterates.append(x)
    return x, iterates


# --------------------------------------------------------------------------- the method
def _classical_starts(model: FsmsModel, zeta: float, q_r0: float, options: DesignOptions) -> list[DesignResult]:
    from ..errors import DesignError
    from .core import tune

    out = []
    for method in START_METHODS:
        try:
            out.append(tune(model, method, zeta, q_r0, options))
        except DesignError:
            continue
    if not out:
        raise InputError("zeta", zeta, f"a target some classical design ({', '.join(START_METHODS)}) reaches "
                                        "(none could be designed to start from)")
    return out


def _movable_rate(fam: LoopFamily, p: Array) -> float:
    """The slowest decay rate of the movable non-beam poles at ``p`` [1/s] (positive)."""
    ev = replace(fam, sharpness=1e6).evaluate(p, grad=False)
    return -ev.max_rate


def _reach_high(fam_list: Sequence[LoopFamily], open_zeta: Sequence[Array], sigma_min: float, start: Array,
                p_scale: float, bounds: Sequence[tuple[float, float]], history: list[dict[str, Any]],
                scale: float) -> tuple[float, Array]:
    """The largest least design-mode damping found (``max t`` s.t. ``ζ_k ≥ t``), and its gains.

    One SLSQP run of at most :data:`REACH_ITERATIONS` iterations from ``start``; the best iterate
    that meets the other constraints (to :data:`TARGET_TOL`) is kept (the problem is not convex:
    this is the highest damping found, a lower bound on the true maximum).
    """
    prob = _Problem(fam_list, open_zeta, scale, sigma_min, p_scale, maxmin=True)
    best, best_p = -math.inf, np.asarray(start, float)
    _, iterates = _solve(prob, np.r_[start, prob.worst(start)], [*bounds, (-1.0, 1.0)], REACH_ITERATIONS, history,
                         "reach")
    for x in iterates:
        p = x[:-1]
        w = prob.worst(p)
        if w > best and prob.violation(np.r_[p, w]) <= TARGET_TOL:
            best, best_p = w, p
    return best, best_p


def optimize(model: FsmsModel, zeta: float, *, q_r0: float = 0.0, sample_time: float | None = None,
             estimator: str = "kalman", plant_modes: int | None = None, robust: RobustSpec | None = None,
             realistic: bool = False, options: DesignOptions | None = None, max_iter: int = 100,
             seed: int = 0, servo: bool = False) -> OptimizedDesign:
    """Gains whose sampled loop damps the beam to ``zeta`` at least effort (module docstring).

    Parameters
    ----------
    model
        The design model (``n`` modes: what the estimator and the law know).
    zeta
        Target least damping ratio of the design modes in the loop, in (0, 1).
    q_r0
        Joint angle of the operating point [rad].
    sample_time
        Controller sample time [s] (default ``control.sample_time``).
    estimator
        One of :data:`~fsms_design.estimator.ESTIMATORS`.
    plant_modes
        ``P`` of the truth plant (default :func:`~fsms_design.plant.truth_plant_modes`).
    robust
        Scenario and validation sampling for a robust design (``None``: nominal).
    realistic
        Simulate the design and its start in the realistic nonlinear loop and fit the damping.
    options
        Options of the classical start designs (joint regulation etc.).
    max_iter
        SLSQP iterations per stage (at most :data:`MAX_ITERATIONS`).
    seed
        Seed of the realistic simulation's sensor noise.
    servo
        Optimise the joint servo's PID gains ``K_p``, ``K_i``, ``K_d`` together with ``K``
        (module docstring, "Servo"; with ``robust``, over the scenarios too).

    Returns
    -------
    OptimizedDesign

    Raises
    ------
    InputError
        A target outside the loop's reachable range (the message gives the range), bad arguments.

    Notes
    -----
    The least damping over modes and the spectral abscissa (the slowest decay) are not
    smooth: they switch between eigenvalues.  They are never optimised as such.  Each plant
    mode's damping is one constraint of fixed identity (smooth while its eigenvalue is simple,
    exact derivative ``∂z = wᴴ E_i v / wᴴ v``; an overdamped pair by central differences), and
    the decay of the other movable poles is one log-sum-exp soft-max of their rates
    ``ln|z_i|/Ts`` (sharpness ``β = 20/σ_min``; it exceeds the true maximum by at most
    ``ln N / β``, so the constraint is conservative).  Where the naming of the beam mode itself
    switches (a beam mode and a servo pair sharing the beam at slow sampling), the answer is
    accepted only when the independent loop prediction confirms it (module docstring).
    """
    t_begin = time.perf_counter()
    zeta = check_zeta(zeta)
    options = options if options is not None else DesignOptions()
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or not 1 <= max_iter <= MAX_ITERATIONS:
        raise InputError("max_iter", max_iter, f"an integer in [1, {MAX_ITERATIONS}]")
    if not isinstance(servo, bool):
        raise InputError("servo", servo, "True or False")
    ts = float(sample_time if sample_time is not None else model.rig.control.sample_time)
    su = _setup(model, zeta, q_r0, ts, estimator, plant_modes, options)
    history: list[dict[str, Any]] = []
    if zeta < su.low * (1.0 - TARGET_TOL):
        high, _ = _reach_high([su.fam], [su.open_zeta], su.sigma_min, su.p0, su.p_scale, su.bounds, [], zeta)
        raise _unreachable(su, zeta, high, robust is not None)
    p_best = p_nom = _nominal(su, zeta, max_iter, history, robust is not None)
    tip = None
    if robust is None and not servo:  # the servo stage's target is the named mode's damping (module docstring)
        p_nom, tip = _tip_or_peak(su, zeta, p_nom, max_iter, history)
        p_best = p_nom
    robust_out: dict[str, Any] | None = None
    if robust is not None:
        scen = _scenarios(model, su.plant.n, su.tinv, ts, estimator, su.dm.q_r0, robust, su.p0, su.sigma_min)
        p_best, robust_out = _robust_stage(model, su, zeta, robust, scen, p_nom, max_iter, history)
    sv = None
    if servo:
        from .servo_opt import robust_servo_stage, servo_stage

        if robust is None:
            sv = servo_stage(model, su, zeta, p_nom, max_iter, history)
        else:
            sv, robust_out = robust_servo_stage(model, su, zeta, robust, scen, p_nom, p_best, robust_out, max_iter,
                                                history)
        p_best = sv.p
    design, start, pred, start_pred = _result(model, su, zeta, p_best, history, robust_out, options, t_begin,
                                              None if sv is None else sv.family, tip)
    realised = start_realised = None
    if sv is not None:
        from .servo_opt import attach

        design = attach(design, sv)
    if realistic:
        realised = realised_damping(model, design.K, pred, estimator=estimator, q_r0=su.dm.q_r0, seed=seed,
                                    servo=None if sv is None else sv.servo)
        start_realised = realised_damping(model, start.K, start_pred, estimator=estimator, q_r0=su.dm.q_r0,
                                          seed=seed)
    return OptimizedDesign(design, start, pred, start_pred, (su.low, None), tuple(history), realised, start_realised,
                           robust_out, time.perf_counter() - t_begin, None if sv is None else sv.block)


@dataclass(frozen=True)
class _Setup:
    """What every stage of :func:`optimize` shares: the loop family, the start, the margins, the box."""

    dm: Any
    plant: FsmsModel
    tinv: Array
    fam: LoopFamily
    start: DesignResult
    p0: Array
    sigma_min: float
    open_zeta: Array
    low: float
    p_scale: float
    bounds: tuple[tuple[float, float], ...]
    estimator: str


def _setup(model: FsmsModel, zeta: float, q_r0: float, ts: float, estimator: str, plant_modes: int | None,
           options: DesignOptions) -> _Setup:
    """The truth plant, the loop family, the classical start nearest the target in the loop, ``σ_min``, the box."""
    from ..plant import truth_plant_modes

    dm = prepare(model, q_r0, options)
    plant = FsmsModel(model.rig, truth_plant_modes(model.rig, model.n, ts, plant_modes).modes)
    tinv, T = np.asarray(dm.Tinv, float), np.asarray(dm.T, float)
    fam = loop_family(model, plant, tinv, sample_time=ts, estimator=estimator, q_r0=dm.q_r0)
    starts = _classical_starts(model, zeta, dm.q_r0, options)
    start_p = [np.asarray(s.K, float) @ T for s in starts]
    evs = [fam.evaluate(p, grad=False) for p in start_p]
    pick = int(np.argmin([abs(float(np.min(ev.zeta[: model.n]) - zeta)) if ev.radius < 1.0 else math.inf
                          for ev in evs]))
    start, p0 = starts[pick], start_p[pick]
    sigma_min = RATE_SHARE * _movable_rate(replace(fam, fixed=fixed_poles(fam, p0)), p0)
    if not sigma_min > 0.0:
        raise InputError("zeta", zeta, "a target whose classical start design is stable in the loop (the start "
                                       f"{start.method} is not: a pole decays at {-sigma_min / RATE_SHARE:.3g} 1/s)")
    fam = ready_family(fam, p0, sigma_min)
    open_zeta = fam.evaluate(np.zeros_like(p0), grad=False).zeta
    box = BOX * float(np.max(np.abs(p0)))
    return _Setup(dm, plant, tinv, fam, start, p0, sigma_min, open_zeta, float(np.min(open_zeta[: model.n])),
                  float(np.linalg.norm(p0)), ((-box, box),) * p0.size, estimator)


def _unreachable(su: _Setup, zeta: float, high: float, robust: bool) -> InputError:
    """The reachable-range error, with its numbers (``high`` not finite: only the lower end is known)."""
    rng_txt = f"[{su.low:.4g}, {high:.4g}]" if math.isfinite(high) else f"above {su.low:.4g}"
    what = ("the least damped design mode over the scenarios" if robust else
            "the least damped design mode of the sampled loop")
    return InputError("zeta", zeta, f"a target in the reachable range {rng_txt} of {what} at Ts = "
                                    f"{su.fam.sample_time:g} s ({su.low:.4g} with zero vibration gain, {su.estimator} "
                                    f"estimator, truth plant of {su.plant.n} modes)")


def _nominal(su: _Setup, zeta: float, max_iter: int, history: list[dict[str, Any]], robust: bool) -> Array:
    """Least effort at the target on the nominal loop; from the reach solution where the first run fails."""
    prob = _Problem([su.fam], [su.open_zeta], zeta, su.sigma_min, su.p_scale)
    p_nom, its = _solve(prob, su.p0, su.bounds, max_iter, history, "nominal")
    accepted = _accepted(prob, su.fam, [p_nom, *its], zeta)
    if accepted is None:
        high, p_high = _reach_high([su.fam], [su.open_zeta], su.sigma_min, su.p0, su.p_scale, su.bounds, history,
                                   zeta)
        if not high >= zeta * (1.0 - TARGET_TOL):
            raise _unreachable(su, zeta, high, robust)
        p_nom, its = _solve(prob, p_high, su.bounds, max_iter, history, "nominal, from the reach solution")
        accepted = _accepted(prob, su.fam, [p_nom, *its, p_high], zeta)
    return accepted if accepted is not None else p_nom  # else: the warnings say the target is missed


def _robust_stage(model: FsmsModel, su: _Setup, zeta: float, robust: RobustSpec, scen: Mapping[str, Any],
                  p_nom: Array, max_iter: int, history: list[dict[str, Any]]) -> tuple[Array, dict[str, Any]]:
    """The worst case over the scenarios raised to the target (else maximised), then the validation set."""
    fams, opens = [su.fam, *scen["families"]], [su.open_zeta, *scen["open"]]
    prob = _Problem(fams, opens, zeta, su.sigma_min, su.p_scale)
    p_rob, _ = _solve(prob, p_nom, su.bounds, max_iter, history, "robust")
    met = prob.violation(p_rob) <= TARGET_TOL
    if not met:  # the worst case cannot reach the target: maximise it instead
        _, p_rob = _reach_high(fams, opens, su.sigma_min, p_nom, su.p_scale, su.bounds, history, zeta)
    out = _validate(model, su.plant.n, su.tinv, su.fam.sample_time, su.estimator, su.dm.q_r0, robust, scen, p_nom,
                    p_rob, prob, met)
    return p_rob, out


def _result(model: FsmsModel, su: _Setup, zeta: float, p_best: Array, history: Sequence[Mapping[str, Any]],
            robust_out: Mapping[str, Any] | None, options: DesignOptions, t_begin: float,
            servo_fam: LoopFamily | None = None,
            tip: Mapping[str, Any] | None = None) -> tuple[DesignResult, DesignResult, LoopPrediction, LoopPrediction]:
    """The design result (verdict on the loop), the start with its loop effort, and both loop predictions.

    ``servo_fam``: the loop family at an optimised servo (the design's loop; the start keeps the designed servo).
    ``tip``: the tip-decay search's answer (:func:`_tip_target`); the prediction is then its fit.
    """
    from .core import analyse

    ts, q0, est = su.fam.sample_time, su.dm.q_r0, su.estimator
    fam = su.fam if servo_fam is None else servo_fam
    K = p_best @ su.tinv
    g_p, g_d = su.dm.gains_from_k(K)
    pred = predict_loop(model, K, plant_modes=su.plant.n, estimator=est, sample_time=ts, q_r0=q0,
                        servo=None if servo_fam is None else servo_fam.parts.servo)
    start_pred = predict_loop(model, su.start.K, plant_modes=su.plant.n, estimator=est, sample_time=ts, q_r0=q0)
    ev = fam.evaluate(p_best, grad=False)
    fit = linear_fit_damping(replace(fam.parts, gain=K), su.plant, pluck_duration(pred)) if pred.stable else None
    info: dict[str, Any] = {
        "start_method": su.start.method, "sample_time_s": ts, "estimator": est, "plant_modes": su.plant.n,
        "sigma_min_1_s": su.sigma_min, "slowest_other_rate_1_s": -ev.max_rate, "reachable_low": su.low,
        "effort_rel": float(np.linalg.norm(p_best) / su.p_scale), "p": p_best.tolist(),
        "open_loop_zeta": su.open_zeta.tolist(), "loop_zeta": ev.zeta.tolist(),
        "loop_peak_accel_per_mm": loop_peak_accel(fam, p_best), "iterations": len(history),
        "robust": robust_out is not None, "linear_fit_zeta": fit, **_basis(pred, fit, tip),
        "warnings": _warnings(pred, zeta, robust_out, fit, tip),
    }
    design = analyse(su.dm, OPTIMIZE, zeta, K, g_p, g_d, info, options, time.perf_counter() - t_begin)
    # The target is the loop's: the design model's damping is kept in info, the verdict is the loop's.
    info = _thaw(design.info)
    info["design_model_min_damping"] = design.achieved_min_damping
    info["warnings"] = [w for w in info["warnings"] if not w.startswith(TARGET_WARNING)]
    design = replace(design, achieved_min_damping=info["predicted_zeta"], info=info)
    start = replace(su.start, info={**su.start.info, "loop_peak_accel_per_mm": loop_peak_accel(su.fam, su.p0)})
    return design, start, pred, start_pred


def _tip_or_peak(su: _Setup, zeta: float, p_nom: Array, max_iter: int,
                 history: list[dict[str, Any]]) -> tuple[Array, dict[str, Any] | None]:
    """After the least-effort answer: the tip-decay search where the tip does not show the named mode, else the
    peak stage (module docstring); the design's gains and the search's answer (``None``: not searched)."""
    tip = _tip_target(su, zeta, p_nom, max_iter)
    if tip is not None:
        return tip["p"], tip
    return _peak_stage(su, zeta, p_nom, max_iter, history), None


def _peak_stage(su: _Setup, zeta: float, p: Array, max_iter: int, history: list[dict[str, Any]]) -> Array:
    """Lower the loop's peak acceleration after a pluck under the same constraints; ``p`` where that fails.

    COBYLA (no derivatives: the peak over time switches between samples) from the least-effort
    answer ``p``, minimising the peak joint acceleration of the sampled loop after a pluck
    (:func:`_pluck_peaks`, over :data:`PEAK_PERIODS` periods of the first mode) subject to every
    constraint of :class:`_Problem` and to a peak joint angle no larger than the classical
    start's: the joint's swing is what the nonlinear loop does not follow (the coupling falls
    as ``cos q_r``; measured at 1 ms, ζ = 0.2 on ``unitau``: a 0.49 rad swing after 20 mm realises
    0.17 where the prediction is 0.2).  The result is taken when the loop prediction confirms it
    (:func:`_accepted`), its peak over the whole decay is below ``p``'s and the linear loop's
    tip fit is still within :data:`PEAK_FIT_TOL` of the named mode's damping.
    """
    prob = _Problem([su.fam], [su.open_zeta], zeta, su.sigma_min, su.p_scale)
    w1 = float(su.fam.plant.locked_modes[0][0])
    steps = max(100, round(PEAK_PERIODS * 2.0 * math.pi / (w1 * su.fam.sample_time)))
    a0, _ = _pluck_peaks(su.fam, p, steps)
    _, q_max = _pluck_peaks(su.fam, su.p0, steps)
    if not (math.isfinite(a0) and a0 > 0.0 and math.isfinite(q_max)):
        return p
    cons = [{"type": "ineq", "fun": prob.constraints},
            {"type": "ineq", "fun": lambda q: 1.0 - _pluck_peaks(su.fam, q, steps)[1] / q_max}]
    res = so.minimize(lambda q: _pluck_peaks(su.fam, q, steps)[0] / a0, p, method="COBYLA", constraints=cons,
                      options={"maxiter": 2 * int(max_iter), "rhobeg": 0.05 * float(np.linalg.norm(p))})
    q = np.asarray(res.x, float)
    if not np.all(np.isfinite(q)) or _accepted(prob, su.fam, [q], zeta) is None:
        return p
    if not (_pluck_peaks(su.fam, q, steps)[1] <= q_max * (1.0 + TARGET_TOL)
            and loop_peak_accel(su.fam, q) < loop_peak_accel(su.fam, p)):
        return p
    fit, named = _tip_fit(su, q)  # the tip must still show the named mode (one pair carrying it)
    if fit is None or abs(fit / named - 1.0) > PEAK_FIT_TOL:
        return p
    history.append({"stage": "peak", "iteration": len(history), "objective": prob.objective(q)[0],
                    "least_design_zeta": prob.worst(q), "violation": prob.violation(q),
                    "effort": float(np.linalg.norm(q) / su.p_scale)})
    return q


def _pluck_peaks(fam: LoopFamily, p: Array, steps: int) -> tuple[float, float]:
    """Peak ``|a|`` and peak ``|q_r|`` of the sampled loop over ``steps`` samples after a 1 mm pluck.

    The start of :func:`~fsms_design.design.loop_family.loop_peak_accel` (plant at rest in the
    deflected shape, the rest of the loop at zero); ``(inf, inf)`` for an unstable loop.
    """
    from ..numerics import pluck_shape

    m = fam.matrix(p)
    if np.max(np.abs(np.linalg.eigvals(m))) >= 1.0:
        return math.inf, math.inf
    x = np.zeros(m.shape[0])
    x[1 : fam.plant.n + 1] = 1.0e-3 * pluck_shape(fam.plant)
    a_peak = q_peak = 0.0
    for _ in range(int(steps)):
        x = m @ x
        a_peak, q_peak = max(a_peak, abs(float(x[-1]))), max(q_peak, abs(float(x[0])))
    return a_peak, q_peak


def _basis(pred: LoopPrediction, fit: float | None, tip: Mapping[str, Any] | None) -> dict[str, Any]:
    """What the design's predicted damping is: the named design mode's, or the tip fit (the search's)."""
    if tip is None:
        return {"prediction_basis": "design mode", "predicted_zeta": pred.design_zeta}
    out = {"inner_target": tip["inner"], "tip_search": tip["tried"]}
    if fit is None:  # no tip decay to fit (the warnings say so): the named mode's damping is all there is
        return {**out, "prediction_basis": "design mode", "predicted_zeta": pred.design_zeta}
    return {**out, "prediction_basis": "tip decay", "predicted_zeta": fit}


def _tip_fit(su: _Setup, p: Array) -> tuple[float | None, float]:
    """The linear loop's tip-decay fit at ``p`` (:func:`linear_fit_damping`) and its named design-mode damping."""
    parts = replace(su.fam.parts, gain=su.fam.gain(p))
    pred = predict_parts(parts, su.fam.plant, su.fam.design_modes)
    if not pred.stable:
        return None, pred.design_zeta
    return linear_fit_damping(parts, su.fam.plant, pluck_duration(pred)), pred.design_zeta


def _tip_target(su: _Setup, zeta: float, p_nom: Array, max_iter: int) -> dict[str, Any] | None:
    """The least-effort design whose *tip decay* has the target, where the named mode is not what the tip shows.

    ``None`` where the linear loop's tip fit at ``p_nom`` is within :data:`FIT_GAP` of its named
    design mode's damping (one pair carries the mode: the named damping is the prediction).
    Else (module docstring, tip-decay prediction) the least-effort designs of the inner problem
    (:func:`_nominal`: the named mode's damping) are fitted along a geometric grid of
    :data:`TIP_GRID` inner targets from ``ζ(K = 0)`` upwards; from each of the first
    :data:`TIP_STARTS` whose fit is above the target the effort is lowered under the constraint
    ``fit ≥ target`` (:func:`_tip_polish`), and the search stops at the first design whose fit
    is within :data:`TIP_TOL` of the target.  With none, the nearest, ``met`` false and the
    reason in numbers.
    """
    fit, named = _tip_fit(su, p_nom)
    if fit is not None and abs(fit / named - 1.0) <= FIT_GAP:
        return None
    tried = [{"inner": zeta, "named": named, "fit": fit, "p": p_nom}]
    top = min(0.95, max(2.5 * zeta, 2.0 * su.low))
    polished = 0
    for z_in in [None, *np.geomspace(su.low * (1.0 + 2.0 * TARGET_TOL), top, TIP_GRID)]:
        if z_in is not None:
            tried.append(_tip_try(su, float(z_in), max_iter))
        t = tried[-1]
        if not _hits(tried, zeta) and t["fit"] is not None and t["fit"] > zeta and polished < TIP_STARTS:
            tried.append(_tip_polish(su, zeta, t, max_iter))
            polished += 1
        if _hits(tried, zeta):
            break
    return _tip_choice(su, zeta, tried)


def _tip_try(su: _Setup, z_in: float, max_iter: int) -> dict[str, Any]:
    """The least-effort design at the inner target ``z_in`` with its tip fit (``fit`` ``None``: unreachable, no fit)."""
    try:
        p = _nominal(su, z_in, max_iter, [], False)
    except InputError:
        return {"inner": z_in, "named": None, "fit": None, "p": None}
    fit, named = _tip_fit(su, p)
    return {"inner": z_in, "named": named, "fit": fit, "p": p}


def _hits(tried: Sequence[Mapping[str, Any]], zeta: float) -> list[Mapping[str, Any]]:
    return [t for t in tried if t["fit"] is not None and abs(t["fit"] / zeta - 1.0) <= TIP_TOL]


def _tip_polish(su: _Setup, zeta: float, start: Mapping[str, Any], max_iter: int) -> dict[str, Any]:
    """Least effort from ``start`` under ``tip fit ≥ target`` and the other constraints (COBYLA, no derivatives).

    The tip fit is a least-squares fit to a simulated response: continuous in the gains between
    the changes of its peak count, without a derivative the solver could use; COBYLA needs none.
    The unmodelled modes and the decay of the other poles are the constraints of :class:`_Problem`.
    """
    prob = _Problem([su.fam], [su.open_zeta], zeta, su.sigma_min, su.p_scale)
    n = su.fam.design_modes

    def tip_gap(p: Array) -> float:
        fit, _ = _tip_fit(su, p)
        return -1.0 if fit is None else fit / zeta - 1.0

    p0 = np.asarray(start["p"], float)
    res = so.minimize(lambda p: float(p @ p) / su.p_scale**2, p0, method="COBYLA",
                      constraints=[{"type": "ineq", "fun": tip_gap},
                                   {"type": "ineq", "fun": lambda p: prob.constraints(p)[n:]}],
                      options={"maxiter": 3 * int(max_iter), "rhobeg": 0.05 * float(np.linalg.norm(p0))})
    p = np.asarray(res.x, float)
    if not (np.all(np.isfinite(p)) and prob.violation(p) <= TARGET_TOL):
        return {"inner": start["inner"], "named": None, "fit": None, "p": None}
    fit, named = _tip_fit(su, p)
    return {"inner": start["inner"], "named": named, "fit": fit, "p": p}


def _tip_choice(su: _Setup, zeta: float, tried: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The least-effort hit of the tip search, else the nearest fit (``met`` false, the reason in numbers)."""
    record = [{k: t[k] for k in ("inner", "named", "fit")} for t in tried]
    hits = _hits(tried, zeta)
    if hits:
        best = min(hits, key=lambda t: float(t["p"] @ t["p"]))
        return {"p": best["p"], "inner": best["inner"], "met": True, "reason": "", "tried": record}
    fits = [t for t in tried if t["fit"] is not None]
    if not fits:
        first = tried[0]
        return {"p": first["p"], "inner": first["inner"], "met": False, "tried": record,
                "reason": f"no tip decay measurable in the linear loop for any inner target in "
                          f"[{su.low:.4g}, {max(t['inner'] for t in tried):.4g}] (a decay fit needs four half-cycle "
                          f"peaks above 1 % of the first: a single pair shows at most zeta {measurable_zeta():.3g})"}
    best = min(fits, key=lambda t: abs(t["fit"] - zeta))
    return {"p": best["p"], "inner": best["inner"], "met": False, "tried": record,
            "reason": f"the linear loop's tip decay fits zeta {min(t['fit'] for t in fits):.4g} to "
                      f"{max(t['fit'] for t in fits):.4g} over the inner targets tried, not the target {zeta:g} "
                      f"(nearest {best['fit']:.4g} at inner target {best['inner']:.4g}; a decay fit shows at most "
                      f"zeta {measurable_zeta():.3g} of a single pair)"}


def _accepted(prob: _Problem, fam: LoopFamily, candidates: Sequence[Array], target: float) -> Array | None:
    """The solver's answer, or else its least-effort iterate, that the loop prediction confirms.

    A candidate must meet the constraints (to :data:`TARGET_TOL`) and its loop prediction,
    :func:`~fsms_design.prediction.predict_parts` with its own eigen-decomposition and mode
    naming, must be stable with the least design-mode damping at the target.  Where a beam mode
    and a servo pair share the beam about equally (slow sampling), which of them is "the beam
    mode" can switch between nearby gains: the solver may end on the side of the switch where
    the well-damped pair carries the name; such a point is rejected.  ``None``: no candidate passes.
    """
    first, *rest = (np.asarray(x, float) for x in candidates)
    order = [first, *sorted(rest, key=prob.effort)]
    for p in order:
        if prob.violation(p) > TARGET_TOL:
            continue
        pred = predict_parts(prob.parts(p), fam.plant, fam.design_modes)
        if pred.stable and any(m.designed for m in pred.modes) and pred.design_zeta >= target * (1.0 - TARGET_TOL):
            return p
    return None


def _warnings(pred: LoopPrediction, zeta: float, robust_out: Mapping[str, Any] | None,
              fit: float | None = None, tip: Mapping[str, Any] | None = None) -> list[str]:
    out = []
    if fit is not None and abs(fit / pred.design_zeta - 1.0) > FIT_GAP:
        out.append(f"loop prediction: the tip decay of the linear loop fits zeta {fit:.4g}, not the design mode's "
                   f"{pred.design_zeta:.4g} (several pole pairs share the beam; the realised damping follows the fit)")
    if tip is not None and not tip["met"]:
        out.append(f"loop prediction: tip decay off the target: {tip['reason']}")
    v = pred.verdict(zeta)
    # with the tip-decay basis only the named mode's target-missed is moot (the fit is compared); instability is not
    if v.status is not Status.OK and (tip is None or v.status is not Status.TARGET_MISSED):
        out.append(f"loop prediction: {v.status.value} ({v.reason})")
    if abs(pred.design_zeta / zeta - 1.0) > 0.01 and robust_out is None and tip is None:
        out.append(f"loop prediction: least design-mode damping {pred.design_zeta:.4g} is not the target {zeta:g}")
    if robust_out is not None and not robust_out["met"]:
        out.append(f"target missed: robust worst case over the scenarios {robust_out['training_worst']:.4g} < target "
                   f"{zeta:g} (no gain found that raises it further)")
    return out


# --------------------------------------------------------------------------- robust: scenarios and validation
def _scenarios(model: FsmsModel, p_modes: int, tinv: Array, ts: float, estimator: str, q_r0: float,
               spec: RobustSpec, p_ref: Array, sigma_min: float) -> dict[str, Any]:
    from ..robustness import DEFAULT_SPREADS, check_spreads, perturbed_rig, sample_factors

    spreads = check_spreads(model.rig, DEFAULT_SPREADS if spec.spreads is None else spec.spreads)
    rng = np.random.default_rng(spec.seed)
    factors = sample_factors(spreads, int(spec.scenarios), rng)
    fams, opens = [], []
    for row in factors:
        plant = FsmsModel(perturbed_rig(model.rig, tuple(spreads), row), p_modes)
        fam = ready_family(loop_family(model, plant, tinv, sample_time=ts, estimator=estimator, q_r0=q_r0), p_ref,
                     sigma_min)
        fams.append(fam)
        opens.append(fam.evaluate(np.zeros_like(p_ref), grad=False).zeta)
    return {"families": fams, "open": opens, "keys": tuple(spreads), "factors": factors, "rng": rng}


def _validate(model: FsmsModel, p_modes: int, tinv: Array, ts: float, estimator: str, q_r0: float, spec: RobustSpec,
              scen: Mapping[str, Any], p_nom: Array, p_rob: Array, prob: _Problem, met: bool,
              servo: ServoGains | None = None) -> dict[str, Any]:
    """Both designs on a fresh validation set: least design-mode damping per sample (unstable: its ζ < 0 or NaN).

    ``p_nom``, ``p_rob``: the variables of ``prob`` (their first ``2n + 2`` entries are the law's
    gains); ``servo``: the robust design's servo when optimised (the nominal design keeps the designed one).
    """
    from ..robustness import perturbed_rig, sample_factors

    keys = scen["keys"]
    factors = sample_factors(_spreads(model, spec), int(spec.validation), scen["rng"])  # after the training draws
    fam0 = prob.fams[0]
    vals: dict[str, list[float]] = {"nominal": [], "robust": []}
    stable: dict[str, list[bool]] = {"nominal": [], "robust": []}
    for row in factors:
        plant = FsmsModel(perturbed_rig(model.rig, keys, row), p_modes)
        parts = replace(fam0.parts, plant_chain=_chain(plant, fam0.parts, q_r0))
        for lab, p in (("nominal", p_nom), ("robust", p_rob)):
            sv = parts.servo if servo is None or lab == "nominal" else servo
            pred = predict_parts(replace(parts, gain=p[: tinv.shape[0]] @ tinv, servo=sv), plant, model.n)
            vals[lab].append(pred.design_zeta if pred.stable else -abs(pred.design_zeta))
            stable[lab].append(pred.stable)

    def stats(v: list[float], s: list[bool]) -> dict[str, Any]:
        a = np.asarray(v, float)
        return {"min": float(np.min(a)), "p05": float(np.percentile(a, 5)), "median": float(np.median(a)),
                "max": float(np.max(a)), "stable_share": float(np.mean(s)), "values": a.tolist()}

    worst = prob.worst(p_rob)
    return {"scenarios": int(spec.scenarios), "validation_samples": int(spec.validation), "seed": int(spec.seed),
            "keys": list(keys), "met": bool(met), "training_worst": worst,
            "training_worst_nominal_design": prob.worst(p_nom),
            "validation": {"nominal": stats(vals["nominal"], stable["nominal"]),
                           "robust": stats(vals["robust"], stable["robust"])},
            "note": "validation: least design-mode damping of the loop prediction per fresh sample (an unstable "
                    "loop counts as minus its damping ratio)"}


def _spreads(model: FsmsModel, spec: RobustSpec) -> dict[str, float]:
    from ..robustness import DEFAULT_SPREADS, check_spreads

    return check_spreads(model.rig, DEFAULT_SPREADS if spec.spreads is None else spec.spreads)


def _chain(plant: FsmsModel, parts: LoopParts, q_r0: float) -> Any:
    from ..sensors import SensorSuite

    return plant_chain_model(plant, SensorSuite(plant, parts.sample_time, parts.servo_sample_time), q_r0)
