"""Study kind ``mpc-vs-linear``: MPC against linear laws under joint limits, for growing plucks.

Linear laws ignore the joint's stops: their joint excursion grows in proportion to the
disturbance.  The linear MPC of :mod:`fsms_design.mpc` (dense QP by DAQP, soft joint and rate limits,
hard acceleration limit, soft amplifier limits) keeps the joint within its limit by
construction.  For each pluck size the study runs, in the realistic loop (motor, PID servo,
sensors, Kalman filter, the rig's ``Ts``; the MPC re-plans every ``mpc_sample_time_s``):

- ``mpc``: the linear MPC (:func:`~fsms_design.mpc.build_controller`, the solver the description's
  ``[mpc] solver`` picks) of the rig's ``[mpc]`` description with the
  study's joint limit and horizon;
- ``lqr``: :class:`~fsms_design.mpc.SaturatedLqr`, the unconstrained LQR of the *same* weights
  saturated at the acceleration limit (what the MPC does when no limit is active);
- ``place``: a pole-placement design (:func:`~fsms_design.design.tune`) for the MPC's
  unconstrained damping target, as a linear law.

It reports the peak joint angle against the limit, the motor voltage, the realised beam
damping, the MPC's fallbacks and infeasible steps, and its solve times (wall and CPU time
per MPC step, measured in the worker on a shared machine: indicative only).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...checks import MODE_COUNT, POSITIVE, Choice, Items
from ...config import HORIZON, Rig
from ...controller import law_from_design
from ...design import tune
from ...estimator import ESTIMATORS
from ...model import FsmsModel
from ...mpc import MpcDescription, SaturatedLqr, build_controller
from ...plant import DisturbanceSpec
from ...plots import Panel, Trace, time_response_figure
from ...sim import SimulationSpec, simulate
from ...status import Status, Verdict
from ..core import Case, FigureOut, Finding, Outcomes, Override, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import (
    DEG,
    check_params,
    distinct,
    finding,
    metric,
    num,
    panel_lines_figure,
    plant_modes_of,
    realtime_verdict,
    run_verdict,
    sim_plain,
    slug,
    xy_series,
)

LAWS = ("mpc", "lqr", "place")
LAW_LABELS = {"mpc": "MPC", "lqr": "saturated LQR (MPC weights)", "place": "pole placement"}


def description(model: FsmsModel, params: Mapping[str, Any]) -> MpcDescription:
    """The MPC problem: the rig's ``[mpc]`` section with the study's joint limit, horizon and sample time."""
    return MpcDescription.from_rig(model, joint_limit=float(params["joint_limit_rad"]),
                                   horizon=int(params["horizon"]), sample_time=float(params["mpc_sample_time_s"]))


def limits_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One law after one pluck in the realistic loop: peaks against the limits, damping, MPC statistics."""
    rig: Rig = params["rig"]
    model = FsmsModel(rig, int(params["n"]))
    desc = description(model, params)
    name = params["law"]
    if name == "mpc":
        law: Any = build_controller("mpc", desc)
    elif name == "lqr":
        law = SaturatedLqr(desc)
    else:
        law = law_from_design(tune(model, "place", desc.settings.damping_target))
    spec = SimulationSpec(model, law, estimator=params["estimator"],
                          disturbance=DisturbanceSpec("pluck", float(params["pluck_m"])),
                          duration=float(params["duration_s"]), seed=int(rng.integers(2**31)))
    res = simulate(spec)
    channels = ("q_r", "tip_deflection", "voltage") if params["traces"] else ()
    out = sim_plain(res, channels=channels, floor=0.02)
    out["mpc"] = law.stats() if name == "mpc" else None
    out["joint_limit_rad"] = desc.settings.joint_limit
    out["voltage_limit_v"] = rig.motor.voltage_limit
    out["accel_limit"] = desc.accel_limit_value
    out["damping_target"] = desc.settings.damping_target
    return out


def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {
        "modes": MODE_COUNT, "laws": distinct(LAWS), "plucks_mm": Items(POSITIVE), "joint_limit_rad": POSITIVE,
        "duration_s": POSITIVE, "mpc_sample_time_s": POSITIVE, "horizon": HORIZON, "estimator": Choice(ESTIMATORS)})
    p["plucks_mm"] = tuple(sorted(p["plucks_mm"]))
    return p


