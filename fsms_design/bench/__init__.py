"""Benchmarks against the tools users would otherwise use (``fsms-design bench``, ``make bench``).

Six benchmarks, each a module with a frozen size description and ``run(config, progress)``
returning its JSON section and its :class:`~fsms_design.bench.timing.Target` list:

1. :mod:`.continuous` — the continuous-time closed loop vs python-control and scipy;
2. :mod:`.sampled` — the realistic sampled-data loop: compiled fast path vs plain Python loop
   vs a per-sample ``solve_ivp`` loop, and its real-time factor;
3. :mod:`.mpc_step` — MPC time per step: the dense (DAQP) controller vs DAQP cold-started,
   PIQP, OSQP, cvxpy and do-mpc (IPOPT) on the same QP, plus a larger case and the LTV MPC;
4. :mod:`.design_rate` — a damping-target sweep and the robustness Monte Carlo on 1 and 2 processes;
5. :mod:`.truth_plant` — the realistic loop on the default truth plant (real-time factor, against
   the per-sample ``solve_ivp`` loop) and the exact loop prediction (against linearising the
   simulator numerically);
6. :mod:`.optimize_speed` — the loop-aware gain optimisation, nominal and robust (no peer).

Every section states the problem size, the accuracy check, the repetitions, median and
spread of the times, and pair-by-pair ratios of alternated runs (:mod:`.timing`).
:func:`run_benchmarks` runs them (``quick`` = reduced sizes) and :func:`write_report` writes
``results.json`` and ``index.html`` atomically.  The peers are in the optional ``bench`` extra
(``pip install 'fsms-design[bench]'``); a missing peer fails its benchmark, not the run.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io import OutputSet, finite_jsonable
from ..provenance import git_commit, package_versions
from . import continuous, design_rate, mpc_step, optimize_speed, sampled, truth_plant
from .timing import Target

#: Benchmark names in run order.
BENCHMARKS: tuple[str, ...] = ("continuous", "sampled", "mpc", "design", "truth", "optimize")
#: Report format marker.
FORMAT = "fsms-design-bench"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class Sizes:
    """The benchmarks' configurations."""

    continuous: continuous.ContinuousConfig
    sampled: sampled.SampledConfig
    mpc: mpc_step.MpcConfig
    design: design_rate.DesignConfig
    truth: truth_plant.TruthConfig
    optimize: optimize_speed.OptimizeConfig


def sizes(quick: bool = False, config: str | None = None) -> Sizes:
    """Full sizes (the issue's problems), or reduced ones (``quick``: about a minute in all)."""
    if quick:
        return Sizes(
            continuous.ContinuousConfig(config=config, duration=4.0, rounds=2),
            sampled.SampledConfig(config=config, duration=2.0, search_duration=0.5, rounds=2, search_rounds=1),
            mpc_step.MpcConfig(config=config, duration=1.0),
            design_rate.DesignConfig(config=config, targets=10, mc_quick=True),
            truth_plant.TruthConfig(config=config, duration=4.0, peer_duration=0.5, rounds=2, predictions=10),
            optimize_speed.quick(config),
        )
    return Sizes(continuous.ContinuousConfig(config=config), sampled.SampledConfig(config=config),
                 mpc_step.MpcConfig(config=config), design_rate.DesignConfig(config=config),
                 truth_plant.TruthConfig(config=config), optimize_speed.OptimizeConfig(config=config))


_RUNNERS: dict[str, Callable[..., tuple[dict[str, Any], list[Target]]]] = {
    "continuous": continuous.run, "sampled": sampled.run, "mpc": mpc_step.run, "design": design_rate.run,
    "truth": truth_plant.run, "optimize": optimize_speed.run,
}

