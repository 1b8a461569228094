"""Benchmark 1: the continuous-time closed loop against python-control and scipy.

Problem: ``n = 3`` modes on the rig, the paper's Eq. 28 law with the IMSC gains and the
design's joint regulation (``law_from_design(tune(model, "imsc", ζ), "eq28",
joint_regulation=True)``), ideal sensors, after the rig's pluck, for ``duration`` seconds,
output every ``Ts`` (the rig's sample time: 40 001 samples for 40 s at 1 ms).

- *workbench*: :func:`fsms_design.sim.simulate` with ``ideal=True`` (the continuous
  loop with its default integrator and backend), timed end to end per call;
- *python-control*: :class:`control.NonlinearIOSystem` (``nlsys``) of the numpy right-hand
  side :class:`~fsms_design.bench.numpy_models.IdealLoopRhs` and
  :func:`control.input_output_response` (its default ``RK45`` method);
- *scipy LSODA*, *scipy Radau*: :func:`scipy.integrate.solve_ivp` on the same numpy function.

Accuracy: every runner's tip deflection on the sample grid is compared with a reference
(``solve_ivp`` DOP853 at ``rtol = 1e-13``, ``atol = 1e-16``); a runner passes if the largest
error is at most ``accuracy`` (1e-6 m).  Each peer's tolerance is loosened as far as the
accuracy allows (``rtol`` from 1e-2 down by decades, ``atol = 1e-3 · rtol``: the first that
passes is the one timed); the workbench runs with its own defaults.

Timing.  Every runner's one-time setup is done before the timed rounds and reused by
them: the peers' numpy right-hand side (built with the problem; its tables are computed on
the first call of the tolerance search), and the workbench's built sample function (graph,
generated C, loaded library: ``simulate``'s in-memory function cache, filled by the
accuracy run, which is reported separately as ``first_run_s`` with its build/run split).
The python-control system object is made inside each timed call (~20 µs).  The targets use
these warm calls.  Because the peers' setup costs next to nothing while the workbench's does
not, a *workbench-cold* runner is timed in the same rounds: the function cache is cleared
before each call, so every call rebuilds the graph and C source and reloads the library
(the compiled library on disk is kept, as after the first run on a machine); its ratios
are reported beside the targets' (``python-control/workbench-cold`` …).

The workbench's continuous loop has a perfect acceleration servo: the motor and the PID
servo exist only in its sampled loop (benchmark 2), so they are not part of this problem.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..controller import law_from_design
from ..design import tune
from ..model import FsmsModel
from ..plant import DisturbanceSpec, initial_mechanical_state
from ..sim import SimulationResult, SimulationSpec, clear_function_cache, simulate
from .common import resolve_rig
from .numpy_models import IdealLoopRhs
from .timing import Target, alternate, first_passing, timed

Array = NDArray[np.float64]

#: Peer tolerances tried, loose to tight (``atol = ATOL_RATIO · rtol``).
RTOLS: tuple[float, ...] = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
#: Absolute tolerance per unit of relative tolerance: the states are ~1e-3 (modal
#: coordinates [m]) to ~1e-1 (joint rate [rad/s]), so 1e-3 · rtol is below rtol of every one.
ATOL_RATIO = 1e-3
REFERENCE = {"method": "DOP853", "rtol": 1e-13, "atol": 1e-16}


@dataclass(frozen=True)
class ContinuousConfig:
    """Size of benchmark 1.

    Attributes
    ----------
    config
        A :class:`~fsms_design.config.Rig`, a preset name or a file (``None``: the default preset).
    n
        Assumed modes.
    zeta
        IMSC damping target.
    duration
        Simulated time [s].
    rounds
        Timed repetitions of each runner (alternated).
    accuracy
        Largest tip-deflection error allowed against the reference [m].
    """

    config: Any = None
    n: int = 3
    zeta: float = 0.05
    duration: float = 40.0
    rounds: int = 5
    accuracy: float = 1e-6


@dataclass(frozen=True, eq=False)
class ContinuousProblem:
    """The benchmark's model, law, spec and the numpy right-hand side of the same loop."""

    model: FsmsModel
    law: Any
    spec: SimulationSpec
    rhs: IdealLoopRhs
    x0: Array
    t: Array

    @property
    def tip(self) -> Array:
        """``φ(L)``."""
        return self.model.tip

    def tip_deflection(self, states: Array) -> Array:
        """Tip deflection [m] of states ``(N, 2n+2)``."""
        n = self.model.n
        return states[:, 1 : n + 1] @ self.tip


def build_problem(cfg: ContinuousConfig) -> ContinuousProblem:
    """Model, IMSC design and law, simulation spec and numpy right-hand side of benchmark 1."""
    model = FsmsModel(resolve_rig(cfg.config), cfg.n)
    design = tune(model, "imsc", cfg.zeta)
    law = law_from_design(design, "eq28", model=model, joint_regulation=True)
    # The peers integrate the same n-mode model, so the workbench runs it as its plant too (P = n).
    spec = SimulationSpec(model, law, disturbance=DisturbanceSpec("pluck"), duration=cfg.duration, ideal=True,
                          plant_modes=model.n)
    x0 = initial_mechanical_state(model, spec.disturbance, spec.q_r0)
    t = np.arange(spec.n_samples) * spec.sample_time
    return ContinuousProblem(model, law, spec, IdealLoopRhs(model, law), x0, t)


