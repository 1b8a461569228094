"""Benchmark 3: MPC time per step — the workbench's OSQP controller vs do-mpc (IPOPT) and cvxpy.

Problem: ``n = 2`` modes (6 states), horizon 50, ``Ts = 10 ms``, joint stops at
``joint_limit`` (soft), joint rate and armature voltage (soft), the motor-derived joint
acceleration limit (hard): :class:`fsms_design.mpc.MpcDescription` with its defaults
otherwise.  Scenario: a pluck of ``pluck`` metres — large enough that the unconstrained LQR
of the same weights would pass the joint stops, so the limits are active — closed around the
nonlinear model with a perfect acceleration servo and ideal state feedback (the step of the
simulator's sampled ideal loop, :func:`fsms_design.sim.ideal_sample_step`), for ``duration``
seconds.

The three controllers run in lockstep: at every sample each one plans from its own closed
loop's state, in the same order, so the per-step times alternate (A B C A B C …) and the
ratios are taken step by step.  A step's time is the wall time of ``command(x, t)`` (state
scaling, data update, solve and — for the workbench — its own residual checks).  Accuracy:
the three solve the same QP (the tests check the optima agree); the closed-loop cost
``MpcDescription.closed_loop_cost`` of the workbench must be within 0.5 % of do-mpc's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..model import FsmsModel
from ..mpc import LinearMpc, MpcDescription, SaturatedLqr
from ..numerics import pluck_state
from ..sim import ideal_sample_step
from .common import resolve_rig
from .mpc_peers import CVXPY_OSQP, IPOPT_OPTIONS, CvxpyMpc, DoMpc
from .timing import Target, summary, tail_summary, timed

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MpcConfig:
    """Size of benchmark 3 (see module docstring)."""

    config: Any = None
    n: int = 2
    horizon: int = 50
    sample_time: float = 0.01
    joint_limit: float = 0.1
    pluck: float = 0.05
    duration: float = 5.0


def description(cfg: MpcConfig) -> MpcDescription:
    """The MPC problem of the benchmark."""
    model = FsmsModel(resolve_rig(cfg.config), cfg.n)
    return MpcDescription.from_rig(model, horizon=cfg.horizon, sample_time=cfg.sample_time,
                                   joint_limit=cfg.joint_limit)


@dataclass(frozen=True)
class LockstepRun:
    """Closed loops of several controllers advanced sample by sample."""

    t: Array
    x: dict[str, Array]
    u: dict[str, Array]
    step_ms: dict[str, Array]


def lockstep(model: FsmsModel, controllers: dict[str, Any], x0: Array, duration: float, sample_time: float,
             progress: Callable[[str], None] | None = None) -> LockstepRun:
    """Run each controller's closed loop one sample at a time, all interleaved.

    Each loop holds its command over the sample and integrates the nonlinear
    acceleration-driven model (:func:`~fsms_design.sim.ideal_sample_step`); a non-finite state
    stops every loop.
    """
    step = ideal_sample_step(model, sample_time)
    k_max = round(duration / sample_time)
    xs = {k: [np.asarray(x0, float).copy()] for k in controllers}
    us: dict[str, list[float]] = {k: [] for k in controllers}
    ms: dict[str, list[float]] = {k: [] for k in controllers}
    for c in controllers.values():
        c.reset()
    for i in range(k_max):
        if progress is not None and i % 100 == 0:
            progress(f"step {i}/{k_max}")
        t = i * sample_time
        for name, c in controllers.items():
            x = xs[name][-1]
            t0 = time.perf_counter()
            u = float(c.command(x.copy(), t))
            ms[name].append(1e3 * (time.perf_counter() - t0))
            us[name].append(u)
            xs[name].append(step(x, u, t))
        if not all(np.all(np.isfinite(v[-1])) for v in xs.values()):
            break
    n_t = len(next(iter(us.values())))
    return LockstepRun(sample_time * np.arange(n_t + 1), {k: np.array(v) for k, v in xs.items()},
                       {k: np.array(v) for k, v in us.items()}, {k: np.array(v) for k, v in ms.items()})


def run(cfg: MpcConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 3; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    d = description(cfg)
    model = d.model
    say("mpc: building the controllers")
    builds = {"workbench-osqp": timed(lambda: LinearMpc(d)), "cvxpy-osqp": timed(lambda: CvxpyMpc(d)),
              "do-mpc-ipopt": timed(lambda: DoMpc(d))}
    controllers = {k: v.value for k, v in builds.items()}
    x0 = pluck_state(model, cfg.pluck, d.q_r0)
    res = lockstep(model, controllers, x0, cfg.duration, cfg.sample_time, lambda m: say(f"mpc: {m}"))
    lqr = lockstep(model, {"lqr": SaturatedLqr(d)}, x0, cfg.duration, cfg.sample_time)
    costs = {k: d.closed_loop_cost(res.x[k][:-1], res.u[k]) for k in controllers}
    costs["saturated-lqr"] = d.closed_loop_cost(lqr.x["lqr"][:-1], lqr.u["lqr"])
    peaks = {k: float(np.max(np.abs(res.x[k][:, 0]))) for k in controllers}
    peaks["saturated-lqr"] = float(np.max(np.abs(lqr.x["lqr"][:, 0])))
    wb = res.step_ms["workbench-osqp"]
    per_step = {k: tail_summary(v) for k, v in res.step_ms.items()}
    ratios = {f"{k}/workbench-osqp": {**summary(v / wb), "ratio_of_medians": per_step[k]["median"]
                                      / per_step["workbench-osqp"]["median"]}
              for k, v in res.step_ms.items() if k != "workbench-osqp"}
    wb_stats = controllers["workbench-osqp"].stats()
    failures = {"workbench-osqp": {"fallbacks": wb_stats["fallbacks_total"], "infeasible_steps":
                                   wb_stats["infeasible_steps"], "rejected": wb_stats["rejected"]},
                "cvxpy-osqp": {"fallbacks": controllers["cvxpy-osqp"].failures},
                "do-mpc-ipopt": {"fallbacks": controllers["do-mpc-ipopt"].failures}}
    rel = abs(costs["workbench-osqp"] / costs["do-mpc-ipopt"] - 1.0) if costs["do-mpc-ipopt"] > 0 else math.inf
    section = {
        "name": "mpc",
        "title": "MPC per step: workbench (OSQP) vs do-mpc (IPOPT) and cvxpy (OSQP), same QP",
        "problem": {
            "rig": model.rig.name, "n_modes": cfg.n, "states": d.nx, "horizon": cfg.horizon,
            "sample_time_s": cfg.sample_time, "joint_limit_rad": cfg.joint_limit,
            "rate_limit_rad_s": d.rate_limit_value, "accel_limit_rad_s2": d.accel_limit_value,
            "soft_constraints": list(d.soft_names), "pluck_m": cfg.pluck, "duration_s": cfg.duration,
            "steps": int(wb.size),
            "loop": "nonlinear accel-driven model, ideal state feedback (the simulator's ideal sampled loop)",
            "qp_variables": int((cfg.horizon + 1) * d.nx + cfg.horizon * (1 + len(d.soft_names))),
            "settings": {"cvxpy": {"solver": "OSQP", **CVXPY_OSQP}, "do-mpc": IPOPT_OPTIONS},
        },
        "accuracy": {"check": "closed-loop cost of the workbench within 0.5 % of do-mpc's (IPOPT, tight)",
                     "closed_loop_cost": costs, "relative_difference_vs_do-mpc": rel,
                     "peak_joint_rad": peaks, "failures": failures},
        "repetitions": int(wb.size), "order": list(controllers),
        "build_s": {k: v.wall_s for k, v in builds.items()},
        "step_ms": per_step, "ratios": ratios,
        "workbench_internal_stats": {k: wb_stats[k] for k in ("solve_ms_median", "solve_ms_p99", "solve_ms_max",
                                                             "solve_cpu_ms_median", "solve_cpu_ms_p99",
                                                             "iterations_median", "iterations_max")},
    }
    key = "do-mpc-ipopt/workbench-osqp"
    w = per_step["workbench-osqp"]
    targets = [
        Target("mpc: median time per step (n = 2, N = 50)", 0.5, "at_most", w["median"], "ms",
               f"{w['n']} steps, wall time of command()"),
        Target("mpc: p99 time per step", 2.0, "at_most", w["p99"], "ms", f"max {w['max']:.3g} ms"),
        Target("mpc: speed-up vs do-mpc (IPOPT) on the same problem", 15.0, "at_least", ratios[key]["median"], "x",
               f"median of {ratios[key]['n']} per-step ratios "
               f"(ratio of medians {ratios[key]['ratio_of_medians']:.3g})"),
        Target("mpc: closed-loop cost difference vs do-mpc", 0.5, "at_most", 100.0 * rel, "%",
               f"workbench {costs['workbench-osqp']:.6g}, do-mpc {costs['do-mpc-ipopt']:.6g}"),
    ]
    return section, targets
