"""Benchmark 4: design throughput — a damping-target sweep and the robustness Monte Carlo.

Sweep: ``targets`` damping targets evenly spaced over ``zeta_range`` times the four methods
of :func:`fsms_design.design.tune` on the ``n = 3`` model; the methods alternate within each
target.  Every design is checked the way ``tune`` reports it: a :class:`DesignError` counts as
failed, a realised least damping below 99 % of the target as missed (IMSC is exact for one
mode only, DESIGN.md item 5, so with three modes it misses by construction).

Monte Carlo: :func:`fsms_design.robustness.monte_carlo` (realised damping of the ideal-servo
and the servo loop, peak joint angle) of the four nominal designs at ``mc_zeta`` on
``mc_samples`` rigs drawn around the nominal one.  The samples are split into ``mc_batches``
batches, each with its own generator ``default_rng([mc_seed, batch])`` (as a study runs
batches as independent cases), and the batches run on 1 and on 2 local processes
(:class:`fsms_design.studies.runner.Executors`), alternated; both must give identical results.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import METHODS, tune
from ..errors import DesignError
from ..model import FsmsModel
from ..robustness import DEFAULT_SPREADS, MonteCarloResult, monte_carlo
from ..studies.runner import Executors
from .common import resolve_rig
from .timing import Target, alternate, summary, timed


@dataclass(frozen=True)
class DesignConfig:
    """Size of benchmark 4 (see module docstring)."""

    config: Any = None
    n: int = 3
    targets: int = 100
    zeta_range: tuple[float, float] = (0.01, 0.25)
    methods: tuple[str, ...] = METHODS
    mc_samples: int = 1000
    mc_zeta: float = 0.05
    mc_seed: int = 20_240_601
    mc_rounds: int = 1
    mc_batches: int = 8


def sweep(model: FsmsModel, zetas: np.ndarray, methods: tuple[str, ...],
          progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Time ``tune`` for every target and method (methods alternate within a target)."""
    times: dict[str, list[float]] = {m: [] for m in methods}
    status: dict[str, dict[str, int]] = {m: {"ok": 0, "missed": 0, "failed": 0} for m in methods}
    t0 = time.perf_counter()
    for i, z in enumerate(zetas):
        if progress is not None and i % 10 == 0:
            progress(f"target {i + 1}/{zetas.size}")
        for m in methods:
            def one(m: str = m, z: float = float(z)) -> str:
                try:
                    res = tune(model, m, z)
                except DesignError:
                    return "failed"
                return "ok" if res.achieved_min_damping >= 0.99 * z else "missed"

            t = timed(one)
            times[m].append(t.wall_s)
            status[m][t.value] += 1
    return {"per_design_s": {m: summary(v) for m, v in times.items()},
            "designs_per_s": {m: len(v) / sum(v) for m, v in times.items()}, "outcomes": status,
            "total_s": time.perf_counter() - t0, "designs": int(zetas.size * len(methods))}


def _run_batch(rig: Any, n: int, designs: dict[str, np.ndarray], count: int, seed: int,
               batch: int) -> MonteCarloResult:
    """One batch of the Monte Carlo (a worker task): its own generator ``default_rng([seed, batch])``."""
    return monte_carlo(rig, n, designs, count, np.random.default_rng([seed, batch]))


