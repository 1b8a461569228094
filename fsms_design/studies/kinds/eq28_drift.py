"""Study kind ``eq28-drift``: the literal Eq. 28 law drifts into the singularity; regulation or MPC removes it.

The paper's law (Eq. 28), ``ddq_r = M_rf^+ (G_D dq_f + G_P q_f − N_fr dq_r)``, makes the
coupling momentum of Eq. 25 follow the beam: along ``φ(L)``::

    d/dt (cos q_r dq_r) = φ^T (G_D dq_f + G_P q_f) / (m_r L_r/2 · |φ|²)

exactly (ideal sensors and servo, any ``n``).  Integrated over a pluck from ``q_f0`` at rest,
once the beam is quiet the joint keeps::

    cos q_r dq_r → φ^T (−G_D q_f0 + G_P ∫ q_f dt) / (m_r L_r/2 · |φ|²)

(IMSC keeps the frequencies, so ``G_P = 0`` and the rate is ``−φ^T G_D q_f0/(m_r L_r/2 |φ|²)``):
``sin q_r`` grows at a constant rate and the joint runs into ``cos q_r = 0`` where ``M_rf``
vanishes (docs/model.rst item 4).  The simulator stops such a run with the status
``singular_M_rf`` — the expected result here, not a failure.  The same IMSC design with
its slow joint regulation (``law_from_design(..., joint_regulation=True)``), and a linear
MPC with joint limits, bring the joint back home.

Each law runs after a pluck in the ideal loop (ideal sensors, perfect acceleration servo;
continuous in time for the Eq. 28 laws) and in the realistic loop (motor, PID servo,
sensors, Kalman filter).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...analysis import settling_time
from ...checks import MODE_COUNT, POSITIVE, ZETA
from ...config import HORIZON, Rig
from ...controller import law_from_design
from ...design import tune
from ...model import FsmsModel
from ...mpc import MpcDescription, build_controller
from ...plant import DisturbanceSpec
from ...plots import Panel, Trace, time_response_figure
from ...sim import SimulationSpec, simulate
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import (
    DEG,
    check_params,
    distinct,
    finding,
    finite,
    loop_claim,
    metric,
    num,
    plant_modes_of,
    sim_plain,
    slug,
    zeta_text,
)

LAWS = ("eq28", "eq28+regulation", "mpc")
LOOPS = ("ideal", "realistic")
LAW_LABELS = {"eq28": "literal Eq. 28", "eq28+regulation": "Eq. 28 + joint regulation", "mpc": "MPC (joint limits)"}
CHANNELS = ("q_r", "dq_r", "tip_deflection", "ddq_r_cmd", "voltage")


def predicted_drift_rate(model: FsmsModel, g_p: np.ndarray, g_d: np.ndarray, q_f0: np.ndarray,
                         q_f_integral: np.ndarray | None = None) -> float:
    """Asymptotic ``cos q_r dq_r`` [rad/s] of the literal Eq. 28 after a release from ``q_f0`` (module docstring).

    ``q_f_integral`` is ``∫ q_f dt`` over the response (only needed when ``G_P != 0``).
    """
    tip = model.tip
    force = -np.asarray(g_d) @ np.asarray(q_f0)
    if q_f_integral is not None:
        force = force + np.asarray(g_p) @ np.asarray(q_f_integral)
    return float(tip @ force / (model.coupling * float(tip @ tip)))


def drift_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One law after a pluck in one loop: status, drift rate (measured and predicted), joint return, traces."""
    rig: Rig = params["rig"]
    n = int(params["n"])
    model = FsmsModel(rig, n)
    design = tune(model, "imsc", float(params["zeta"]))
    law_name = params["law"]
    if law_name == "mpc":
        desc = MpcDescription.from_rig(model, joint_limit=float(params["mpc_joint_limit_rad"]),
                                       horizon=int(params["mpc_horizon"]),
                                       sample_time=float(params["mpc_sample_time_s"]),
                                       damping_target=float(params["zeta"]))
        law: Any = build_controller("mpc", desc)
    else:
        law = law_from_design(design, "eq28", model=model, joint_regulation=law_name == "eq28+regulation")
    dist = DisturbanceSpec("pluck", float(params["pluck_m"]))
    spec = SimulationSpec(model, law, disturbance=dist, duration=float(params["duration_s"]),
                          ideal=params["loop"] == "ideal", seed=int(rng.integers(2**31)))
    res = simulate(spec)
    out = sim_plain(res, design_damping=float(design.damping_ratios[0]), channels=CHANNELS)
    t = res.t
    # the law acts on the design's view of the truth plant's deflection (the mass projection Π of
    # SimulationSpec.ideal_sensing), so the momentum balance takes the projected coordinates
    p_modes = spec.plant_order.modes
    proj = spec.ideal_sensing[1 : n + 1, 1 : p_modes + 1]
    q_f = np.column_stack([res.column(f"q_f{k + 1}") for k in range(p_modes)]) @ proj.T
    integral = np.trapezoid(q_f, t, axis=0) if t.size > 1 else np.zeros(n)
    out["predicted_drift_rate_rad_s"] = predicted_drift_rate(model, design.G_P, design.G_D, q_f[0], integral)
    q = res.column("q_r")
    # at the run's last sample (a literal run ends at the singularity: a mean over its last second would be
    # an angle the figure never shows at the end)
    out["final_joint_rad"] = float(abs(q[-1])) if q.size else float("nan")
    out["joint_return_s"] = settling_time(t, q, 0.1) if q.size else float("nan")
    out["singular_cos"] = rig.simulation.singular_cos
    out["mpc"] = law.stats() if law_name == "mpc" else None
    return out