@study_kind(
    "mpc-vs-linear",
    params={"modes": 2, "joint_limit_rad": 0.05, "plucks_mm": [5.0, 10.0, 20.0, 40.0, 80.0], "laws": list(LAWS),
            "duration_s": 6.0, "horizon": 50, "mpc_sample_time_s": 0.01, "estimator": "kalman"},
    figures=("limits", "responses"),
    tables=("runs",),
)
def mpc_vs_linear(study: Study) -> Plan:
    """MPC vs linear laws under joint limits for growing plucks: peak angle vs limit, voltage, damping, solve times."""
    p = _check(study)
    top = p["plucks_mm"][-1]
    cases = [Case(f"{label}/pluck={mm:g}mm/{law}", limits_case,
                  {"rig": rig, "n": p["modes"], "law": law, "pluck_m": 1e-3 * mm,
                   "joint_limit_rad": p["joint_limit_rad"], "horizon": p["horizon"],
                   "mpc_sample_time_s": p["mpc_sample_time_s"], "duration_s": p["duration_s"],
                   "estimator": p["estimator"], "traces": mm == top})
             for label, rig in study.rigs for mm in p["plucks_mm"] for law in p["laws"]]
    return Plan(tuple(cases), _assemble)


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows, figures, findings = [], [], []
    data: dict[str, Any] = {}
    for label, _rig in study.rigs:
        vals = {(mm, law): out.value(f"{label}/pluck={mm:g}mm/{law}") for mm in p["plucks_mm"] for law in p["laws"]}
        for (mm, law), v in vals.items():
            if v is None:
                continue
            mpc = v["mpc"] or {}
            q = metric(v, "peak_joint_rad")
            rows.append((label, mm, LAW_LABELS[law], v["status"], v.get("plant_modes"), None if q is None else DEG * q,
                         None if q is None else q / v["joint_limit_rad"], metric(v, "peak_voltage_v"),
                         metric(v, "rms_voltage_v"), v["saturation"].get("voltage"),
                         metric(v, "estimated_damping_ratio"),
                         metric(v, "settling_time_s"), mpc.get("fallbacks_total"), mpc.get("infeasible_steps"),
                         mpc.get("solve_ms_median"), mpc.get("solve_ms_p99"), mpc.get("solve_ms_max"),
                         mpc.get("solve_cpu_ms_median")))
            data[f"{label}/pluck={mm:g}mm/{law}"] = {"status": v["status"], "metrics": v["metrics"], "mpc": v["mpc"],
                                                     "joint_limit_rad": v["joint_limit_rad"]}
        figures += _figures(study, p, label, vals)
        findings += _findings(label, p, vals)
    tables = []
    if study.wants_table("runs"):
        tables.append(Table(
            "runs", f"Every law after every pluck (realistic loop): peak joint angle and its ratio to the limit "
            f"±{DEG * p['joint_limit_rad']:.3g} deg, motor voltage (and samples at the amplifier limit), realised beam "
            "damping and settling, MPC fallbacks, infeasible steps (the limits could not all be met) and solve times",
            ("rig", "pluck", "law", "status", "plant modes", "peak |q_r|", "peak |q_r| / limit", "peak voltage",
             "RMS voltage", "samples at voltage limit", "ζ estimated", "settling", "MPC fallbacks",
             "MPC infeasible steps", "solve median", "solve p99", "solve max", "solve CPU median"),
            ("", "mm", "", "", "1", "deg", "1", "V", "V", "1", "1", "s", "1", "1", "ms", "ms", "ms", "ms"), tuple(rows),
            note="Solve times are wall (and CPU) times per MPC step in a study worker, which shares the machine with "
                 "other cases: indicative, not a benchmark."))
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings), tables=tuple(tables),
                       figures=tuple(figures), data=data, overrides=mpc_overrides(study, p))


def _series(p: Mapping[str, Any], vals: Mapping[tuple[float, str], Any], law: str, fn: Any) -> tuple[np.ndarray, ...]:
    return xy_series(p["plucks_mm"], lambda mm: vals.get((mm, law)), fn)


