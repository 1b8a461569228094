"""Study kind ``damping-sweep``: designed against realised damping for every method and target, in three loops.

For each method of :func:`fsms_design.design.tune` and each damping target the design is
evaluated

- in the **linear** design model: the first flexible mode of ``A − B K``
  (:func:`~fsms_design.analysis.linear_first_mode`) and the least damped one;
- in the **ideal nonlinear** loop: the nonlinear model (Eq. 14, full ``M_rf(q_r)`` and
  ``N_fr``) with ideal sensors and a perfect acceleration servo, continuous in time;
- in the **realistic** loop: DC motor and amplifier, the PID servo, sensors with noise and
  quantisation, the estimator, sampling at the rig's ``Ts``;

after the same pluck (a static tip deflection).  The realised damping of the two simulated
loops is identified from the tip-deflection decay (:func:`~fsms_design.decay.decay_damping`:
damped-sinusoid fit, else logarithmic decrement), which the first mode dominates; the
costs are the peak joint angle and the peak and RMS motor voltage of the realistic loop
(and the linear prediction of the peak angle, ``peak_angle_per_mm`` times the pluck).

In the frequency domain (:mod:`._frequency`, :mod:`fsms_design.frequency`): the Bode plot of each
method's loop ``K (sI − A)^-1 B`` at the plant input for the response target with its gain and
phase margins marked (and the margins of every design in a table), the frequency response from
the joint acceleration to the tip deflection of the design model against the default truth
plant with the Nyquist frequency of ``Ts``, and the root locus of each method's closed-loop poles
over the damping targets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ...analysis import linear_first_mode
from ...checks import MODE_COUNT, POSITIVE, ZETA, Choice, Items
from ...config import Rig
from ...controller import law_from_design
from ...design import METHODS, tune
from ...estimator import ESTIMATORS
from ...model import FsmsModel
from ...plant import DisturbanceSpec
from ...plots import Panel, Trace, time_response_figure
from ...sim import SimulationSpec, simulate
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from . import _frequency
from ._common import (
    DEG,
    check_params,
    design_plain,
    distinct,
    finding,
    finite,
    loop_claim,
    metric,
    num,
    panel_lines_figure,
    plant_modes_of,
    realised_verdict,
    run_verdict,
    sim_plain,
    slug,
    stability_verdict,
    xy_series,
)

LOOPS = ("linear", "ideal", "realistic")


def sweep_duration(zeta: float, omega1: float, floor: float, cap: float) -> float:
    """Record length [s]: 1.5 times the time the target's envelope needs to fall to ``floor``, plus 1 s, capped."""
    return float(min(cap, 1.0 + 1.5 * math.log(1.0 / floor) / (zeta * omega1)))