def batch_sizes(count: int, batches: int) -> list[int]:
    """``count`` samples split into at most ``batches`` near-equal non-empty batches."""
    b = max(1, min(int(batches), int(count)))
    return [count // b + (1 if i < count % b else 0) for i in range(b)]


def parallel_monte_carlo(rig: Any, n: int, designs: dict[str, np.ndarray], count: int, seed: int, jobs: int,
                         batches: int = 8) -> dict[str, Any]:
    """The Monte Carlo in seeded batches on ``jobs`` local processes (1: in this process).

    Returns
    -------
    dict
        ``factors`` ``(count, keys)``, ``keys``, and ``metrics`` ``design -> metric -> (count,)``,
        in batch order (identical for any ``jobs``).
    """
    sizes = batch_sizes(count, batches)
    with Executors(jobs) as ex:
        pool = ex.get()
        if pool is None:
            parts = [_run_batch(rig, n, designs, c, seed, b) for b, c in enumerate(sizes)]
        else:
            futures = [pool.submit(_run_batch, rig, n, designs, c, seed, b) for b, c in enumerate(sizes)]
            parts = [f.result() for f in futures]
    labels = parts[0].designs
    metrics = {d: {k: np.concatenate([p.metrics[d][k] for p in parts]) for k in parts[0].metrics[d]}
               for d in labels}
    return {"keys": parts[0].keys, "factors": np.vstack([p.factors for p in parts]), "metrics": metrics}


def mc_summary(mc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per design and metric: 5 %, 50 % and 95 % quantiles (stability: the stable fraction)."""
    out: dict[str, dict[str, Any]] = {}
    for d, m in mc["metrics"].items():
        row: dict[str, Any] = {}
        for k, v in m.items():
            v = np.asarray(v, float)
            if k.startswith("stable"):
                row[f"{k}_fraction"] = float(np.mean(v))
                continue
            fin = v[np.isfinite(v)]
            row[k] = {"p5": float(np.percentile(fin, 5)), "median": float(np.median(fin)),
                      "p95": float(np.percentile(fin, 95)), "non_finite": int(v.size - fin.size)} if fin.size else None
        out[d] = row
    return out


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if not np.array_equal(a["factors"], b["factors"]):
        return False
    return all(np.array_equal(a["metrics"][d][k], b["metrics"][d][k], equal_nan=True)
               for d in a["metrics"] for k in a["metrics"][d])


def run(cfg: DesignConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 4; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    rig = resolve_rig(cfg.config)
    model = FsmsModel(rig, cfg.n)
    zetas = np.linspace(cfg.zeta_range[0], cfg.zeta_range[1], cfg.targets)
    say("design: damping-target sweep")
    sw = sweep(model, zetas, cfg.methods, lambda m: say(f"design sweep: {m}"))
    say("design: nominal designs of the Monte Carlo")
    designs_t = timed(lambda: {m: np.asarray(tune(model, m, cfg.mc_zeta).K) for m in cfg.methods})
    designs = designs_t.value
    runners = {f"{j} process{'es' if j > 1 else ''}": (lambda j=j: parallel_monte_carlo(
        rig, cfg.n, designs, cfg.mc_samples, cfg.mc_seed, j, cfg.mc_batches)) for j in (1, 2)}
    rounds = alternate(runners, cfg.mc_rounds, lambda m: say(f"design Monte Carlo: {m}"))
    one, two = rounds.values["1 process"], rounds.values["2 processes"]
    identical = _same(one, two)
    section = {
        "name": "design",
        "title": "Design throughput: damping-target sweep and robustness Monte Carlo",
        "problem": {
            "rig": rig.name, "n_modes": cfg.n, "sweep_targets": cfg.targets, "zeta_range": list(cfg.zeta_range),
            "methods": list(cfg.methods), "mc_samples": cfg.mc_samples, "mc_zeta": cfg.mc_zeta,
            "mc_seed": cfg.mc_seed, "mc_batches": len(batch_sizes(cfg.mc_samples, cfg.mc_batches)),
            "spreads": dict(DEFAULT_SPREADS),
            "mc_model": "fsms_design.robustness.monte_carlo: nominal gains and servo on perturbed rigs; realised "
                        "damping of the ideal-servo and the servo loop, peak joint angle after the pluck",
        },
        "accuracy": {"check": "the Monte Carlo gives identical results on 1 and 2 processes",
                     "identical": identical, "sweep_outcomes": sw["outcomes"]},
        "repetitions": cfg.mc_rounds, "order": list(rounds.order),
        "sweep": sw,
        "monte_carlo": {
            "times_s": {k: rounds.stats(k) for k in rounds.order},
            "ratio_1_over_2": rounds.ratio_stats("1 process", "2 processes"),
            "samples_per_s": {k: cfg.mc_samples / rounds.stats(k)["median"] for k in rounds.order},
            "nominal_design_s": designs_t.wall_s, "summary": mc_summary(two),
        },
    }
    med2 = rounds.stats("2 processes")["median"]
    name = f"design: {cfg.mc_samples}-sample Monte Carlo on 2 processes"
    note = (f"median wall of {cfg.mc_rounds} run(s) incl. the process pool start; 1 process: "
            f"{rounds.stats('1 process')['median']:.3g} s")
    targets = [Target(name, 60.0, "at_most", med2 if identical else None, "s",
                      note if identical else "1- and 2-process results differ: not counted")]
    return section, targets