def _check(study: Study) -> dict[str, Any]:
    return check_params(study.params, {
        "modes": MODE_COUNT, "target_zeta": ZETA, "pluck_mm": POSITIVE, "duration_s": POSITIVE,
        "mpc_joint_limit_rad": POSITIVE, "mpc_sample_time_s": POSITIVE, "mpc_horizon": HORIZON,
        "laws": distinct(LAWS), "loops": distinct(LOOPS)})


@study_kind(
    "eq28-drift",
    params={"modes": 1, "target_zeta": 0.05, "pluck_mm": 20.0, "duration_s": 10.0, "laws": list(LAWS),
            "loops": list(LOOPS), "mpc_joint_limit_rad": 0.3, "mpc_horizon": 40, "mpc_sample_time_s": 0.01},
    figures=("drift",),
    tables=("runs",),
)
def eq28_drift(study: Study) -> Plan:
    """The literal Eq. 28 law drifts into cos q_r = 0 after a pluck; joint regulation and MPC bring it home."""
    p = _check(study)
    cases = [Case(f"{label}/{loop}/{law}", drift_case,
                  {"rig": rig, "n": p["modes"], "zeta": p["target_zeta"], "law": law, "loop": loop,
                   "pluck_m": 1e-3 * p["pluck_mm"], "duration_s": p["duration_s"],
                   "mpc_joint_limit_rad": p["mpc_joint_limit_rad"], "mpc_horizon": p["mpc_horizon"],
                   "mpc_sample_time_s": p["mpc_sample_time_s"]})
             for label, rig in study.rigs for loop in p["loops"] for law in p["laws"]]
    return Plan(tuple(cases), _assemble)


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows, figures, findings, data = [], [], [], {}
    for label, _rig in study.rigs:
        for loop in p["loops"]:
            runs = {law: out.value(f"{label}/{loop}/{law}") for law in p["laws"]}
            for law, v in runs.items():
                if v is None:
                    continue
                mpc = v["mpc"] or {}
                rows.append((label, loop, LAW_LABELS[law], v.get("plant_modes"), v["status"], v["end_time_s"],
                             metric(v, "joint_drift_rate_rad_s"),
                             v["predicted_drift_rate_rad_s"] if law == "eq28" else None,
                             DEG * v["final_joint_rad"], DEG * (metric(v, "peak_joint_rad") or np.nan),
                             finite(v["joint_return_s"]), metric(v, "estimated_damping_ratio"),
                             metric(v, "peak_voltage_v"), mpc.get("solve_ms_median"), mpc.get("fallbacks_total"),
                             v["message"]))
                data[f"{label}/{loop}/{law}"] = {k: v[k] for k in ("status", "message", "end_time_s", "metrics",
                                                                    "predicted_drift_rate_rad_s", "final_joint_rad",
                                                                    "joint_return_s", "mpc")}
            findings += _findings(label, loop, runs)
            if study.wants_figure("drift") and any(v is not None for v in runs.values()):
                figures.append(_figure(label, loop, p, runs))
    tables = []
    if study.wants_table("runs"):
        tables.append(Table(
            "runs", "Each law after the pluck: how the run ended, the joint drift rate d(sin q_r)/dt = cos q_r dq_r "
            "(median over the second half of the run) and, for the literal law, its prediction from the momentum "
            "balance, the joint angle at the end time, the joint's return home (time to stay within 10 % of its "
            "peak) and the beam's damping",
            ("rig", "loop", "law", "plant modes", "status", "end time", "drift rate", "predicted drift rate",
             "final |q_r|", "peak |q_r|", "joint return", "ζ estimated", "peak voltage", "MPC solve median",
             "MPC fallbacks", "message"),
            ("", "", "", "1", "", "s", "rad/s", "rad/s", "deg", "deg", "s", "1", "V", "ms", "1", ""), tuple(rows),
            note="The predicted rate is exact in the ideal loop (ideal sensors and servo); the realistic loop adds "
                 "the servo's tracking error and the estimator."))
    summary = _summary(study, p, out)
    return StudyResult(summary=summary, findings=tuple(findings), tables=tuple(tables), figures=tuple(figures),
                       data=data)


