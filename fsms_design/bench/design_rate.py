"""Benchmark 4: design throughput — a damping-target sweep and the robustness Monte Carlo.

Sweep: ``targets`` damping targets evenly spaced over ``zeta_range`` times the four methods
of :func:`fsms_design.design.tune` on the ``n = 3`` model; the methods alternate within each
target.  Every design is checked the way ``tune`` reports it: a :class:`DesignError` counts as
failed, a realised least damping below 99 % of the target as missed (IMSC is exact for one
mode only, docs/model.rst item 5, so with three modes it misses by construction).

Monte Carlo: the cases of the ``robustness`` study (``studies/robustness.toml``: its
samples in seeded batches, each batch designing the methods on the nominal rig and
evaluating them with :func:`fsms_design.robustness.monte_carlo`, plus the nominal case),
computed by the study runner without its cache on 1 and on 2 local processes, alternated;
the two must give identical case values.  Where the study file cannot be found (an
installation without the ``studies/`` folder), the library Monte Carlo runs in the same kind
of seeded batches instead (:func:`parallel_monte_carlo`), and the section says so.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import METHODS, tune
from ..errors import DesignError, FsmsError
from ..model import FsmsModel
from ..robustness import DEFAULT_SPREADS, MonteCarloResult, monte_carlo
from ..studies.runner import Executors
from .common import resolve_rig
from .timing import Target, alternate, summary, timed


@dataclass(frozen=True)
class DesignConfig:
    """Size of benchmark 4 (see module docstring).

    ``mc_quick`` applies the study's ``[quick]`` overrides; ``mc_samples`` / ``mc_batch``
    (``None``: the study's) replace its sample count and batch size.  The ``fallback_*``
    values size the library Monte Carlo used when the study file is not found.
    """

    config: Any = None
    n: int = 3
    targets: int = 100
    zeta_range: tuple[float, float] = (0.01, 0.25)
    methods: tuple[str, ...] = METHODS
    mc_quick: bool = False
    mc_samples: int | None = None
    mc_batch: int | None = None
    mc_rounds: int = 1
    fallback_samples: int = 1000
    fallback_modes: int = 2
    fallback_seed: int = 0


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


# --------------------------------------------------------------------------- the study's cases
def robustness_study(cfg: DesignConfig) -> Any:
    """The ``robustness`` study (quick overrides, sample count and batch as configured)."""
    from ..studies import find_study, load_study

    rig = None if cfg.config is None else resolve_rig(cfg.config)
    study = load_study(find_study("robustness"), quick=cfg.mc_quick, rig=rig)
    params = dict(study.params)
    if cfg.mc_samples is not None:
        params["samples"] = int(cfg.mc_samples)
    if cfg.mc_batch is not None:
        params["batch"] = int(cfg.mc_batch)
    return dataclasses.replace(study, params=params)


def compute_cases(study: Any, jobs: int) -> Any:
    """All cases of ``study`` on ``jobs`` local processes, no cache (the runner's ``compute_study``)."""
    from ..studies import CaseCache, compute_study

    with Executors(jobs) as ex:
        return compute_study(study, ex, CaseCache(None), show_progress=False)


def same_values(a: Any, b: Any) -> bool:
    """Exact equality of nested case values (dicts, sequences, arrays; NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_values(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(same_values(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        aa, bb = np.asarray(a), np.asarray(b)
        return aa.shape == bb.shape and bool(np.array_equal(aa, bb, equal_nan=aa.dtype.kind == "f"))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:  # both NaN
        return True
    return bool(a == b)


def max_relative_difference(a: Any, b: Any) -> float:
    """Largest ``|x − y| / max(|x|, |y|)`` over the numbers of two nested values of the same structure.

    Non-finite entries must match exactly (else inf); a structural mismatch is inf.
    """
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return float("inf")
        return max((max_relative_difference(a[k], b[k]) for k in a), default=0.0)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple) and not (
            a and isinstance(a[0], int | float) and not isinstance(a[0], bool)):
        if len(a) != len(b):
            return float("inf")
        return max((max_relative_difference(x, y) for x, y in zip(a, b, strict=True)), default=0.0)
    try:
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        return 0.0 if same_values(a, b) else float("inf")
    if x.shape != y.shape:
        return float("inf")
    fin = np.isfinite(x) & np.isfinite(y)
    if not np.array_equal(np.isfinite(x), np.isfinite(y)) or not np.array_equal(x[~fin], y[~fin], equal_nan=True):
        return float("inf")
    if not fin.any():
        return 0.0
    den = np.maximum(np.maximum(np.abs(x[fin]), np.abs(y[fin])), np.finfo(float).tiny)
    return float(np.max(np.abs(x[fin] - y[fin]) / den))


#: Largest relative difference accepted between the 1- and 2-process runs.  Not zero: the LMI
#: design warm-starts its solver from the previous solve in the process, so its gains (and
#: what follows from them) differ at ~1e-6 between processes that ran different cases first.
AGREEMENT_RTOL = 1e-5


def _study_monte_carlo(cfg: DesignConfig, say: Callable[[str], None]) -> tuple[dict[str, Any], int, bool, Any]:
    study = robustness_study(cfg)
    p = study.params
    runners = {f"{j} process{'es' if j > 1 else ''}": (lambda j=j: compute_cases(study, j)) for j in (1, 2)}
    rounds = alternate(runners, cfg.mc_rounds, lambda m: say(f"design Monte Carlo (robustness study): {m}"))
    one, two = rounds.values["1 process"], rounds.values["2 processes"]
    ok = not one.error and not two.error and not one.outcomes.failed and not two.outcomes.failed
    keys_ok = ok and list(one.outcomes) == list(two.outcomes)
    rel = max((max_relative_difference(one.outcomes[k].value, two.outcomes[k].value) for k in one.outcomes),
              default=0.0) if keys_ok else float("inf")
    bitwise = keys_ok and all(same_values(one.outcomes[k].value, two.outcomes[k].value) for k in one.outcomes)
    identical = rel <= AGREEMENT_RTOL
    info = {
        "source": "robustness study (studies/robustness.toml), cases computed by the study runner without cache",
        "study_file": study.source, "quick_overrides": study.quick, "samples": int(p["samples"]),
        "batch": int(p["batch"]), "modes": int(p["modes"]), "methods": list(p["methods"]),
        "spreads": dict(p["spreads"]), "cases": len(one.outcomes),
        "failed_cases": [o.key for o in (*one.outcomes.failed, *two.outcomes.failed)],
        "errors": [e for e in (one.error, two.error) if e],
        "bitwise_identical": bitwise, "max_relative_difference": rel,
    }
    return info, int(p["samples"]), identical, rounds


# --------------------------------------------------------------------------- fallback: the library in batches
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
    """The library Monte Carlo in seeded batches on ``jobs`` local processes (1: in this process).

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
    return same_values(a["factors"], b["factors"]) and same_values(a["metrics"], b["metrics"])


def _library_monte_carlo(cfg: DesignConfig, say: Callable[[str], None],
                         why: str) -> tuple[dict[str, Any], int, bool, Any]:
    rig = resolve_rig(cfg.config)
    model = FsmsModel(rig, cfg.fallback_modes)
    designs = {m: np.asarray(tune(model, m, 0.05).K) for m in cfg.methods}
    count = cfg.fallback_samples
    runners = {f"{j} process{'es' if j > 1 else ''}": (lambda j=j: parallel_monte_carlo(
        rig, cfg.fallback_modes, designs, count, cfg.fallback_seed, j)) for j in (1, 2)}
    rounds = alternate(runners, cfg.mc_rounds, lambda m: say(f"design Monte Carlo (library): {m}"))
    one, two = rounds.values["1 process"], rounds.values["2 processes"]
    info = {"source": f"library Monte Carlo in 8 seeded batches ({why})", "samples": count,
            "modes": cfg.fallback_modes, "methods": list(cfg.methods), "spreads": dict(DEFAULT_SPREADS),
            "summary": mc_summary(two)}
    return info, count, _same(one, two), rounds


# --------------------------------------------------------------------------- the benchmark
def run(cfg: DesignConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 4; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    rig = resolve_rig(cfg.config)
    model = FsmsModel(rig, cfg.n)
    zetas = np.linspace(cfg.zeta_range[0], cfg.zeta_range[1], cfg.targets)
    say("design: damping-target sweep")
    sw = sweep(model, zetas, cfg.methods, lambda m: say(f"design sweep: {m}"))
    try:
        info, samples, identical, rounds = _study_monte_carlo(cfg, say)
    except FsmsError as exc:  # no study file: the library itself
        info, samples, identical, rounds = _library_monte_carlo(cfg, say, f"robustness study unavailable: {exc}")
    section = {
        "name": "design",
        "title": "Design throughput: damping-target sweep and robustness Monte Carlo",
        "problem": {
            "rig": rig.name, "sweep_modes": cfg.n, "sweep_targets": cfg.targets, "zeta_range": list(cfg.zeta_range),
            "methods": list(cfg.methods), "monte_carlo": {k: v for k, v in info.items() if k != "summary"},
        },
        "accuracy": {"check": f"the Monte Carlo gives the same results on 1 and 2 processes (relative difference "
                              f"<= {AGREEMENT_RTOL:g}) and no case fails",
                     "identical": identical, "sweep_outcomes": sw["outcomes"]},
        "repetitions": cfg.mc_rounds, "order": list(rounds.order),
        "sweep": sw,
        "monte_carlo": {
            "times_s": {k: rounds.stats(k) for k in rounds.order},
            "ratio_1_over_2": rounds.ratio_stats("1 process", "2 processes"),
            "samples_per_s": {k: samples / rounds.stats(k)["median"] for k in rounds.order},
            **({"summary": info["summary"]} if "summary" in info else {}),
        },
    }
    med2 = rounds.stats("2 processes")["median"]
    name = f"design: {samples}-sample Monte Carlo on 2 processes"
    note = (f"{info['source']}; median wall of {cfg.mc_rounds} run(s) incl. the process pool start; 1 process: "
            f"{rounds.stats('1 process')['median']:.3g} s")
    targets = [Target(name, 60.0, "at_most", med2 if identical else None, "s",
                      note if identical else "1- and 2-process results differ or cases failed: not counted")]
    return section, targets
