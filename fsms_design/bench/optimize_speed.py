"""Benchmark 6: the loop-aware gain optimisation (``tune --method optimize``), nominal and robust.

Problem: ``n`` design modes on the rig (default ``unitau``, ``n = 2``), target ``ζ = 0.05``,
Kalman estimator, default truth plant; the nominal optimisation at every sample time of
``sample_times`` (10 ms and 1 ms), and the robust one over ``scenarios`` scenario plants
(100) at ``robust_sample_time`` (10 ms), each the whole :func:`~fsms_design.design.optimize.optimize`
call (classical starts, reachable range, every stage, the confirming loop prediction).
The nominal runs alternate in rounds (:func:`~.timing.alternate`); the robust one runs once
per round of ``robust_rounds`` (about half a minute each).

Accuracy: each nominal optimum meets its target on its own loop prediction (stable, no unstable mode, ``predicted_zeta``
within :data:`~fsms_design.design.optimize.TARGET_TOL` relative), and the robust one raises the
training scenarios' worst case to it (``robust["met"]``, ``training_worst``); a run that does not
is not timed.

No peer: python-control has no loop-shaping optimiser (MATLAB's ``systune`` would be the peer
and is not available here); the loop prediction itself is compared with python-control in
benchmark 5.  The robust optimisation evaluates its scenarios in one process, so its time is
what one of the two cores takes (the issue's bound is for two processes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..design.optimize import TARGET_TOL, optimize
from ..design.optimized import OptimizedDesign, RobustSpec
from ..model import FsmsModel
from ..status import Status
from .common import resolve_rig
from .timing import Target, alternate


@dataclass(frozen=True)
class OptimizeConfig:
    """Size of benchmark 6 (module docstring)."""

    config: Any = None
    n: int = 2
    zeta: float = 0.05
    sample_times: tuple[float, ...] = (0.01, 0.001)
    rounds: int = 3
    scenarios: int = 100
    validation: int = 200
    robust_sample_time: float = 0.01
    robust_rounds: int = 1


def _met(res: OptimizedDesign, zeta: float) -> bool:
    """The optimum is on target: nominal, on its own loop prediction; robust, in the training scenarios'
    worst case (the nominal plant then sits above the target).  Either way its own loop prediction must be
    stable with no unstable mode (an unmodelled mode's spillover): a damped design mode of a diverging
    loop is no optimum."""
    if res.predicted.verdict().status is not Status.OK:  # no target given: stability and spillover only
        return False
    if res.robust is None:
        return abs(res.predicted_zeta - zeta) <= TARGET_TOL * zeta
    worst = res.robust.get("training_worst")
    return bool(res.robust.get("met")) and worst is not None and float(worst) >= zeta * (1.0 - TARGET_TOL)


def run(cfg: OptimizeConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 6; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    model = FsmsModel(resolve_rig(cfg.config), cfg.n)
    nominal = {f"nominal, Ts = {1e3 * ts:g} ms": (lambda ts=ts: optimize(model, cfg.zeta, sample_time=ts))
               for ts in cfg.sample_times}
    nominal_rounds = alternate(nominal, cfg.rounds, lambda m: say(f"optimize: {m}"))
    spec = RobustSpec(scenarios=cfg.scenarios, validation=cfg.validation, seed=0)
    robust_name = f"robust, {cfg.scenarios} scenarios, Ts = {1e3 * cfg.robust_sample_time:g} ms"
    robust_rounds = alternate({robust_name: lambda: optimize(model, cfg.zeta, sample_time=cfg.robust_sample_time,
                                                             robust=spec)},
                              cfg.robust_rounds, lambda m: say(f"optimize: {m}"))
    met = {k: _met(v, cfg.zeta) for k, v in {**nominal_rounds.values, **robust_rounds.values}.items()}
    times = {**{k: nominal_rounds.stats(k) for k in nominal_rounds.order},
             robust_name: robust_rounds.stats(robust_name)}
    worst_nominal = max(times[k]["median"] for k in nominal_rounds.order) if all(
        met[k] for k in nominal_rounds.order) else None
    robust_s = times[robust_name]["median"] if met[robust_name] else None
    section = {
        "name": "optimize",
        "title": "Loop-aware gain optimisation: nominal and robust",
        "problem": {"rig": model.rig.name, "design_modes": model.n, "zeta": cfg.zeta, "estimator": "kalman",
                    "sample_times_s": list(cfg.sample_times), "robust_scenarios": cfg.scenarios,
                    "robust_validation": cfg.validation, "robust_sample_time_s": cfg.robust_sample_time},
        "accuracy": {"check": f"nominal: predicted_zeta within {TARGET_TOL:g} relative of the target on the optimum's "
                              "own loop prediction; robust: the training scenarios' worst case at the target; "
                              "either: that prediction stable, no mode unstable",
                     "met": met,
                     "predicted_zeta": {k: v.predicted_zeta for k, v in
                                        {**nominal_rounds.values, **robust_rounds.values}.items()}},
        "repetitions": {"nominal": cfg.rounds, "robust": cfg.robust_rounds},
        "times_s": times,
        "peers": "none: no Python tool optimises a sampled loop's damping (MATLAB systune would be the peer)",
    }
    targets = [
        Target(f"optimize: one nominal optimisation (n = {cfg.n})", 10.0, "at_most", worst_nominal, "s",
               "slowest of " + ", ".join(f"{k} {times[k]['median']:.3g} s" for k in nominal_rounds.order)
               + f" (median of {cfg.rounds})" if worst_nominal is not None else "an optimum missed its target"),
        Target(f"optimize: robust, {cfg.scenarios} scenarios (n = {cfg.n})", 60.0, "at_most", robust_s, "s",
               f"one process (the scenarios are not split), median of {cfg.robust_rounds}; training worst case "
               f"{_worst(robust_rounds.values[robust_name])}" if robust_s is not None else
               "the robust optimum did not meet the target on every training scenario"),
    ]
    return section, targets


def _worst(res: OptimizedDesign) -> str:
    """The robust result's training worst case, as text."""
    worst = (res.robust or {}).get("training_worst")
    return "–" if worst is None or not math.isfinite(float(worst)) else f"{float(worst):.4g}"


def quick(config: Any = None) -> OptimizeConfig:
    """The reduced size of ``--quick`` (a few seconds: 10 ms only, 10 scenarios)."""
    return OptimizeConfig(config=config, sample_times=(0.01,), rounds=1, scenarios=10)

