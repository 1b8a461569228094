"""Benchmark 3: MPC time per step — the workbench (condensed QP, warm-started DAQP) vs the solvers a user would pick.

Problem: ``n = 2`` modes (6 states), horizon 50, ``Ts = 10 ms``, joint stops at
``joint_limit`` (soft), joint rate and armature voltage (soft), the motor-derived joint
acceleration limit (hard): :class:`fsms_design.mpc.MpcDescription` with its defaults
otherwise.  Scenario: a pluck of ``pluck`` metres — large enough that the unconstrained LQR
of the same weights would pass the joint stops, so the limits are active — closed around the
nonlinear model with a perfect acceleration servo and ideal state feedback (the step of the
simulator's sampled ideal loop, :func:`fsms_design.sim.ideal_sample_step`), for ``duration``
seconds.

Runners, all on exactly the workbench's QP: the workbench's dense controller
(``build_controller("mpc")``, which ``solver = "auto"`` makes :class:`~fsms_design.mpc.DenseMpc`),
its sparse OSQP path (:class:`~fsms_design.mpc.LinearMpc`), and the peers of
:mod:`.mpc_peers`: the condensed QP by DAQP cold-started every step, by PIQP (dense), the
sparse QP by OSQP, cvxpy (OSQP) and do-mpc (IPOPT).  They run in lockstep: each one plans
from its own closed loop's state at every sample, the controllers alternating in blocks of
:data:`BLOCK` samples (A's block, B's block, … then the next round; :func:`lockstep` says why
not sample by sample), and the ratios are taken step by step.  A step's time is the wall time
of ``command(x, t)`` (state scaling, data update, solve and — for the workbench — its own
checks).  Two more lockstep runs: the dense workbench against the cold DAQP peer at
``n = 3``, ``N = 100``, and the LTV controllers (dense and sparse) on the benchmark problem.

Accuracy: at ``accuracy_states`` states of the workbench's closed loop (limits active at the
first), every peer's optimum (its planned inputs, the states and slacks they imply, the
sparse problem's objective) agrees with the workbench's to 1e-6 relative (the DAQP, PIQP and
OSQP peers; cvxpy runs OSQP at the workbench's sparse tolerances, 1e-4, and is listed only);
the closed-loop cost ``MpcDescription.closed_loop_cost`` of the workbench is within 0.1 % of
do-mpc's.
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
from ..mpc import DenseLtvMpc, DenseMpc, LinearMpc, LtvMpc, MpcDescription, SaturatedLqr, build_controller
from ..numerics import pluck_state
from ..sim import ideal_sample_step
from .common import resolve_rig
from .mpc_peers import CVXPY_OSQP, IPOPT_OPTIONS, OSQP_PEER, CvxpyMpc, DaqpColdMpc, DoMpc, OsqpSparseMpc, PiqpDenseMpc
from .timing import Target, summary, tail_summary, timed

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MpcConfig:
    """Size of benchmark 3 (see module docstring); ``large_n``, ``large_horizon``: the larger dense case."""

    config: Any = None
    n: int = 2
    horizon: int = 50
    sample_time: float = 0.01
    joint_limit: float = 0.1
    pluck: float = 0.05
    duration: float = 5.0
    large_n: int = 3
    large_horizon: int = 100
    accuracy_states: int = 8


def description(cfg: MpcConfig, n: int | None = None, horizon: int | None = None) -> MpcDescription:
    """The MPC problem of the benchmark (optionally at another size)."""
    model = FsmsModel(resolve_rig(cfg.config), cfg.n if n is None else n)
    return MpcDescription.from_rig(model, horizon=cfg.horizon if horizon is None else horizon,
                                   sample_time=cfg.sample_time, joint_limit=cfg.joint_limit)


@dataclass(frozen=True)
class LockstepRun:
    """Closed loops of several controllers advanced sample by sample."""

    t: Array
    x: dict[str, Array]
    u: dict[str, Array]
    step_ms: dict[str, Array]


#: Samples each controller runs in a row before the next one takes over (:func:`lockstep`).
BLOCK = 50


def lockstep(model: FsmsModel, controllers: dict[str, Any], x0: Array, duration: float, sample_time: float,
             progress: Callable[[str], None] | None = None, block: int = BLOCK) -> LockstepRun:
    """Run each controller's closed loop sample by sample, the controllers alternating in blocks.

    Round ``r`` runs samples ``r·block … (r+1)·block − 1`` of every loop in turn (A's block,
    B's block, …), so a drift of the machine over a round hits every controller alike while a
    controller's consecutive steps do not run between another's: interleaved sample by sample,
    a 0.05 ms step after a 12 ms IPOPT solve measures the refill of caches the peer evicted
    (measured: the same dense steps take 0.054 ms alone, 0.21 ms interleaved with do-mpc), not
    the controller.  Each loop holds its command over the sample and integrates the nonlinear
    acceleration-driven model (:func:`~fsms_design.sim.ideal_sample_step`); a non-finite state
    stops every loop at that sample.
    """
    step = ideal_sample_step(model, sample_time)
    k_max = round(duration / sample_time)
    xs = {k: [np.asarray(x0, float).copy()] for k in controllers}
    us: dict[str, list[float]] = {k: [] for k in controllers}
    ms: dict[str, list[float]] = {k: [] for k in controllers}
    for c in controllers.values():
        c.reset()
    stop = k_max
    for b0 in range(0, k_max, max(1, int(block))):
        if progress is not None:
            progress(f"step {b0}/{k_max}")
        for name, c in controllers.items():
            for i in range(b0, min(b0 + block, stop)):
                x = xs[name][-1]
                t = i * sample_time
                t0 = time.perf_counter()
                u = float(c.command(x.copy(), t))
                ms[name].append(1e3 * (time.perf_counter() - t0))
                us[name].append(u)
                xs[name].append(step(x, u, t))
                if not np.all(np.isfinite(xs[name][-1])):
                    stop = i + 1
                    break
        if stop < k_max:
            break
    return LockstepRun(sample_time * np.arange(stop + 1), {k: np.array(v[: stop + 1]) for k, v in xs.items()},
                       {k: np.array(v[:stop]) for k, v in us.items()}, {k: np.array(v[:stop]) for k, v in ms.items()})


WORKBENCH = "workbench-dense"
#: Peers whose optimum must agree with the workbench's to :data:`OPTIMUM_RTOL`.
EXACT_PEERS = ("daqp-cold", "piqp-dense", "osqp-sparse")
OPTIMUM_RTOL = 1e-6


def _builders(d: MpcDescription) -> dict[str, Callable[[], Any]]:
    return {WORKBENCH: lambda: build_controller("mpc", d), "daqp-cold": lambda: DaqpColdMpc(d),
            "piqp-dense": lambda: PiqpDenseMpc(d), "osqp-sparse": lambda: OsqpSparseMpc(d),
            "workbench-osqp": lambda: LinearMpc(d), "cvxpy-osqp": lambda: CvxpyMpc(d),
            "do-mpc-ipopt": lambda: DoMpc(d)}


def optimum_agreement(d: MpcDescription, states: Array, peers: dict[str, Any]) -> dict[str, Any]:
    """Relative difference of each peer's optimum from the workbench's at each state (module docstring).

    Every optimum is the sparse problem's objective at the planned inputs
    (:meth:`~fsms_design.mpc.DenseMpc.objective`); the reference is a fresh, unlimited dense solve.
    """
    ref = DenseMpc(d, time_budget=math.inf)
    rel: dict[str, list[float]] = {k: [] for k in peers}
    objective = []
    for x in states:
        ref.reset()
        ref.command(x, 0.0)
        j_ref = ref.objective(x, ref.plan.u) if ref.plan is not None else math.nan
        objective.append(j_ref)
        for name, peer in peers.items():
            peer.reset()
            peer.command(x, 0.0)
            v = peer.last_plan
            j = math.nan if v is None else ref.objective(x, np.asarray(v) * d.input_scale)
            rel[name].append(abs(j - j_ref) / max(1.0, abs(j_ref)))
    return {"objective": objective, "relative_difference": rel,
            "max_relative_difference": {k: max(v) for k, v in rel.items()}}


def _side_by_side(res: LockstepRun, base: str, suffix: str = "") -> tuple[dict[str, Any], dict[str, Any]]:
    """Per-step time summaries and paired ratios ``runner/base`` of one lockstep run (names + ``suffix``)."""
    per_step = {k + suffix: tail_summary(v) for k, v in res.step_ms.items()}
    wb = res.step_ms[base]
    ratios = {f"{k}{suffix}/{base}{suffix}": {**summary(v / wb), "ratio_of_medians":
                                              per_step[k + suffix]["median"] / per_step[base + suffix]["median"]}
              for k, v in res.step_ms.items() if k != base}
    return per_step, ratios


def _extra_runs(cfg: MpcConfig, say: Callable[[str], None]) -> dict[str, LockstepRun]:
    """The larger dense case against the cold DAQP peer, and the LTV controllers (module docstring)."""
    big = description(cfg, cfg.large_n, cfg.large_horizon)
    say(f"mpc: n = {cfg.large_n}, N = {cfg.large_horizon}")
    x_big = pluck_state(big.model, cfg.pluck, big.q_r0)
    large = lockstep(big.model, {WORKBENCH: build_controller("mpc", big), "daqp-cold": DaqpColdMpc(big)},
                     x_big, cfg.duration, cfg.sample_time)
    d = description(cfg)
    say("mpc: LTV")
    ltv = lockstep(d.model, {"workbench-ltv-dense": DenseLtvMpc(d), "workbench-ltv-osqp": LtvMpc(d)},
                   pluck_state(d.model, cfg.pluck, d.q_r0), cfg.duration, cfg.sample_time)
    return {"large": large, "ltv": ltv}


def run(cfg: MpcConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 3; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    d = description(cfg)
    model = d.model
    say("mpc: building the controllers")
    builds = {k: timed(b) for k, b in _builders(d).items()}
    controllers = {k: v.value for k, v in builds.items()}
    x0 = pluck_state(model, cfg.pluck, d.q_r0)
    res = lockstep(model, controllers, x0, cfg.duration, cfg.sample_time, lambda m: say(f"mpc: {m}"))
    lqr = lockstep(model, {"lqr": SaturatedLqr(d)}, x0, cfg.duration, cfg.sample_time)
    extra = _extra_runs(cfg, say)
    say("mpc: optima at the same states")
    k_half = max(1, res.u[WORKBENCH].size // 2)
    states = res.x[WORKBENCH][np.unique(np.linspace(0, k_half, cfg.accuracy_states).astype(int))]
    agreement = optimum_agreement(d, states, {k: controllers[k] for k in (*EXACT_PEERS, "cvxpy-osqp", "do-mpc-ipopt")})
    costs = {k: d.closed_loop_cost(res.x[k][:-1], res.u[k]) for k in controllers}
    costs["saturated-lqr"] = d.closed_loop_cost(lqr.x["lqr"][:-1], lqr.u["lqr"])
    peaks = {k: float(np.max(np.abs(res.x[k][:, 0]))) for k in controllers}
    peaks["saturated-lqr"] = float(np.max(np.abs(lqr.x["lqr"][:, 0])))
    per_step, ratios = _side_by_side(res, WORKBENCH)
    big = f" (n = {cfg.large_n}, N = {cfg.large_horizon})"
    for part, (base, suffix) in (("large", (WORKBENCH, big)), ("ltv", ("workbench-ltv-dense", ""))):
        ps, rt = _side_by_side(extra[part], base, suffix)
        per_step.update(ps)
        ratios.update(rt)
    after_first = {k: tail_summary(v[1:]) for k, v in res.step_ms.items()}
    stats = {k: controllers[k].stats() for k in (WORKBENCH, "workbench-osqp")}
    section = _section(cfg, d, builds, res, costs, peaks, agreement, per_step, ratios, after_first, stats)
    return section, _targets(cfg, per_step, ratios, after_first, costs, agreement, big)


def _section(cfg: MpcConfig, d: MpcDescription, builds: dict[str, Any], res: LockstepRun, costs: dict[str, float],
             peaks: dict[str, float], agreement: dict[str, Any], per_step: dict[str, Any], ratios: dict[str, Any],
             after_first: dict[str, Any], stats: dict[str, Any]) -> dict[str, Any]:
    failures = {k: ({key: st[key] for key in ("fallbacks_total", "infeasible_steps", "rejected")})
                for k, st in stats.items()}
    failures.update({k: {"fallbacks": c.failures} for k, c in res_controllers(res, builds).items()})
    rel = _cost_difference(costs)
    internal = ("solver", "solve_ms_median", "solve_ms_p99", "solve_ms_max", "solve_cpu_ms_median", "solve_cpu_ms_p99",
                "iterations_median", "iterations_max", "slowest_step_ms", "period_ms", "tolerance_met_steps", "steps")
    return {
        "name": "mpc",
        "title": "MPC per step: workbench (condensed QP, warm-started DAQP) vs DAQP cold, PIQP, OSQP, cvxpy, do-mpc",
        "problem": {
            "rig": d.model.rig.name, "n_modes": cfg.n, "states": d.nx, "horizon": cfg.horizon,
            "sample_time_s": cfg.sample_time, "joint_limit_rad": cfg.joint_limit,
            "rate_limit_rad_s": d.rate_limit_value, "accel_limit_rad_s2": d.accel_limit_value,
            "soft_constraints": list(d.soft_names), "pluck_m": cfg.pluck, "duration_s": cfg.duration,
            "steps": int(res.u[WORKBENCH].size),
            "loop": "nonlinear accel-driven model, ideal state feedback (the simulator's ideal sampled loop)",
            "dense_qp": {"variables": cfg.horizon, "soft_rows": cfg.horizon * len(d.soft_names),
                         "input_bounds": cfg.horizon},
            "sparse_qp_variables": int((cfg.horizon + 1) * d.nx + cfg.horizon * (1 + len(d.soft_names))),
            "larger_case": {"n_modes": cfg.large_n, "horizon": cfg.large_horizon},
            "settings": {"cvxpy": {"solver": "OSQP", **CVXPY_OSQP}, "osqp-sparse": OSQP_PEER, "do-mpc": IPOPT_OPTIONS},
        },
        "accuracy": {"check": f"optima of {', '.join(EXACT_PEERS)} within {OPTIMUM_RTOL:g} relative of the "
                              "workbench's at the same states; closed-loop cost of the workbench within 0.1 % of "
                              "do-mpc's (IPOPT, tight)",
                     "optimum": agreement, "closed_loop_cost": costs, "relative_difference_vs_do-mpc": rel,
                     "peak_joint_rad": peaks, "failures": failures},
        "repetitions": int(res.u[WORKBENCH].size), "order": list(res.step_ms),
        "build_s": {k: v.wall_s for k, v in builds.items()},
        "step_ms": per_step, "ratios": ratios, "step_ms_after_first_solve": after_first,
        "workbench_internal_stats": {k: {key: st[key] for key in internal} for k, st in stats.items()},
    }


def res_controllers(res: LockstepRun, builds: dict[str, Any]) -> dict[str, Any]:
    """The peers of a run (everything but the workbench's own controllers)."""
    return {k: builds[k].value for k in res.step_ms if k not in (WORKBENCH, "workbench-osqp")}


def _cost_difference(costs: dict[str, float]) -> float:
    ref = costs["do-mpc-ipopt"]
    return abs(costs[WORKBENCH] / ref - 1.0) if ref > 0 else math.inf


def _targets(cfg: MpcConfig, per_step: dict[str, Any], ratios: dict[str, Any], after_first: dict[str, Any],
             costs: dict[str, float], agreement: dict[str, Any], big: str) -> list[Target]:
    w = per_step[WORKBENCH]
    cold = ratios[f"daqp-cold/{WORKBENCH}"]
    ipopt = ratios[f"do-mpc-ipopt/{WORKBENCH}"]
    worst = max(agreement["max_relative_difference"][k] for k in EXACT_PEERS)
    ltv = per_step["workbench-ltv-dense"]
    large = per_step[WORKBENCH + big]
    return [
        Target("mpc: median time per step (n = 2, N = 50)", 0.05, "at_most", w["median"], "ms",
               f"{w['n']} steps, wall time of command()"),
        Target("mpc: median vs the cold-started DAQP peer (ratio of medians)", 1.0, "at_least",
               cold["ratio_of_medians"], "x", f"DAQP cold {per_step['daqp-cold']['median']:.3g} ms; median of the "
               f"per-step ratios {cold['median']:.3g}"),
        Target("mpc: p99 time per step", 0.3, "at_most", w["p99"], "ms", f"max {w['max']:.3g} ms"),
        Target("mpc: max time per step after the first solve", 2.0, "at_most", after_first[WORKBENCH]["max"], "ms",
               f"{after_first[WORKBENCH]['n']} steps after the cold start"),
        Target("mpc: speed-up vs do-mpc (IPOPT) on the same problem", 15.0, "at_least", ipopt["median"], "x",
               f"median of {ipopt['n']} per-step ratios (ratio of medians {ipopt['ratio_of_medians']:.3g})"),
        Target("mpc: closed-loop cost difference vs do-mpc", 0.1, "at_most", 100.0 * _cost_difference(costs), "%",
               f"workbench {costs[WORKBENCH]:.6g}, do-mpc {costs['do-mpc-ipopt']:.6g}"),
        Target("mpc: optima of the DAQP, PIQP and OSQP peers vs the workbench's", OPTIMUM_RTOL, "at_most", worst,
               "relative", f"{cfg.accuracy_states} states of the closed loop"),
        Target(f"mpc: median time per step{big}", 0.3, "at_most", large["median"], "ms",
               f"p99 {large['p99']:.3g} ms, DAQP cold {per_step['daqp-cold' + big]['median']:.3g} ms"),
        Target("mpc-ltv: p99 time per step (n = 2, N = 50)", 2.0, "at_most", ltv["p99"], "ms",
               f"median {ltv['median']:.3g} ms, sparse OSQP LTV p99 {per_step['workbench-ltv-osqp']['p99']:.3g} ms"),
    ]