def sweep_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One (method, target): the design, its linear first mode and both simulated loops after a pluck."""
    rig: Rig = params["rig"]
    model = FsmsModel(rig, int(params["n"]))
    zeta = float(params["zeta"])
    design = tune(model, params["method"], zeta)
    z1, w1 = linear_first_mode(model, design.K)
    floor = float(params["floor"])
    duration = sweep_duration(zeta, float(model.locked_modes[0][0]), floor, float(params["max_duration_s"]))
    dist = DisturbanceSpec("pluck", float(params["pluck_m"]))
    law = law_from_design(design)
    channels = ("q_r", "tip_deflection", "voltage") if params["traces"] else ()
    out: dict[str, Any] = {"design": design_plain(design), "linear_zeta1": z1, "linear_omega1_rad_s": w1,
                           "duration_s": duration}
    for loop in ("ideal", "realistic"):
        res = simulate(SimulationSpec(model, law, estimator=params["estimator"], disturbance=dist, duration=duration,
                                      ideal=loop == "ideal", seed=int(rng.integers(2**31))))
        out[loop] = sim_plain(res, design_damping=z1, channels=channels, floor=floor)
    return out


def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {
        "modes": MODE_COUNT, "methods": distinct(METHODS), "targets": Items(ZETA), "pluck_mm": POSITIVE,
        "max_duration_s": POSITIVE, "floor": ZETA, "response_target": ZETA, "estimator": Choice(ESTIMATORS)})
    p["targets"] = tuple(sorted(p["targets"]))
    return p


@study_kind(
    "damping-sweep",
    params={"modes": 2, "methods": list(METHODS), "targets": [0.01, 0.02, 0.05, 0.1, 0.2], "pluck_mm": 20.0,
            "max_duration_s": 40.0, "estimator": "kalman", "floor": 0.02, "response_target": 0.05},
    figures=("realised_damping", "costs", "responses", "bode", "tip_response", "root_locus"),
    tables=("sweep", "margins"),
)
def damping_sweep(study: Study) -> Plan:
    """Designed vs realised ζ for every method: linear model, ideal nonlinear loop, realistic loop; the costs."""
    p = _check(study)
    cases = [Case(f"{label}/{m}/zeta={z:g}", sweep_case,
                  {"rig": rig, "n": p["modes"], "method": m, "zeta": z, "pluck_m": 1e-3 * p["pluck_mm"],
                   "max_duration_s": p["max_duration_s"], "estimator": p["estimator"], "floor": p["floor"],
                   "traces": math.isclose(z, p["response_target"])})
             for label, rig in study.rigs for m in p["methods"] for z in p["targets"]]
    return Plan(tuple(cases), _assemble)


def _realised(v: Mapping[str, Any], loop: str) -> float | None:
    if loop == "linear":
        return finite(v["linear_zeta1"])
    return metric(v[loop], "estimated_damping_ratio")


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows, figures, findings, margin_rows = [], [], [], []
    data: dict[str, Any] = {}
    for label, rig in study.rigs:
        vals = {(m, z): out.value(f"{label}/{m}/zeta={z:g}") for m in p["methods"] for z in p["targets"]}
        for (m, z), v in vals.items():
            if v is None:
                continue
            d = v["design"]
            ideal, real = v["ideal"], v["realistic"]
            rows.append((label, m, z, v["linear_zeta1"], d["achieved_min_damping"], _realised(v, "ideal"),
                         _realised(v, "realistic"), metric(ideal, "settling_time_s"), metric(real, "settling_time_s"),
                         DEG * d["peak_angle_per_mm"] * p["pluck_mm"], DEG * (metric(real, "peak_joint_rad") or np.nan),
                         metric(real, "peak_voltage_v"), metric(real, "rms_voltage_v"), real["status"],
                         real.get("plant_modes")))
            data[f"{label}/{m}/zeta={z:g}"] = {
                "linear_zeta1": v["linear_zeta1"], "least_zeta": d["achieved_min_damping"], "ideal": ideal["metrics"],
                "realistic": real["metrics"], "K": d["K"], "duration_s": v["duration_s"]}
        figures += _figures(study, p, label, rig, vals)
        extra, margins = _frequency_figures(study, p, label, rig, vals)
        figures += extra
        margin_rows += margins
        findings += _findings(label, p, vals)
        margin_note = _frequency.margin_finding(label, margins)
        findings += [margin_note] if margin_note is not None else []
    tables = []
    if study.wants_table("sweep"):
        tables.append(Table(
            "sweep", "Designed against realised first-mode damping ratio in the three loops, settling to 2 %, and "
            f"what each target costs after a {p['pluck_mm']:g} mm pluck (realistic loop: peak joint angle, peak and "
            "RMS motor voltage; linear: predicted peak joint angle)",
            ("rig", "method", "target ζ", "linear ζ_1", "linear least ζ", "ideal ζ", "realistic ζ",
             "ideal settling", "realistic settling", "linear peak |q_r|", "realistic peak |q_r|", "peak voltage",
             "RMS voltage", "realistic status", "plant modes"),
            ("", "", "1", "1", "1", "1", "1", "s", "s", "deg", "deg", "V", "V", "", "1"), tuple(rows),
            note="ζ of the simulated loops is identified from the tip-deflection decay (dominated by mode 1). Both "
                 "simulated loops run on the default truth plant (plant modes: its assumed modes, the design's "
                 "first n of them); the linear columns are the design model's."))
    if study.wants_table("margins"):
        tables.append(Table(
            "margins", "Stability margins of each design's loop at the plant input, L(s) = K (sI − A)⁻¹ B on the "
            "design model (the loop broken at the joint-acceleration demand), and the frequencies where they are "
            "read", ("rig", "method", "target ζ", "gain margin", "phase crossover ω", "phase margin",
                     "gain crossover ω"), ("", "", "1", "1", "rad/s", "deg", "rad/s"), tuple(margin_rows),
            note="An empty gain margin and phase crossover: the phase never crosses −180° above 0 rad/s (∞)."))
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings), tables=tuple(tables),
                       figures=tuple(figures), data=data)


def _curve(p: Mapping[str, Any], vals: Mapping[tuple[str, float], Any], m: str, fn: Any) -> tuple[np.ndarray, ...]:
    return xy_series(p["targets"], lambda z: vals.get((m, z)), fn)


def _figures(study: Study, p: Mapping[str, Any], label: str, rig: Rig,
             vals: Mapping[tuple[str, float], Any]) -> list[FigureOut]:
    figs = []
    s = slug(label)
    names = {"linear": "linear model (eig of A − BK)", "ideal": "ideal nonlinear loop",
             "realistic": "realistic loop"}
    if study.wants_figure("realised_damping"):
        panels = [(names[loop], {m: _curve(p, vals, m, lambda v, lp=loop: _realised(v, lp)) for m in p["methods"]})
                  for loop in LOOPS]
        figs.append(FigureOut(
            "realised_damping", f"realised_damping_{s}",
            f"{label}: realised against designed (target) damping ratio of the first beam mode in the three loops; "
            f"n = {p['modes']} modes, pluck {p['pluck_mm']:g} mm. Dashed: realised = designed. The LMI design "
            "places its poles inside a cone at least as damped as the target, so it lies above the line.",
            panel_lines_figure(panels, xlabel="target damping ratio ζ [1]", ylabel="realised damping ratio ζ_1 [1]",
                               logx=True, logy=True, identity=True, title=f"{label}: realised against designed ζ")))
    if study.wants_figure("costs"):
        joint, volts = {}, {}
        for m in p["methods"]:
            joint[f"{m}, realistic loop"] = _curve(
                p, vals, m, lambda v: DEG * (metric(v["realistic"], "peak_joint_rad") or np.nan))
            joint[f"{m}, linear prediction"] = _curve(
                p, vals, m, lambda v: DEG * v["design"]["peak_angle_per_mm"] * p["pluck_mm"])
            volts[f"{m}, peak"] = _curve(p, vals, m, lambda v: metric(v["realistic"], "peak_voltage_v"))
            volts[f"{m}, RMS"] = _curve(p, vals, m, lambda v: metric(v["realistic"], "rms_voltage_v"))
        figs.append(FigureOut(
            "costs", f"costs_{s}",
            f"{label}: what each damping target costs after a {p['pluck_mm']:g} mm pluck. Left: peak joint angle "
            "(realistic loop, solid; the linear design model's prediction, dashed). Right: peak and RMS motor voltage "
            f"of the realistic loop (amplifier limit {rig.motor.voltage_limit:g} V; the 12-bit potentiometer's "
            "quantisation dithers the servo, which sets a floor under the voltage).",
            panel_lines_figure([("peak joint angle", joint, "peak joint angle |q_r| [deg]"),
                                ("motor voltage", volts, "motor voltage [V]")],
                               xlabel="target damping ratio ζ [1]", logx=True, logy=True, sharey=False,
                               title=f"{label}: joint angle and voltage each target costs")))
    if study.wants_figure("responses"):
        z = next((t for t in p["targets"] if math.isclose(t, p["response_target"])), None)
        runs = {m: vals.get((m, z)) for m in p["methods"]} if z is not None else {}
        runs = {m: v for m, v in runs.items() if v is not None and "t" in v["realistic"]["traces"]
                and "q_r" in v["realistic"]["traces"]}
        if runs:
            panels = []
            for key, name, unit, scale in (("tip_deflection", "tip deflection w(L_f)", "mm", 1e3),
                                           ("q_r", "joint angle q_r", "deg", DEG),
                                           ("voltage", "motor voltage", "V", 1)):
                traces = [Trace(m, v["realistic"]["traces"]["t"], scale * v["realistic"]["traces"][key])
                          for m, v in runs.items() if key in v["realistic"]["traces"]]
                panels.append(Panel(name, unit, traces))
            fig = time_response_figure(panels, title=f"{label}: realistic loop, target ζ = {z:g}, "
                                       f"pluck {p['pluck_mm']:g} mm")
            figs.append(FigureOut("responses", f"responses_{s}",
                                  f"{label}: realistic closed loops of every method at the target ζ = {z:g} after a "
                                  f"{p['pluck_mm']:g} mm pluck.", fig))
    return figs


def _frequency_figures(study: Study, p: Mapping[str, Any], label: str, rig: Rig,
                       vals: Mapping[tuple[str, float], Any]) -> tuple[list[FigureOut], list[tuple[Any, ...]]]:
    """The frequency-domain figures (Bode at the response target, tip response, root locus) and margin rows."""
    gains = {(m, z): v["design"]["K"] for (m, z), v in vals.items() if v is not None}
    if not gains:
        return [], []
    s = slug(label)
    dm = _frequency.design_model(rig, int(p["modes"]))
    figs = []
    z = next((t for t in p["targets"] if math.isclose(t, p["response_target"])), p["targets"][0])
    at = {m: gains[(m, z)] for m in p["methods"] if (m, z) in gains}
    if study.wants_figure("bode") and at:
        figs.append(_frequency.bode_out(label, s, dm, at, z))
    if study.wants_figure("tip_response"):
        figs.append(_frequency.tip_response_out(label, s, rig, int(p["modes"])))
    if study.wants_figure("root_locus"):
        locus = _frequency.locus_out(label, s, dm, gains, p["methods"], p["targets"])
        figs += [locus] if locus is not None else []
    return figs, _frequency.margin_rows(label, dm, gains) if study.wants_table("margins") else []


def _ratio_range(p: Mapping[str, Any], vals: Mapping[tuple[str, float], Any], m: str, loop: str) -> tuple[float, float]:
    """Range over the targets of realised/designed ζ_1: the linear model against the target, a simulated loop
    against the linear model (what the design promises)."""
    r = [z_r / (z if loop == "linear" else v["linear_zeta1"]) for z in p["targets"]
         if (v := vals.get((m, z))) is not None and (z_r := _realised(v, loop)) is not None]
    return (min(r), max(r)) if r else (float("nan"), float("nan"))


def _range_text(lo: float, hi: float) -> str:
    return "– (no damping identified)" if not math.isfinite(lo) else f"{num(lo)}–{num(hi)}"


def _findings(label: str, p: Mapping[str, Any], vals: Mapping[tuple[str, float], Any]) -> list[Finding]:
    """Per method the realised/designed ζ_1 ranges, a claim: the linear first mode reaches its target (a stable
    design, ζ_1 of at least 0.8 of the target) and each simulated loop realises the linear design's ζ_1
    (:func:`~._common.loop_claim`)."""
    out = []
    for m in p["methods"]:
        parts = [f"{loop} {_range_text(*_ratio_range(p, vals, m, loop))}" for loop in LOOPS]
        top = vals.get((m, p["targets"][-1]))
        cost = ""
        if top is not None:
            q = metric(top["realistic"], "peak_joint_rad")
            cost = (f"; at ζ = {p['targets'][-1]:g} the joint swings {num(None if q is None else DEG * q, 'deg')} and "
                    f"the motor needs {num(metric(top['realistic'], 'peak_voltage_v'), 'V')} peak")
        claims = []
        for z in p["targets"]:
            if (v := vals.get((m, z))) is None:
                claims.append(run_verdict(None, f"{m}, ζ = {z:g}"))
                continue
            # the sweep is about the first mode: the linear ζ_1 against the target (a one-actuator IMSC of n modes
            # leaves the higher ones near their open-loop damping, which the method comparison reports)
            claims += [stability_verdict(v["design"], f"{m}, ζ = {z:g} design"),
                       realised_verdict(finite(v["linear_zeta1"]), z, f"{m}, ζ = {z:g}, linear ζ_1")]
            claims += [loop_claim(v[loop], v["linear_zeta1"], f"{m}, ζ = {z:g}, {loop} loop") for loop in LOOPS[1:]]
        out.append(finding(f"{label}, {m}: linear ζ_1/target {parts[0].split(' ', 1)[1]}; realised/linear ζ_1 "
                           + ", ".join(parts[1:]) + cost + ".", claims))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    vals = {(m, z): out.value(f"{label}/{m}/zeta={z:g}") for m in p["methods"] for z in p["targets"]}
    parts = []
    for m in p["methods"]:
        lo, hi = _ratio_range(p, vals, m, "realistic")
        parts.append(f"{m} {_range_text(lo, hi)}")
    order = plant_modes_of(v.get("realistic") for v in vals.values() if v)
    return (f"{label}, n = {p['modes']}, truth plant of {order} modes, ζ = {p['targets'][0]:g}–{p['targets'][-1]:g}: "
            "realistic-loop ζ_1 / linear design ζ_1 = " + ", ".join(parts))
