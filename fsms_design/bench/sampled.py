"""Benchmark 2: the realistic sampled-data loop — compiled fast path, plain Python loop, per-sample solve_ivp.

Problem: ``n = 3`` modes, DC motor and amplifier, PID servo with feed-forward, the six
sensors with their analog filters and seeded noise, 12-bit AD/DA converters, the
steady-state Kalman filter, the Eq. 28 law with the IMSC gains and joint regulation, the
rig's sample time (1 ms) and its pluck, ``duration`` seconds (40 s: 40 001 samples).

- *workbench (compiled)*: :func:`fsms_design.sim.simulate` with ``backend="compiled"``
  (the generated C sample loop; the shared library is cached on disk and the built function
  in memory, so after the first run — reported separately — a run reuses both; the Python
  loop below likewise reuses its built split functions);
- *workbench (Python loop)*: the same simulator with ``backend="python"``;
- *per-sample solve_ivp*: :func:`~fsms_design.bench.numpy_models.per_sample_solve_ivp_loop`,
  numpy controller and ``solve_ivp`` (RK45) once per sample, same rig, noise and controller,
  at scipy's default tolerances (``rtol = 1e-3``, ``atol = 1e-6``: the straightforward loop,
  timed for the target), and tuned to the workbench's accuracy (below).

Accuracy.  The converters make the loop discontinuous: once two runs read one AD (or write
one DA) code differently, the next voltage differs by a code step and the trajectories
separate by far more than any integration error (over 40 s every pair of runs, even the
reference with 8 and with 16 substeps per sample, ends up ~1e-4 m apart).  The integration
error is therefore measured *before the codes first differ*: against the workbench's own
loop with 16 substeps per sample (the reference), each runner's tip deflection over the
samples up to its first code difference (common to the runners compared) gives its error;
the whole-run deviations are reported too.  The tuned peer is the loosest ``rtol`` (from
1e-3 down by decades, ``atol = 1e-3 rtol``) whose error is at most the workbench's, searched
and timed (alternating with the workbench on the same length) over ``search_duration``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controller import law_from_design
from ..design import tune
from ..model import FsmsModel
from ..plant import DisturbanceSpec
from ..sensors import CHANNELS
from ..sim import SimulationResult, SimulationSpec, build_loop, simulate
from .common import resolve_rig
from .numpy_models import PeerRun, per_sample_solve_ivp_loop
from .timing import Target, alternate, first_passing, timed

Array = NDArray[np.float64]

RTOLS: tuple[float, ...] = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
ATOL_RATIO = 1e-3
#: scipy's default tolerances of ``solve_ivp``.
DEFAULT_TOL = (1e-3, 1e-6)
#: Reference substeps per sample (and the coarser one it is checked against).
REFERENCE_SUBSTEPS = (16, 8)
#: Readings that differ by more than this [V] count as different codes (codes are LSB multiples).
CODE_TOL = 1e-9


@dataclass(frozen=True)
class SampledConfig:
    """Size of benchmark 2 (see module docstring)."""

    config: Any = None
    n: int = 3
    zeta: float = 0.05
    duration: float = 40.0
    search_duration: float = 1.0
    rounds: int = 3
    search_rounds: int = 2


@dataclass(frozen=True)
class Trace:
    """What the accuracy check needs of a run: tip deflection and the converter codes per sample."""

    tip: Array
    codes: Array

    @classmethod
    def of_result(cls, res: SimulationResult) -> Trace:
        """From a workbench result (raises if the run did not complete)."""
        if not res.ok:
            raise RuntimeError(f"simulation {res.backend}: {res.status}: {res.message}")
        cols = [res.column(f"adc_{c}") for c in CHANNELS] + [res.column("voltage")]
        return cls(np.asarray(res.column("tip_deflection")), np.column_stack(cols))

    @classmethod
    def of_peer(cls, run: PeerRun, model: FsmsModel) -> Trace:
        """From the per-sample solve_ivp loop."""
        n = model.n
        return cls(run.states[:, 1 : n + 1] @ model.tip, np.column_stack([run.adc_volts, run.voltage]))


def first_code_difference(a: Trace, b: Trace) -> int:
    """Index of the first sample whose converter codes differ (the length if none does)."""
    m = min(a.codes.shape[0], b.codes.shape[0])
    diff = np.any(np.abs(a.codes[:m] - b.codes[:m]) > CODE_TOL, axis=1)
    idx = np.flatnonzero(diff)
    return int(idx[0]) if idx.size else m


def window_error(run: Trace, ref: Trace, end: int) -> float:
    """``max |w_tip − w_ref|`` over samples ``0..end`` (the state at ``end`` precedes any different code)."""
    k = min(end + 1, run.tip.size, ref.tip.size)
    if not np.all(np.isfinite(run.tip[:k])):
        return math.inf
    return float(np.max(np.abs(run.tip[:k] - ref.tip[:k])))


def whole_deviation(run: Trace, ref: Trace) -> float:
    """``max |w_tip − w_ref|`` over the whole run (dominated by code differences)."""
    if run.tip.size != ref.tip.size or not np.all(np.isfinite(run.tip)):
        return math.inf
    return float(np.max(np.abs(run.tip - ref.tip)))


def _law(model: FsmsModel, zeta: float) -> Any:
    return law_from_design(tune(model, "imsc", zeta), "eq28", model=model, joint_regulation=True)


def make_spec(model: FsmsModel, law: Any, duration: float, backend: str = "auto") -> SimulationSpec:
    """The realistic-loop spec of the benchmark (pluck, Kalman filter, seed 0).

    Like for like with the per-sample peer, which models the design's ``n`` modes (with the
    whole sensor chain, anti-alias filters included): the plant is the design model
    (``P = n``).  The default truth plant is timed on its own.
    """
    return SimulationSpec(model, law, estimator="kalman", disturbance=DisturbanceSpec("pluck"), duration=duration,
                          ideal=False, seed=0, backend=backend, plant_modes=model.n)



def fine_model(model: FsmsModel, substeps: int) -> FsmsModel:
    """The same rig with ``simulation.max_step = Ts / substeps`` (a reference with more substeps)."""
    ts = model.rig.control.sample_time
    rig = model.rig.with_values(simulation={"max_step": ts / substeps})
    return FsmsModel(rig, model.n)


@dataclass(frozen=True, eq=False)
class _Setup:
    model: FsmsModel
    law: Any

    def spec(self, duration: float, backend: str = "compiled") -> SimulationSpec:
        return make_spec(self.model, self.law, duration, backend)

    def workbench(self, duration: float, backend: str = "compiled") -> SimulationResult:
        return simulate(self.spec(duration, backend))

    def reference(self, duration: float, substeps: int) -> Trace:
        return Trace.of_result(simulate(make_spec(fine_model(self.model, substeps), self.law, duration, "compiled")))

    def peer(self, duration: float, rtol: float, atol: float) -> PeerRun:
        return per_sample_solve_ivp_loop(build_loop(self.spec(duration, "auto")), self.law, rtol=rtol, atol=atol)


def _accuracy(run: Trace, ref: Trace, wb: Trace) -> dict[str, Any]:
    """Code-difference windows and errors of a run against the reference (and the workbench's on the same window)."""
    k_run = first_code_difference(run, ref)
    k_wb = first_code_difference(wb, ref)
    common = min(k_run, k_wb)
    return {"first_code_difference_sample": k_run, "common_window_samples": common + 1,
            "window_error_m": window_error(run, ref, common), "workbench_window_error_m": window_error(wb, ref, common),
            "whole_run_deviation_m": whole_deviation(run, ref)}


def run(cfg: SampledConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 2; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    model = FsmsModel(resolve_rig(cfg.config), cfg.n)
    st = _Setup(model, _law(model, cfg.zeta))
    say("sampled: compiled fast path, first run (may compile)")
    first = timed(lambda: st.workbench(cfg.duration))
    wb = Trace.of_result(first.value)
    say("sampled: references with 16 and 8 substeps per sample")
    ref = st.reference(cfg.duration, REFERENCE_SUBSTEPS[0])
    ref_check = _accuracy(st.reference(cfg.duration, REFERENCE_SUBSTEPS[1]), ref, wb)
    rtol_eq, search = _equal_accuracy_rtol(cfg, st, ref, wb, say)
    runners: dict[str, Callable[[], Any]] = {
        "workbench-compiled": lambda: st.workbench(cfg.duration, "compiled"),
        "workbench-python": lambda: st.workbench(cfg.duration, "python"),
        "per-sample-solve_ivp": lambda: st.peer(cfg.duration, *DEFAULT_TOL),
    }
    rounds = alternate(runners, cfg.rounds, lambda m: say(f"sampled: {m}"))
    accuracy: dict[str, Any] = {
        "reference": {"substeps": REFERENCE_SUBSTEPS[0],
                      f"substeps_{REFERENCE_SUBSTEPS[1]}_vs_reference": ref_check},
        "workbench-compiled": {"substeps": first.value.info.get("substeps"), "backend": first.value.backend,
                               **_accuracy(wb, ref, wb)},
        "workbench-python": {"difference_from_compiled_m": whole_deviation(
            Trace.of_result(rounds.values["workbench-python"]), wb)},
        "per-sample-solve_ivp": {"rtol": DEFAULT_TOL[0], "atol": DEFAULT_TOL[1], "tolerances": "scipy defaults",
                                 **_accuracy(Trace.of_peer(rounds.values["per-sample-solve_ivp"], model), ref, wb)},
        "per-sample-solve_ivp-tuned": {"rtol": rtol_eq, "atol": None if rtol_eq is None else ATOL_RATIO * rtol_eq,
                                       "search": search,
                                       "criterion": "window error <= the workbench's on the same window"},
    }
    tuned = _tuned_timing(cfg, st, rtol_eq, say)
    section = _section(cfg, st, first, rounds, accuracy, tuned)
    return section, _targets(cfg, section, rtol_eq)


def _equal_accuracy_rtol(cfg: SampledConfig, st: _Setup, ref: Trace, wb: Trace,
                         say: Callable[[str], None]) -> tuple[float | None, list[dict[str, Any]]]:
    """The loosest ``rtol`` of the per-sample peer that is as accurate as the workbench on the search window."""
    n_search = st.spec(cfg.search_duration).n_samples
    ref_s, wb_s = Trace(ref.tip[:n_search], ref.codes[:n_search]), Trace(wb.tip[:n_search], wb.codes[:n_search])

    def check(rtol: float) -> tuple[bool, dict[str, Any]]:
        say(f"sampled: per-sample solve_ivp, rtol {rtol:g}, first {cfg.search_duration:g} s")
        t = timed(lambda: st.peer(cfg.search_duration, rtol, ATOL_RATIO * rtol))
        acc = _accuracy(Trace.of_peer(t.value, st.model), ref_s, wb_s)
        ok = acc["window_error_m"] <= max(acc["workbench_window_error_m"], 1e-12)
        return ok, {"rtol": rtol, "atol": ATOL_RATIO * rtol, "wall_s": t.wall_s, **acc}

    return first_passing(RTOLS, check)


def _tuned_timing(cfg: SampledConfig, st: _Setup, rtol_eq: float | None,
                  say: Callable[[str], None]) -> dict[str, Any]:
    """The workbench against the peer tuned to its accuracy, on the search window (empty if none was found)."""
    if rtol_eq is not None and rtol_eq == DEFAULT_TOL[0] and math.isclose(ATOL_RATIO * rtol_eq, DEFAULT_TOL[1]):
        return {"same_as": "per-sample-solve_ivp", "note": "scipy's default tolerances already meet the "
                "workbench's accuracy on the common window: the timed straightforward loop is at equal accuracy"}
    if rtol_eq is None:
        return {}
    tuned_rounds = alternate({"workbench-compiled": lambda: st.workbench(cfg.search_duration, "compiled"),
                              "per-sample-solve_ivp-tuned": lambda: st.peer(cfg.search_duration, rtol_eq,
                                                                           ATOL_RATIO * rtol_eq)},
                             cfg.search_rounds, lambda m: say(f"sampled, {cfg.search_duration:g} s: {m}"))
    return {"duration_s": cfg.search_duration, "repetitions": cfg.search_rounds,
            "times_s": {k: tuned_rounds.stats(k) for k in tuned_rounds.order},
            "ratio": tuned_rounds.ratio_stats("per-sample-solve_ivp-tuned", "workbench-compiled")}


def _section(cfg: SampledConfig, st: _Setup, first: Any, rounds: Any, accuracy: dict[str, Any],
             tuned: dict[str, Any]) -> dict[str, Any]:
    """The benchmark's JSON section."""
    compiled = rounds.values["workbench-compiled"]
    run_s = float(compiled.info.get("run_s", math.nan))
    spec = st.spec(cfg.duration)
    return {
        "name": "sampled",
        "title": "Sampled-data realistic loop: compiled fast path vs Python loop vs per-sample solve_ivp",
        "problem": {
            "rig": st.model.rig.name, "n_modes": st.model.n, "sample_time_s": spec.sample_time,
            "samples": spec.n_samples, "duration_s": cfg.duration, "estimator": "kalman",
            "law": st.law.name, "disturbance": "pluck",
            "parts": "DC motor, amplifier, PID servo with feed-forward and anti-windup, 6 sensors with analog "
                     "filters and seeded noise, 12-bit ADC and DAC, steady-state Kalman filter",
            "peer": "numpy controller and scipy solve_ivp (RK45) once per sample, same noise",
        },
        "accuracy": {"check": "integration error before the converter codes first differ from the 16-substep "
                              "reference's (max |w_tip - w_ref| over that window); whole-run deviations are "
                              "dominated by code differences and only reported",
                     "runners": accuracy},
        "repetitions": cfg.rounds, "order": list(rounds.order),
        "first_run_s": first.wall_s, "backend": first.value.backend,
        "workbench_split_s": {k: compiled.info.get(k) for k in ("build_s", "run_s", "wall_s")},
        "compile_note": str(first.value.info.get("compile_note", "")),
        "times_s": {k: rounds.stats(k) for k in rounds.order},
        "ratios": {f"{k}/workbench-compiled": rounds.ratio_stats(k, "workbench-compiled")
                   for k in rounds.order if k != "workbench-compiled"},
        "equal_accuracy": tuned,
        "real_time_factor": {"wall": cfg.duration / rounds.stats("workbench-compiled")["median"],
                             "sample_loop_only": cfg.duration / run_s if run_s > 0 else None},
    }


def _targets(cfg: SampledConfig, section: dict[str, Any], rtol_eq: float | None) -> list[Target]:
    """The issue's targets: real-time factor and speed-up over the per-sample peer."""
    rtf = section["real_time_factor"]["wall"]
    run_s = section["workbench_split_s"]["run_s"]
    note_rtf = (f"{cfg.duration:g} s simulated / median wall {section['times_s']['workbench-compiled']['median']:.4g}"
                f" s of simulate() (backend {section['backend']}; sample loop alone {float(run_s or math.nan):.4g} s)")
    key = "per-sample-solve_ivp/workbench-compiled"
    ratio = section["ratios"][key]
    tuned = section["equal_accuracy"]
    extra = ""
    if "same_as" in tuned:
        extra = " (already at least as accurate as the workbench before the codes differ)"
    elif tuned:
        extra = (f"; tuned to the workbench's accuracy (rtol {rtol_eq:g}) it is {tuned['ratio']['median']:.3g}x "
                 f"slower on {cfg.search_duration:g} s")
    return [
        Target("sampled: real-time factor of the compiled fast path (n = 3, 1 ms, Kalman)", 160.0, "at_least", rtf,
               "x real time", note_rtf),
        Target("sampled: speed-up vs per-sample solve_ivp loop", 50.0, "at_least", ratio["median"], "x",
               f"median of {ratio['n']} paired ratios, solve_ivp at its default tolerances{extra}"),
    ]