def _findings(label: str, loop: str, runs: Mapping[str, Any]) -> list[Finding]:
    """The literal law's drift (an observation: the singularity is the result); the regulated law's and the
    MPC's claims (the run completes, the beam realises the design's damping) with their statuses."""
    out = []
    lit, reg, mpc = runs.get("eq28"), runs.get("eq28+regulation"), runs.get("mpc")
    if lit is not None:
        out.append(Finding(f"{label}, {loop} loop: the literal Eq. 28 law ends '{lit['status']}' at t = "
                           f"{num(lit['end_time_s'], 's')}; the joint drifts at cos q_r dq_r = "
                           f"{num(metric(lit, 'joint_drift_rate_rad_s'), 'rad/s')} (momentum balance: "
                           f"{num(lit['predicted_drift_rate_rad_s'], 'rad/s')})."))
    for name, v in (("with joint regulation", reg), ("with MPC", mpc)):
        if v is not None:
            peak = metric(v, "peak_joint_rad")
            text = (f"{label}, {loop} loop, {name}: '{v['status']}' after {num(v['end_time_s'], 's')}, joint back "
                    f"to {num(DEG * v['final_joint_rad'], 'deg')} (peak {num(None if peak is None else DEG * peak)}"
                    f" deg), beam ζ ≈ {zeta_text(v)}.")
            promised = (v.get("metrics") or {}).get("linear_damping_ratio")
            out.append(finding(text, [loop_claim(v, promised, f"{loop} loop {name}")]))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    loop = "ideal" if "ideal" in p["loops"] else p["loops"][0]
    lit = out.value(f"{label}/{loop}/eq28")
    parts = []
    if lit is not None:
        parts.append(f"{label}, {loop} loop on the truth plant of {plant_modes_of((lit,))} modes: literal Eq. 28 "
                     f"drifts at {num(metric(lit, 'joint_drift_rate_rad_s'), 'rad/s')} (predicted "
                     f"{num(lit['predicted_drift_rate_rad_s'])}) and ends {lit['status']} at "
                     f"{num(lit['end_time_s'], 's')}")
    for law, name in (("eq28+regulation", "regulated"), ("mpc", "MPC")):
        v = out.value(f"{label}/{loop}/{law}")
        if v is not None:
            parts.append(f"{name}: joint home to {num(DEG * v['final_joint_rad'], 'deg')}")
    return "; ".join(parts) or "no run completed"


def _figure(label: str, loop: str, p: Mapping[str, Any], runs: Mapping[str, Any]) -> FigureOut:
    q, rate, tip = [], [], []
    for law, v in runs.items():
        if v is None:
            continue
        tr = v["traces"]
        name = f"{LAW_LABELS[law]} ({v['status']})"
        q.append(Trace(name, tr["t"], DEG * tr["q_r"]))
        rate.append(Trace(name, tr["t"], tr["dq_r"] * np.cos(tr["q_r"])))
        tip.append(Trace(name, tr["t"], 1e3 * tr["tip_deflection"]))
    t_end = max(v["traces"]["t"][-1] for v in runs.values() if v is not None)
    t_line = np.array([0.0, t_end])
    lit = runs.get("eq28")
    if lit is not None:
        c = lit["singular_cos"]
        lim = DEG * np.arccos(c)
        q.append(Trace(f"singular: |cos q_r| < {c:g} (±{lim:.3g} deg)", t_line, None,
                       envelope=(np.full(2, -lim), np.full(2, lim))))
        r = lit["predicted_drift_rate_rad_s"]
        rate.append(Trace(f"predicted drift rate {r:.3g} rad/s (momentum balance)", t_line, None,
                          envelope=(np.full(2, r), np.full(2, r))))
    panels = [Panel("joint angle q_r", "deg", q), Panel("cos q_r · dq_r", "rad/s", rate),
              Panel("tip deflection w(L_f)", "mm", tip)]
    fig = time_response_figure(panels, title=f"{label}, {loop} loop: pluck of {p['pluck_mm']:g} mm, "
                               f"IMSC ζ = {p['target_zeta']:g}")
    return FigureOut("drift", f"drift_{slug(label)}_{loop}",
                     f"{label}, {loop} loop: the joint after a {p['pluck_mm']:g} mm pluck under the literal Eq. 28 law "
                     "(stops where M_rf is singular), the same law with joint regulation, and MPC. Dashed: the "
                     "singular angle and the drift rate predicted by the momentum balance of Eq. 25.", fig)