def _figures(study: Study, p: Mapping[str, Any], label: str,
             vals: Mapping[tuple[float, str], Any]) -> list[FigureOut]:
    figs = []
    any_v = next((v for v in vals.values() if v is not None), None)
    if any_v is None:
        return figs
    plucks = np.array(p["plucks_mm"])
    if study.wants_figure("limits"):
        def q_ratio(v: Any) -> float | None:
            q = metric(v, "peak_joint_rad")
            return None if q is None else q / v["joint_limit_rad"]

        joint = {LAW_LABELS[law]: _series(p, vals, law, q_ratio) for law in p["laws"]}
        joint["joint limit"] = (plucks, np.ones(plucks.size))
        volts = {LAW_LABELS[law]: _series(p, vals, law, lambda v: metric(v, "peak_voltage_v")) for law in p["laws"]}
        volts["amplifier limit"] = (plucks, np.full(plucks.size, any_v["voltage_limit_v"]))
        zeta = {LAW_LABELS[law]: _series(p, vals, law, lambda v: metric(v, "estimated_damping_ratio"))
                for law in p["laws"]}
        if any_v.get("damping_target"):
            zeta[f"damping target ζ = {num(any_v['damping_target'])}"] = (plucks, np.full(plucks.size,
                                                                                     any_v["damping_target"]))
        figs.append(FigureOut(
            "limits", f"limits_{slug(label)}",
            f"{label}: peak joint angle over the joint limit ±{DEG * p['joint_limit_rad']:.3g} deg, peak motor voltage "
            "and realised beam damping against the pluck size (realistic loop).",
            panel_lines_figure([("joint angle", joint, "peak |q_r| / joint limit [1]"),
                                ("motor voltage", volts, "peak motor voltage [V]"),
                                ("beam damping", zeta, "realised damping ratio ζ [1]")],
                               xlabel="pluck (initial tip deflection) [mm]", logx=True, logy=(True, True, False),
                               sharey=False,
                               title=f"{label}: MPC vs linear laws under a joint limit")))
    top = p["plucks_mm"][-1]
    runs = {law: v for law in p["laws"] if (v := vals.get((top, law))) is not None and "q_r" in v["traces"]}
    if study.wants_figure("responses") and runs:
        t_any = next(iter(runs.values()))["traces"]["t"]
        t_line = np.array([t_any[0], t_any[-1]])
        lim = DEG * p["joint_limit_rad"]
        vlim = any_v["voltage_limit_v"]
        q = [Trace(LAW_LABELS[law], v["traces"]["t"], DEG * v["traces"]["q_r"]) for law, v in runs.items()]
        q.append(Trace(f"joint limit ±{lim:.3g} deg", t_line, None, envelope=(np.full(2, -lim), np.full(2, lim))))
        tip = [Trace(LAW_LABELS[law], v["traces"]["t"], 1e3 * v["traces"]["tip_deflection"]) for law, v in runs.items()]
        volt = [Trace(LAW_LABELS[law], v["traces"]["t"], v["traces"]["voltage"]) for law, v in runs.items()
                if "voltage" in v["traces"]]
        volt.append(Trace(f"amplifier limit ±{vlim:g} V", t_line, None, envelope=(np.full(2, -vlim), np.full(2, vlim))))
        fig = time_response_figure([Panel("joint angle q_r", "deg", q), Panel("tip deflection w(L_f)", "mm", tip),
                                    Panel("motor voltage", "V", volt)],
                                   title=f"{label}: pluck of {top:g} mm, realistic loop")
        figs.append(FigureOut("responses", f"responses_{slug(label)}",
                              f"{label}: the largest pluck ({top:g} mm) under each law; dashed: the joint limit and "
                              "the amplifier's voltage limit.", fig))
    return figs


#: Excess of the MPC's peak joint angle over its (soft) limit that still counts as kept: 1 % (the limit is
#: a soft constraint on the design model; the truth plant and the estimator move the realised peak a little).
#: Up to 5 % is a ``warning``, beyond it the claim "keeps the joint limit" is ``target-missed``.
LIMIT_KEPT, LIMIT_WARN = 1.01, 1.05


def limit_verdict(ratio: float | None, what: str) -> Verdict:
    """Whether a peak ``|q_r|`` / joint limit ``ratio`` keeps the limit (:data:`LIMIT_KEPT`, :data:`LIMIT_WARN`)."""
    if ratio is None:
        return Verdict(Status.FAILED, f"{what}: no peak joint angle measured")
    if ratio <= LIMIT_KEPT:
        return Verdict(Status.OK)
    status = Status.WARNING if ratio <= LIMIT_WARN else Status.TARGET_MISSED
    return Verdict(status, f"{what}: peak |q_r| is {num(ratio)} × the joint limit")