#: Targets of each benchmark by name (listed as not met when the benchmark fails).
_EXPECTED: dict[str, tuple[tuple[str, float, str, str], ...]] = {
    "continuous": (("continuous: speed-up vs python-control at equal accuracy", 50.0, "at_least", "x"),
                   ("continuous: speed-up vs scipy LSODA at equal accuracy", 10.0, "at_least", "x")),
    "sampled": (("sampled: real-time factor of the compiled fast path (n = 3, 1 ms, Kalman)", 160.0, "at_least",
                 "x real time"),
                ("sampled: speed-up vs per-sample solve_ivp loop", 50.0, "at_least", "x")),
    "mpc": (("mpc: median time per step (n = 2, N = 50)", 0.05, "at_most", "ms"),
            ("mpc: median vs the cold-started DAQP peer (ratio of medians)", 1.0, "at_least", "x"),
            ("mpc: p99 time per step", 0.3, "at_most", "ms"),
            ("mpc: max time per step after the first solve", 2.0, "at_most", "ms"),
            ("mpc: speed-up vs do-mpc (IPOPT) on the same problem", 15.0, "at_least", "x"),
            ("mpc: closed-loop cost difference vs do-mpc", 0.1, "at_most", "%"),
            ("mpc: optima of the DAQP, PIQP and OSQP peers vs the workbench's", 1e-6, "at_most", "relative"),
            ("mpc: median time per step (n = 3, N = 100)", 0.3, "at_most", "ms"),
            ("mpc-ltv: p99 time per step (n = 2, N = 50)", 2.0, "at_most", "ms")),
    "design": (("design: 1000-sample Monte Carlo on 2 processes", 60.0, "at_most", "s"),),
    "truth": (("truth: real-time factor, n = 3 on the default truth plant (1 ms, Kalman)", 300.0, "at_least",
               "x real time"),
              ("truth: one loop prediction (one-period map, eigenvalues, beam modes)", 5.0, "at_most", "ms")),
}


def parse_only(text: str | None) -> tuple[str, ...]:
    """``"continuous,mpc"`` → the benchmark names (all when ``None``); unknown names are an InputError."""
    if text is None:
        return BENCHMARKS
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in names if s not in BENCHMARKS]
    if bad or not names:
        raise InputError(f"--only = {text!r}: expected a comma-separated list of {list(BENCHMARKS)}")
    return tuple(b for b in BENCHMARKS if b in names)


def _load() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        return None


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    return {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "threads": {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}}


def run_benchmarks(quick: bool = False, only: Sequence[str] = BENCHMARKS, config: str | None = None,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the benchmarks and return the report (a JSON-able dict).

    A benchmark that raises is reported with its error and its targets as not met; the
    others still run.
    """
    say = progress or (lambda _m: None)
    cfg = sizes(quick, config)
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    t0 = time.perf_counter()
    sections, targets = [], []
    for name in only:
        load_before = _load()
        tb = time.perf_counter()
        try:
            section, tg = _RUNNERS[name](getattr(cfg, name), say)
        except Exception as exc:  # a failing peer must not lose the other benchmarks
            section = {"name": name, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
            if isinstance(exc, ImportError):
                section["error"] += " (install the peers: pip install 'fsms-design[bench]')"
            tg = [Target(n, th, cmp, None, unit, f"benchmark failed: {section['error'][:200]}")
                  for n, th, cmp, unit in _EXPECTED[name]]
            say(f"{name}: FAILED: {section['error']}")
        section["wall_s"] = time.perf_counter() - tb
        section["load_average"] = {"before": load_before, "after": _load()}
        sections.append(section)
        if quick:  # the targets are stated for the full problems
            tg = [dataclasses.replace(t, note=f"quick size, indicative only; {t.note}") for t in tg]
        targets.extend(tg)
    met = sum(t.met for t in targets)
    return {
        "format": FORMAT, "version": FORMAT_VERSION, "quick": bool(quick), "date": started,
        "wall_s": time.perf_counter() - t0, "machine": machine(), "packages": package_versions(), "git": git_commit(),
        "command": " ".join(["fsms-design", "bench", *sys.argv[2:]]) if sys.argv[1:2] == ["bench"] else "",
        "benchmarks": sections, "targets": [t.to_json() for t in targets],
        "targets_met": met, "targets_total": len(targets),
        "notes": [
            "Times are wall times (time.perf_counter) with process CPU times beside them; on a loaded machine the "
            "CPU-time medians and the paired ratios are the more stable numbers.",
            "Ratios are computed pair by pair within alternating rounds (A B C ... A B C ...), then summarised.",
        ],
    }


def write_report(report: dict[str, Any], out_dir: str | Path) -> dict[str, str]:
    """Write ``results.json`` and ``index.html`` into ``out_dir`` together (both or neither); their paths."""
    from .page import render

    clean = finite_jsonable(report)
    files = OutputSet(out_dir)
    files.add_json("results.json", clean)
    files.add_text("index.html", render(clean))
    paths = files.commit()
    return {"json": paths["results.json"], "html": paths["index.html"]}


__all__ = ["BENCHMARKS", "Sizes", "Target", "parse_only", "run_benchmarks", "sizes", "write_report"]