# --------------------------------------------------------------------------- runners
def run_workbench_result(p: ContinuousProblem) -> SimulationResult:
    """The workbench's continuous loop (raises if the run did not complete)."""
    res = simulate(p.spec)
    if not res.ok or res.n_time != p.t.size:
        raise RuntimeError(f"workbench continuous loop: {res.status}: {res.message}")
    return res


def run_workbench(p: ContinuousProblem) -> Array:
    """Tip deflection from the workbench's continuous loop."""
    return np.asarray(run_workbench_result(p).column("tip_deflection"))


def run_workbench_cold(p: ContinuousProblem) -> Array:
    """As :func:`run_workbench` after clearing the in-memory function cache (rebuild, reload)."""
    clear_function_cache()
    return run_workbench(p)


def describe_run(res: SimulationResult) -> str:
    """Backend and integrator of a workbench run, in words."""
    info = res.info
    parts = [f"backend {res.backend}"]
    for key in ("integrator", "substeps", "step_s", "compile_note"):
        if key in info and info[key] not in (None, ""):
            parts.append(f"{key} {info[key]}")
    return "simulate(ideal=True) defaults: " + ", ".join(parts)


def run_solve_ivp(p: ContinuousProblem, method: str, rtol: float, atol: float) -> Array:
    """Tip deflection from ``solve_ivp`` on the numpy right-hand side."""
    sol = solve_ivp(p.rhs, (0.0, float(p.t[-1])), p.x0, method=method, t_eval=p.t, rtol=rtol, atol=atol)
    if sol.status != 0:
        raise RuntimeError(f"solve_ivp {method}: {sol.message}")
    return p.tip_deflection(sol.y.T)


def run_python_control(p: ContinuousProblem, rtol: float, atol: float, method: str = "RK45") -> Array:
    """Tip deflection from python-control's ``nlsys`` + ``input_output_response``."""
    import control as ct

    nx = 2 * p.model.n + 2
    rhs = p.rhs

    def update(t: float, x: Array, u: Array, params: dict[str, Any]) -> Array:
        return rhs(t, x)

    sys = ct.nlsys(update, None, inputs=0, outputs=nx, states=nx, name="fsms_ideal_loop")
    resp = ct.input_output_response(sys, timepts=p.t, inputs=0.0, initial_state=p.x0, solve_ivp_method=method,
                                    solve_ivp_kwargs={"rtol": rtol, "atol": atol})
    return p.tip_deflection(np.asarray(resp.states).T)


def peer_runners(p: ContinuousProblem) -> dict[str, Callable[[float], Array]]:
    """Each peer as a function of its relative tolerance."""
    return {
        "python-control": lambda r: run_python_control(p, r, ATOL_RATIO * r),
        "scipy-LSODA": lambda r: run_solve_ivp(p, "LSODA", r, ATOL_RATIO * r),
        "scipy-Radau": lambda r: run_solve_ivp(p, "Radau", r, ATOL_RATIO * r),
    }


def reference(p: ContinuousProblem) -> tuple[Array, float]:
    """The reference tip deflection and its wall time [s]."""
    t = timed(lambda: run_solve_ivp(p, REFERENCE["method"], REFERENCE["rtol"], REFERENCE["atol"]))
    return t.value, t.wall_s


def max_error(w: Array, w_ref: Array) -> float:
    """Largest absolute difference of two tip-deflection series [m] (inf if shapes differ or NaN)."""
    if w.shape != w_ref.shape or not np.all(np.isfinite(w)):
        return float("inf")
    return float(np.max(np.abs(w - w_ref)))


def tune_tolerance(run: Callable[[float], Array], w_ref: Array, accuracy: float,
                   rtols: tuple[float, ...] = RTOLS) -> tuple[float | None, list[dict[str, Any]]]:
    """The loosest ``rtol`` whose run meets ``accuracy``, and the record of every try."""

    def check(r: float) -> tuple[bool, dict[str, Any]]:
        try:
            t = timed(lambda: run(r))
            err = max_error(t.value, w_ref)
            rec = {"rtol": r, "atol": ATOL_RATIO * r, "error_m": err, "wall_s": t.wall_s}
        except (RuntimeError, ValueError, ArithmeticError) as exc:
            err = float("inf")
            rec = {"rtol": r, "atol": ATOL_RATIO * r, "error_m": None, "failed": str(exc)[:200]}
        return err <= accuracy, rec

    return first_passing(rtols, check)