def _q_ratio(v: Mapping[str, Any] | None) -> float | None:
    q = metric(v, "peak_joint_rad")
    return None if q is None else q / v["joint_limit_rad"]


def _findings(label: str, p: Mapping[str, Any], vals: Mapping[tuple[float, str], Any]) -> list[Finding]:
    """Per law where it exceeds the joint limit; for the MPC the claims (limit kept, real time) with statuses."""
    out = []
    for law in p["laws"]:
        runs = [(mm, v) for mm in p["plucks_mm"] if (v := vals.get((mm, law))) is not None]
        over = [mm for mm, v in runs if (_q_ratio(v) or 0.0) > LIMIT_KEPT]
        first = f"from {over[0]:g} mm on" if over else "never"
        text = f"{label}, {LAW_LABELS[law]}: exceeds the joint limit {first}"
        if law != "mpc":
            out.append(Finding(text + "."))
            continue
        st = [v["mpc"] for _, v in runs if v["mpc"]]
        verdicts = [limit_verdict(_q_ratio(v), f"MPC, {mm:g} mm") for mm, v in runs]
        verdicts += [run_verdict(v, f"MPC, {mm:g} mm") for mm, v in runs]
        verdicts += [Verdict(s["verdict"]["status"], f"MPC: {s['verdict']['reason']}") for s in st if s.get("verdict")]
        if st:
            rt = realtime_verdict(st, "MPC")
            verdicts.append(rt)
            text += (f"; {sum(s['fallbacks_total'] for s in st)} fallbacks and "
                     f"{sum(s['infeasible_steps'] for s in st)} infeasible steps in all runs, median solve "
                     f"{num(_median_solve(st), 'ms')}, worst {num(rt.numbers['solve_ms_max'], 'ms')} against the "
                     f"re-plan period {num(rt.numbers['period_ms'], 'ms')} "
                     f"({rt.numbers['steps_over_period']} of {rt.numbers['steps']} steps later than it)")
        out.append(finding(text + ".", verdicts))
    return out


def _median_solve(st: list[Mapping[str, Any]]) -> float:
    """The median over runs of each run's median MPC solve time [ms] (the headline's and the findings' number)."""
    return float(np.median([s["solve_ms_median"] for s in st]))


def mpc_overrides(study: Study, p: Mapping[str, Any]) -> tuple[Override, ...]:
    """The rigs' ``[mpc]`` values this study replaces (joint limit, horizon, MPC sample time)."""
    out = []
    for label, rig in study.rigs:
        for key, par, unit in (("joint_limit", "joint_limit_rad", "rad"), ("horizon", "horizon", "1"),
                               ("sample_time", "mpc_sample_time_s", "s")):
            if p[par] != getattr(rig.mpc, key):
                out.append(Override(label, f"mpc.{key}", p[par], unit, f"study.{par} (the rig file gives "
                                                                        f"{num(getattr(rig.mpc, key))})"))
    return tuple(out)


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    top = p["plucks_mm"][-1]
    parts = []
    for law in p["laws"]:
        v = out.value(f"{label}/pluck={top:g}mm/{law}")
        q = metric(v, "peak_joint_rad") if v else None
        if q is not None:
            parts.append(f"{law} {num(q / v['joint_limit_rad'])}")
    st = [v["mpc"] for mm in p["plucks_mm"] if (v := out.value(f"{label}/pluck={mm:g}mm/mpc")) and v["mpc"]]
    tail = ""
    if st:
        worst_ms = max(s["solve_ms_max"] for s in st)
        tail = (f"; MPC median solve {num(_median_solve(st), 'ms')} (worst {num(worst_ms, 'ms')}"
                f" against the {num(st[0]['period_ms'], 'ms')} re-plan period), "
                f"{sum(s['fallbacks_total'] for s in st)} fallbacks")
    order = plant_modes_of(out.value(f"{label}/pluck={top:g}mm/{law}") for law in p["laws"])
    return (f"{label}, pluck {top:g} mm, truth plant of {order} modes: peak |q_r| / limit " + ", ".join(parts)
            + tail)
