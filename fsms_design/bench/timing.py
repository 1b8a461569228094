"""Timing machinery of the benchmarks: alternating repetitions, robust statistics, targets.

A benchmark compares runners (the workbench and its peers) on one problem.  The runners
are timed in *rounds*: every round calls each runner once, in a fixed order
(``A B C … A B C …``), so a slow drift of the machine (another process starting, the CPU
clock changing) hits every runner alike.  A speed ratio is then computed *pair by pair*
within each round, ``t_peer[i] / t_workbench[i]``, and summarised by its median and
spread; the ratio of two medians would not cancel drift.

Everything is measured with :func:`time.perf_counter` (wall time, what a user waits for)
and, beside it, :func:`time.process_time` (CPU time of this process, which excludes time
the operating system gave to other processes on a loaded machine).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def summary(values: ArrayLike) -> dict[str, Any]:
    """Median and spread of a sample: ``median``, ``q1``, ``q3`` (quartiles), ``min``, ``max``, ``n``.

    Non-finite values are dropped; an empty sample gives ``None`` for every statistic.
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "q1": None, "q3": None, "min": None, "max": None, "n": 0}
    q1, med, q3 = np.percentile(v, [25.0, 50.0, 75.0])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "min": float(v.min()),
            "max": float(v.max()), "n": int(v.size)}


def tail_summary(values_ms: ArrayLike) -> dict[str, Any]:
    """:func:`summary` plus the 99th percentile ``p99`` (per-step solve times)."""
    out = summary(values_ms)
    v = np.asarray(values_ms, dtype=float).ravel()
    v = v[np.isfinite(v)]
    out["p99"] = float(np.percentile(v, 99.0)) if v.size else None
    return out


@dataclass(frozen=True)
class Timed:
    """One timed call: wall and CPU seconds and what the call returned."""

    wall_s: float
    cpu_s: float
    value: Any = field(repr=False, default=None)


def timed(func: Callable[[], Any]) -> Timed:
    """Call ``func()`` once and time it (wall and process CPU time)."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    value = func()
    t1 = time.perf_counter()
    c1 = time.process_time()
    return Timed(t1 - t0, c1 - c0, value)


@dataclass(frozen=True)
class Rounds:
    """Times of runners called in alternation.

    Attributes
    ----------
    order
        Runner names in the order they were called within each round.
    wall, cpu
        Per runner, the wall / CPU seconds of each round (same length for every runner).
    values
        Per runner, what its last call returned.
    """

    order: tuple[str, ...]
    wall: Mapping[str, tuple[float, ...]]
    cpu: Mapping[str, tuple[float, ...]]
    values: Mapping[str, Any]

    @property
    def rounds(self) -> int:
        """Number of rounds."""
        return len(self.wall[self.order[0]]) if self.order else 0

    def stats(self, name: str) -> dict[str, Any]:
        """Wall-time :func:`summary` of a runner, with its CPU-time median beside it [s]."""
        out = summary(self.wall[name])
        out["cpu_median"] = summary(self.cpu[name])["median"]
        return out

    def ratios(self, slow: str, fast: str) -> tuple[float, ...]:
        """Pair-by-pair ratios ``wall[slow][i] / wall[fast][i]`` over the rounds."""
        return tuple(a / b if b > 0 else math.inf for a, b in zip(self.wall[slow], self.wall[fast], strict=True))

    def ratio_stats(self, slow: str, fast: str) -> dict[str, Any]:
        """:func:`summary` of :meth:`ratios` and the same for CPU times (``cpu_median``)."""
        out = summary(self.ratios(slow, fast))
        cpu = [a / b if b > 0 else math.inf for a, b in zip(self.cpu[slow], self.cpu[fast], strict=True)]
        out["cpu_median"] = summary(cpu)["median"]
        out["values"] = list(self.ratios(slow, fast))
        return out


def alternate(runners: Mapping[str, Callable[[], Any]], rounds: int,
              progress: Callable[[str], None] | None = None) -> Rounds:
    """Call every runner once per round, in the mapping's order, ``rounds`` times.

    Parameters
    ----------
    runners
        Name → zero-argument callable (it must redo the whole computation each call).
    rounds
        Number of rounds (>= 1).
    progress
        Optional callback given a short message before each call.
    """
    if rounds < 1:
        raise ValueError(f"rounds = {rounds!r}: expected >= 1")
    order = tuple(runners)
    wall: dict[str, list[float]] = {k: [] for k in order}
    cpu: dict[str, list[float]] = {k: [] for k in order}
    values: dict[str, Any] = {}
    for r in range(rounds):
        for name in order:
            if progress is not None:
                progress(f"round {r + 1}/{rounds}: {name}")
            t = timed(runners[name])
            wall[name].append(t.wall_s)
            cpu[name].append(t.cpu_s)
            values[name] = t.value
    return Rounds(order, {k: tuple(v) for k, v in wall.items()}, {k: tuple(v) for k, v in cpu.items()}, values)


# --------------------------------------------------------------------------- targets
@dataclass(frozen=True)
class Target:
    """A performance target and what was measured.

    ``met`` is ``measured >= threshold`` (``at_least``) or ``measured <= threshold``
    (``at_most``); a missing measurement (``None``) never meets a target.
    """

    name: str
    threshold: float
    comparison: str
    measured: float | None
    unit: str
    note: str = ""

    def __post_init__(self) -> None:
        if self.comparison not in ("at_least", "at_most"):
            raise ValueError(f"comparison = {self.comparison!r}: expected 'at_least' or 'at_most'")

    @property
    def met(self) -> bool:
        """Whether the measurement meets the target."""
        m = self.measured
        if m is None or not math.isfinite(m):
            return False
        return m >= self.threshold if self.comparison == "at_least" else m <= self.threshold

    @property
    def target(self) -> str:
        """The target in words, e.g. ``>= 50 x``."""
        sign = ">=" if self.comparison == "at_least" else "<="
        return f"{sign} {self.threshold:g} {self.unit}".strip()

    def to_json(self) -> dict[str, Any]:
        """``name``, ``target``, ``measured``, ``met`` plus the threshold, comparison, unit and note."""
        m = self.measured
        return {"name": self.name, "target": self.target, "measured": m if m is None or math.isfinite(m) else None,
                "met": self.met, "threshold": self.threshold, "comparison": self.comparison, "unit": self.unit,
                "note": self.note}


def first_passing(candidates: Sequence[Any], check: Callable[[Any], tuple[bool, Any]]) -> tuple[Any, list[Any]]:
    """The first candidate whose ``check`` passes, and every check's record in order.

    ``check(c)`` returns ``(passed, record)``.  Used to loosen a peer's tolerance as far as
    the accuracy allows: candidates go from loose to tight, the first that passes is used.
    Returns ``(None, records)`` if none passes.
    """
    records = []
    for c in candidates:
        ok, rec = check(c)
        records.append(rec)
        if ok:
            return c, records
    return None, records
