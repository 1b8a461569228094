"""Benchmark 2: the realistic sampled-data loop — compiled fast path, plain Python loop, per-sample solve_ivp.

Problem: ``n = 3`` modes, DC motor and amplifier, PID servo with feed-forward, the six
sensors with their analog filters and seeded noise, 12-bit AD/DA converters, the
steady-state Kalman filter, the Eq. 28 law with the IMSC gains and joint regulation, the
rig's sample time (1 ms) and its pluck, ``duration`` seconds (40 s: 40 001 samples).

- *workbench (compiled)*: :func:`fsms_design.simulate.simulate` with ``backend="compiled"``
  (the generated C sample loop; the shared library is cached on disk, so after the first
  run — reported separately — a run builds the CasADi function and loads the cached library);
- *workbench (Python loop)*: the same simulator with ``backend="python"``;
- *per-sample solve_ivp*: :func:`~fsms_design.bench.numpy_models.per_sample_solve_ivp_loop`,
  numpy controller and ``solve_ivp`` (RK45) once per sample, same rig, noise and controller.

Accuracy: the converters make the loop discontinuous: a state error that moves a reading
across an AD/DA code boundary changes a 1 ms voltage pulse by one step, after which the
trajectories separate by far more than the integration error.  The reference is therefore
the workbench's own loop with 16 substeps per sample (converged: it is compared with 8),
the *workbench's* deviation from it is measured, and the per-sample peer must be at least as
close (``max |Δw_tip| <= max(workbench's deviation, 1e-6 m)``).  Its tolerance is loosened
as far as that allows on the first ``search_duration`` seconds, then timed on the whole run.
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
from ..simulate import RealisticLoop, SimulationResult, SimulationSpec, build_loop, simulate
from .common import resolve_rig
from .numpy_models import per_sample_solve_ivp_loop
from .timing import Target, alternate, first_passing, timed

Array = NDArray[np.float64]

RTOLS: tuple[float, ...] = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
ATOL_RATIO = 1e-3
#: Reference substeps per sample (and the coarser one it is checked against).
REFERENCE_SUBSTEPS = (16, 8)


@dataclass(frozen=True)
class SampledConfig:
    """Size of benchmark 2 (see module docstring)."""

    config: Any = None
    n: int = 3
    zeta: float = 0.05
    duration: float = 40.0
    search_duration: float = 4.0
    rounds: int = 3
    accuracy_floor: float = 1e-6


def _law(model: FsmsModel, zeta: float) -> Any:
    return law_from_design(tune(model, "imsc", zeta), "eq28", model=model, joint_regulation=True)


def make_spec(model: FsmsModel, law: Any, duration: float, backend: str = "auto") -> SimulationSpec:
    """The realistic-loop spec of the benchmark (pluck, Kalman filter, seed 0)."""
    return SimulationSpec(model, law, estimator="kalman", disturbance=DisturbanceSpec("pluck"), duration=duration,
                          ideal=False, seed=0, backend=backend)


def fine_model(model: FsmsModel, substeps: int) -> FsmsModel:
    """The same rig with ``simulation.max_step = Ts / substeps`` (a reference with more substeps)."""
    ts = model.rig.control.sample_time
    rig = model.rig.with_values(simulation={"max_step": ts / substeps})
    return FsmsModel(rig, model.n)


def _tip(res: SimulationResult) -> Array:
    if not res.ok:
        raise RuntimeError(f"simulation {res.backend}: {res.status}: {res.message}")
    return np.asarray(res.column("tip_deflection"))


def _dev(a: Array, b: Array) -> float:
    m = min(a.size, b.size)
    if a.size != b.size or not np.all(np.isfinite(a)):
        return math.inf
    return float(np.max(np.abs(a[:m] - b[:m])))


def run(cfg: SampledConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 2; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    model = FsmsModel(resolve_rig(cfg.config), cfg.n)
    law = _law(model, cfg.zeta)
    spec_c = make_spec(model, law, cfg.duration, "compiled")
    spec_p = make_spec(model, law, cfg.duration, "python")
    say("sampled: compiled fast path, first run (may compile)")
    first = timed(lambda: simulate(spec_c))
    backend = first.value.backend
    say("sampled: references with 16 and 8 substeps per sample")
    refs = {s: simulate(make_spec(fine_model(model, s), law, cfg.duration, "compiled")) for s in REFERENCE_SUBSTEPS}
    w_ref = _tip(refs[REFERENCE_SUBSTEPS[0]])
    ref_dev = _dev(_tip(refs[REFERENCE_SUBSTEPS[1]]), w_ref)
    w_wb = _tip(first.value)
    dev_wb = _dev(w_wb, w_ref)
    n_search = make_spec(model, law, cfg.search_duration).n_samples
    allowed_search = max(_dev(w_wb[:n_search], w_ref[:n_search]), cfg.accuracy_floor)
    allowed = max(dev_wb, cfg.accuracy_floor)
    loop_search = build_loop(make_spec(model, law, cfg.search_duration))
    loop_full = build_loop(make_spec(model, law, cfg.duration))
    assert isinstance(loop_full, RealisticLoop)
    tip = model.tip
    n = model.n

    def peer(loop: Any, rtol: float) -> Array:
        states = per_sample_solve_ivp_loop(loop, law, rtol=rtol, atol=ATOL_RATIO * rtol)
        return states[:, 1 : n + 1] @ tip

    def check(rtol: float) -> tuple[bool, dict[str, Any]]:
        say(f"sampled: per-sample solve_ivp, rtol {rtol:g}, first {cfg.search_duration:g} s")
        t = timed(lambda: peer(loop_search, rtol))
        d = _dev(t.value, w_ref[:n_search])
        return d <= allowed_search, {"rtol": rtol, "atol": ATOL_RATIO * rtol, "deviation_m": d, "wall_s": t.wall_s,
                                     "duration_s": cfg.search_duration}

    rtol, search = first_passing(RTOLS, check)
    runners: dict[str, Callable[[], Any]] = {
        "workbench-compiled": lambda: simulate(spec_c),
        "workbench-python": lambda: simulate(spec_p),
    }
    if rtol is not None:
        runners["per-sample-solve_ivp"] = lambda: peer(loop_full, rtol)
    rounds = alternate(runners, cfg.rounds, lambda m: say(f"sampled: {m}"))
    w_py = _tip(rounds.values["workbench-python"])
    accuracy: dict[str, Any] = {
        "reference": {"substeps": REFERENCE_SUBSTEPS[0], "deviation_from_substeps_8_m": ref_dev},
        "workbench-compiled": {"substeps": first.value.info.get("substeps"), "deviation_m": dev_wb,
                               "backend": backend},
        "workbench-python": {"deviation_m": _dev(w_py, w_ref), "difference_from_compiled_m": _dev(w_py, w_wb)},
        "per-sample-solve_ivp": {"rtol": rtol, "atol": None if rtol is None else ATOL_RATIO * rtol, "search": search,
                                 "allowed_m": allowed, "allowed_search_m": allowed_search},
    }
    if rtol is not None:
        d = _dev(rounds.values["per-sample-solve_ivp"], w_ref)
        accuracy["per-sample-solve_ivp"].update(deviation_m=d, passed=d <= allowed)
    wb = rounds.stats("workbench-compiled")
    run_s = [float(rounds.values["workbench-compiled"].info.get("run_s", math.nan))]
    rtf = cfg.duration / wb["median"]
    ratios = {f"{k}/workbench-compiled": rounds.ratio_stats(k, "workbench-compiled")
              for k in runners if k != "workbench-compiled"}
    section = {
        "name": "sampled",
        "title": "Sampled-data realistic loop: compiled fast path vs Python loop vs per-sample solve_ivp",
        "problem": {
            "rig": model.rig.name, "n_modes": n, "sample_time_s": spec_c.sample_time, "samples": spec_c.n_samples,
            "duration_s": cfg.duration, "estimator": "kalman", "law": law.name, "disturbance": "pluck",
            "parts": "DC motor, amplifier, PID servo with feed-forward and anti-windup, 6 sensors with analog "
                     "filters and seeded noise, 12-bit ADC and DAC, steady-state Kalman filter",
            "peer": "numpy controller and scipy solve_ivp (RK45) once per sample, same noise",
        },
        "accuracy": {"check": "max |w_tip - w_tip_ref| <= max(workbench deviation, "
                              f"{cfg.accuracy_floor:g} m) against the 16-substep reference",
                     "runners": accuracy},
        "repetitions": cfg.rounds, "order": list(rounds.order),
        "first_run_s": first.wall_s, "backend": backend,
        "compile_note": str(first.value.info.get("compile_note", "")),
        "times_s": {k: rounds.stats(k) for k in rounds.order},
        "ratios": ratios,
        "real_time_factor": {"wall": rtf, "sample_loop_only": cfg.duration / run_s[0] if run_s[0] > 0 else None},
    }
    note_rtf = (f"{cfg.duration:g} s simulated / median wall {wb['median']:.4g} s of simulate() "
                f"(backend {backend}; loop alone {run_s[0]:.4g} s)")
    key = "per-sample-solve_ivp/workbench-compiled"
    if key in ratios:
        t_ivp = Target("sampled: speed-up vs per-sample solve_ivp loop at equal accuracy", 50.0, "at_least",
                       ratios[key]["median"], "x",
                       f"median of {ratios[key]['n']} paired ratios; solve_ivp RK45 at rtol {rtol:g}")
    else:
        t_ivp = Target("sampled: speed-up vs per-sample solve_ivp loop at equal accuracy", 50.0, "at_least", None,
                       "x", "the per-sample loop met the accuracy at no tolerance tried")
    targets = [Target("sampled: real-time factor of the compiled fast path (n = 3, 1 ms, Kalman)", 160.0,
                      "at_least", rtf, "x real time", note_rtf), t_ivp]
    return section, targets