# --------------------------------------------------------------------------- the benchmark
def run(cfg: ContinuousConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 1: accuracy checks, tolerance tuning, then alternating timed rounds.

    Returns
    -------
    section, targets
        The JSON section of the benchmark and its targets.
    """
    say = progress or (lambda _m: None)
    p = build_problem(cfg)
    say("continuous: reference (DOP853, rtol 1e-13)")
    w_ref, ref_s = reference(p)
    say("continuous: workbench accuracy")
    first = timed(lambda: run_workbench_result(p))
    w_first = np.asarray(first.value.column("tip_deflection"))
    accuracy: dict[str, Any] = {"workbench": {"error_m": max_error(w_first, w_ref),
                                              "settings": describe_run(first.value),
                                              "first_run_s": first.wall_s}}
    accuracy["workbench"]["passed"] = accuracy["workbench"]["error_m"] <= cfg.accuracy
    runners: dict[str, Callable[[], Any]] = {"workbench": lambda: run_workbench(p),
                                             "workbench-cold": lambda: run_workbench_cold(p)}
    for name, run_peer in peer_runners(p).items():
        say(f"continuous: tuning {name}")
        rtol, records = tune_tolerance(run_peer, w_ref, cfg.accuracy)
        accuracy[name] = {"rtol": rtol, "atol": None if rtol is None else ATOL_RATIO * rtol,
                          "error_m": records[-1].get("error_m"), "passed": rtol is not None, "search": records}
        if rtol is not None:
            runners[name] = (lambda f, r: (lambda: f(r)))(run_peer, rtol)
    rounds = alternate(runners, cfg.rounds, lambda m: say(f"continuous: {m}"))
    for name in runners:
        if name in accuracy:
            accuracy[name]["timed_error_m"] = max_error(rounds.values[name], w_ref)
    accuracy["workbench"]["cold_identical"] = bool(np.array_equal(rounds.values["workbench-cold"],
                                                                  rounds.values["workbench"]))
    ratios = {f"{k}/workbench": rounds.ratio_stats(k, "workbench") for k in runners if k != "workbench"}
    ratios.update({f"{k}/workbench-cold": rounds.ratio_stats(k, "workbench-cold") for k in runners
                   if not k.startswith("workbench")})
    section = _section(cfg, p, first, rounds, accuracy, ratios, ref_s)
    targets = [
        _ratio_target("continuous: speed-up vs python-control at equal accuracy", 50.0, ratios, "python-control",
                      accuracy),
        _ratio_target("continuous: speed-up vs scipy LSODA at equal accuracy", 10.0, ratios, "scipy-LSODA",
                      accuracy),
    ]
    return section, targets


def _section(cfg: ContinuousConfig, p: ContinuousProblem, first: Any, rounds: Any, accuracy: dict[str, Any],
             ratios: dict[str, Any], ref_s: float) -> dict[str, Any]:
    """The benchmark's JSON section."""
    return {
        "name": "continuous",
        "title": "Continuous-time closed loop (ideal sensors): workbench vs python-control and scipy",
        "problem": {
            "rig": p.model.rig.name, "n_modes": p.model.n, "states": 2 * p.model.n + 2,
            "law": getattr(p.law, "name", "eq28"), "design": f"imsc, zeta = {cfg.zeta:g}",
            "disturbance": asdict(p.spec.disturbance), "duration_s": cfg.duration,
            "output_samples": int(p.t.size), "sample_time_s": p.spec.sample_time,
            "servo": "perfect acceleration servo (the workbench's continuous loop has no motor or PID; "
                     "those run in its sampled loop, benchmark 2)",
            "peer_rhs": "numpy (IdealLoopRhs: the same equations from the model's numeric blocks)",
            "python_control_method": "RK45 (input_output_response default)",
        },
        "accuracy": {"check": f"max |w_tip - w_tip_ref| over the output grid <= {cfg.accuracy:g} m",
                     "reference": {**REFERENCE, "wall_s": ref_s}, "runners": accuracy,
                     "peer_tolerances": f"rtol from {RTOLS[0]:g} down by decades, atol = {ATOL_RATIO:g} rtol; "
                                        "the loosest that passes is timed"},
        "repetitions": cfg.rounds, "order": list(rounds.order),
        "workbench_split_s": {k: first.value.info.get(k) for k in ("build_s", "run_s", "wall_s")},
        "timing": "warm calls for every runner (one-time setup reused, see the module docstring); "
                  "workbench-cold rebuilds its sample function every call",
        "times_s": {k: rounds.stats(k) for k in rounds.order},
        "ratios": ratios,
    }


def _ratio_target(name: str, threshold: float, ratios: dict[str, Any], peer: str,
                  accuracy: dict[str, Any]) -> Target:
    key = f"{peer}/workbench"
    if key not in ratios:
        return Target(name, threshold, "at_least", None, "x", f"{peer} did not reach the accuracy at any tolerance")
    med = ratios[key]["median"]
    note = (f"median of {ratios[key]['n']} paired ratios (range {ratios[key]['min']:.3g}..{ratios[key]['max']:.3g}); "
            f"{peer} at rtol {accuracy[peer]['rtol']:g}")
    cold = ratios.get(f"{peer}/workbench-cold")
    if cold is not None and cold["median"] is not None:
        note += f"; {cold['median']:.3g}x against the workbench rebuilding its sample function every call"
    if not accuracy["workbench"]["passed"]:
        note += f"; the workbench itself missed the accuracy ({accuracy['workbench']['error_m']:.3g} m)"
    return Target(name, threshold, "at_least", med, "x", note)
