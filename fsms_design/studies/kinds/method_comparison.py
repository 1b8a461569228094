"""Study kind ``method-comparison``: IMSC, pole placement, LQR and LMI for n = 1..max_modes, on the truth plant.

Every method of :func:`fsms_design.design.tune` designs for the same damping target on the
design model with ``n`` assumed modes; the report shows the *realised* closed-loop poles on
that model (recomputed from ``K``, docs/model.rst item 5), margins and the joint motion per
millimetre of pluck.

Spillover is computed through the physical loop, not by padding ``K`` with zeros: each gain
row runs in the exact linear prediction of the whole sampled loop
(:func:`fsms_design.prediction.predict_loop`) on the default truth plant
(:func:`fsms_design.plant.truth_plant_modes`: ``P >= n + 3`` modes) with the rig's sensors
(potentiometer, tachometer, three gauges, accelerometer, anti-alias filters), each
estimator of :data:`~fsms_design.estimator.ESTIMATORS` (``static`` is the paper's
one-gauge, one-mode estimator, so only for ``n = 1``), the PID servo and the converters'
hold.  Each beam mode of the plant gets its damping ratio, modelled (``k <= n``) or not, and
the loop its verdict (``ok``, ``target-missed``, ``spillover-unstable``, ``unstable``).  The
reference for "spillover" is the same loop with ``K = 0`` (the servo holds the joint): an
unmodelled mode the law leaves less damped than that has lost damping to the law.

Time responses: for each design the least-damped plant mode over its estimators is
simulated in the realistic nonlinear loop (:func:`fsms_design.sim.simulate`, noise and
quantisation included), started from rest in that mode's locked shape at a small amplitude
(a peak gauge reading of a fraction of the converter's range, small enough that the joint
motion the law answers with stays in the linear range).  The same run from rest, with the same
noise sequence, is subtracted, so what is fitted is the loop's response to the initial state.
The modal coordinate ``η = φ_kᵀ M q_f`` of that response is demodulated at the mode's predicted
frequency; its envelope decays or grows as ``e^{σ t}``, and the log-linear fit, averaged over
``response_seeds`` noise seeds (with its standard error), is the realised rate, set beside the
predicted ``σ = −ζ ω``.  The converters' rounding is what the subtraction leaves: it drives a
lightly damped mode, so the agreement is judged against the seeds' scatter
(:data:`RATE_TOLERANCE`, :data:`SE_BOUND`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...checks import MODE_COUNT, POSITIVE, ZETA, Check
from ...config import Rig
from ...controller import law_from_design
from ...design import METHODS, DesignOptions, tune
from ...design.analysis import prepare
from ...estimator import ESTIMATORS
from ...model import FsmsModel
from ...plots import Panel, Trace, pole_chart, time_response_figure
from ...prediction import LoopPrediction, predict_loop
from ...status import Status, Verdict
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import (
    check_params,
    design_plain,
    design_verdict,
    distinct,
    finding,
    finite,
    num,
    panel_lines_figure,
    slug,
)
from ._mode_response import (
    DECAY_END,
    GROWTH_END,
    RATE_TOLERANCE,
    SE_BOUND,
    START_S,
    mode_response,
)

#: An unmodelled mode has "lost damping" to the law when its ζ falls by more than this fraction of the
#: servo-held value: smaller changes (the far modes move by 1e-3 relative or less) are below what the realistic
#: loop resolves (the rate scatter above); the table keeps the exact Δζ.
SPILL_LOSS = 0.01


def estimators_for(n: int, estimators: tuple[str, ...]) -> tuple[str, ...]:
    """The estimators that apply to ``n`` modes (``static`` is the one-mode, one-gauge estimator)."""
    return tuple(e for e in estimators if e != "static" or n == 1)


def prediction_plain(pred: LoopPrediction, reference: LoopPrediction, target: float) -> dict[str, Any]:
    """Per plant mode ζ and ω of a loop prediction, its servo-held (``K = 0``) reference ζ, the verdict."""
    v = pred.verdict(target)
    return {"plant_modes": pred.plant_modes, "mode": np.array([m.index for m in pred.modes]),
            "designed": np.array([m.designed for m in pred.modes]),
            "omega": np.array([m.frequency_rad_s for m in pred.modes]),
            "zeta": np.array([m.damping_ratio for m in pred.modes]),
            "zeta_held": np.array([m.damping_ratio for m in reference.modes]),
            "aliased": np.array([m.aliased for m in pred.modes]), "spectral_radius": pred.spectral_radius,
            "stable": pred.stable, "status": v.status.value, "reason": v.reason,
            "sample_time_s": pred.sample_time}


def spillover_kind(designed: bool, zeta: float, zeta_held: float) -> str:
    """``unstable`` / ``damping lost`` (more than :data:`SPILL_LOSS` of the servo-held ζ) / ``no`` for an
    unmodelled mode (``""`` for a modelled one)."""
    if designed:
        return ""
    if zeta <= 0.0:
        return "unstable"
    return "damping lost" if zeta < (1.0 - SPILL_LOSS) * zeta_held else "no"


def method_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One design (method, n): its loop on the truth plant per estimator, and the worst mode's response."""
    rig: Rig = params["rig"]
    n = int(params["n"])
    target = float(params["zeta"])
    model = FsmsModel(rig, n)
    design = tune(model, params["method"], target)
    held = predict_loop(model, np.zeros(2 * n + 2), estimator="kalman")  # K = 0: the estimator is not in the loop
    loops = {e: prediction_plain(predict_loop(model, design.K, estimator=e), held, target)
             for e in params["estimators"]}
    worst_e, worst_j = min(((e, int(np.argmin(v["zeta"]))) for e, v in loops.items()),
                           key=lambda ej: loops[ej[0]]["zeta"][ej[1]])
    seeds = tuple(int(x) for x in rng.integers(2**31, size=int(params["response_seeds"])))
    response = mode_response(model, law_from_design(design), worst_e, loops[worst_e],
                             int(loops[worst_e]["mode"][worst_j]), duration=float(params["response_s"]),
                             gauge_fraction=float(params["gauge_fraction"]), seeds=seeds)
    dm = prepare(model, 0.0, DesignOptions())
    return {"design": design_plain(design), "loops": loops, "response": response,
            "omega_open": np.array(dm.omega), "zeta_open": np.array(dm.zeta0)}


def _check(study: Study) -> dict[str, Any]:
    return check_params(study.params, {"max_modes": MODE_COUNT, "target_zeta": ZETA, "methods": distinct(METHODS),
                                       "estimators": distinct(ESTIMATORS), "response_s": POSITIVE,
                                       "response_seeds": Check(low=1, high=100, integer=True),
                                       "gauge_fraction": Check(low=0.0, high=0.5, low_open=True)})


@study_kind(
    "method-comparison",
    params={"max_modes": 3, "target_zeta": 0.05, "methods": list(METHODS), "estimators": list(ESTIMATORS),
            "response_s": 1.5, "gauge_fraction": 0.1, "response_seeds": 4},
    figures=("pole_map", "spillover", "responses"),
    tables=("designs", "modes", "loops", "spillover", "responses"),
)
def method_comparison(study: Study) -> Plan:
    """IMSC / place / LQR / LMI for n = 1..max_modes: realised poles, and each loop on the truth plant."""
    p = _check(study)
    cases = [Case(f"{label}/n={n}/{m}", method_case,
                  {"rig": rig, "n": n, "method": m, "zeta": p["target_zeta"],
                   "estimators": list(estimators_for(n, p["estimators"])), "response_s": p["response_s"],
                   "gauge_fraction": p["gauge_fraction"], "response_seeds": p["response_seeds"]})
             for label, rig in study.rigs for n in range(1, p["max_modes"] + 1) for m in p["methods"]]
    return Plan(tuple(cases), _assemble)


def _open_poles(omega: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    return omega * (-zeta + 1j * np.sqrt(1 - zeta**2))


def _rows(label: str, n: int, m: str, v: Mapping[str, Any]) -> tuple[list, list, tuple]:
    loop_rows, spill_rows = [], []
    for e, lp in v["loops"].items():
        unmod = ~lp["designed"]
        kinds = [spillover_kind(bool(d), float(z), float(h))
                 for d, z, h in zip(lp["designed"], lp["zeta"], lp["zeta_held"], strict=True)]
        loop_rows.append((label, n, m, e, lp["plant_modes"], 1e3 * lp["sample_time_s"], float(np.min(lp["zeta"])),
                          float(np.min(lp["zeta"][~unmod])), finite(np.min(lp["zeta"][unmod])) if unmod.any()
                          else None, sum(k in ("unstable", "damping lost") for k in kinds), lp["spectral_radius"],
                          lp["status"], lp["reason"]))
        for j in range(lp["mode"].size):
            z, h = float(lp["zeta"][j]), float(lp["zeta_held"][j])
            spill_rows.append((label, n, m, e, lp["plant_modes"], int(lp["mode"][j]),
                               "yes" if lp["designed"][j] else "no", "yes" if lp["aliased"][j] else "no",
                               float(lp["omega"][j]), h, z, z - h, kinds[j]))
    r = v["response"]
    rel = None if r["sigma_realised"] is None else r["sigma_realised"] / r["sigma_predicted"] - 1.0
    resp_row = (label, n, m, r["estimator"], r["plant_modes"], r["mode"], "yes" if r["designed"] else "no",
                r["omega"], r["zeta_predicted"], r["zeta_realised"], r["sigma_predicted"], r["sigma_realised"],
                r["sigma_se"], rel,
                r["seeds"], 1e3 * r["start_tip_m"], r["samples_fitted"], r["status"], r["reason"])
    return loop_rows, spill_rows, resp_row


def _design_rows(label: str, n: int, m: str, v: Mapping[str, Any], target: float) -> tuple[tuple, list]:
    """The ``designs`` row and the ``modes`` rows of one design."""
    d = v["design"]
    design_row = (label, n, m, target, d["achieved_min_damping"], float(d["frequencies_rad_s"][0]),
                  float(np.linalg.norm(d["K"])), finite(d["gain_margin"]), finite(d["phase_margin_deg"]),
                  finite(d["peak_accel_per_mm"]), finite(d["peak_angle_per_mm"]), d["design_time_s"],
                  "; ".join(d["warnings"]))
    mode_rows = [(label, n, m, k + 1, float(d["frequencies_rad_s"][k]), float(d["damping_ratios"][k]),
                  float(v["zeta_open"][k])) for k in range(n)]
    return design_row, mode_rows


def _case_data(v: Mapping[str, Any]) -> dict[str, Any]:
    """The numbers of one design kept in the study's data file."""
    d = v["design"]
    return {"K": d["K"], "damping_ratios": d["damping_ratios"], "frequencies_rad_s": d["frequencies_rad_s"],
            "loops": {e: {"zeta": lp["zeta"], "zeta_held": lp["zeta_held"], "omega": lp["omega"],
                          "designed": lp["designed"], "status": lp["status"], "plant_modes": lp["plant_modes"]}
                      for e, lp in v["loops"].items()},
            "response": {k: v["response"][k] for k in ("estimator", "mode", "sigma_predicted", "sigma_realised",
                                                       "sigma_se", "zeta_predicted", "zeta_realised", "status")}}


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows: dict[str, list] = {k: [] for k in ("designs", "modes", "loops", "spillover", "responses")}
    figures, findings, data = [], [], {}
    for label, _rig in study.rigs:
        responses = []
        for n in range(1, p["max_modes"] + 1):
            vals = {m: out.value(f"{label}/n={n}/{m}") for m in p["methods"]}
            vals = {m: v for m, v in vals.items() if v is not None}
            for m, v in vals.items():
                design_row, mode_rows = _design_rows(label, n, m, v, p["target_zeta"])
                loop_rows, spill_rows, resp_row = _rows(label, n, m, v)
                rows["designs"].append(design_row)
                rows["modes"] += mode_rows
                rows["loops"] += loop_rows
                rows["spillover"] += spill_rows
                rows["responses"].append(resp_row)
                responses.append((n, m, v["response"]))
                data[f"{label}/n={n}/{m}"] = _case_data(v)
            if vals:
                findings += _findings(label, n, p, vals)
                figures += _pole_and_spill_figures(study, p, label, n, vals)
        figures += _response_figures(study, label, responses)
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings),
                       tables=_tables(study, p, *(rows[k] for k in rows)), figures=tuple(figures), data=data)


def _tables(study: Study, p: Mapping[str, Any], design_rows: list, mode_rows: list, loop_rows: list,
            spill_rows: list, resp_rows: list) -> tuple[Table, ...]:
    tables = []
    if study.wants_table("designs"):
        tables.append(Table(
            "designs", "Each design: least realised flexible damping ratio, first closed-loop frequency, gain norm, "
            "margins at the plant input, peak joint acceleration and angle per mm of pluck (linear), design time",
            ("rig", "n", "method", "target ζ", "least ζ", "ω_1", "|K|", "gain margin", "phase margin",
             "peak ddq_r per mm", "peak q_r per mm", "design time", "warnings"),
            ("", "1", "", "1", "1", "rad/s", "mixed", "1", "deg", "rad/s^2/mm", "rad/mm", "s", ""),
            tuple(design_rows), note="|K| mixes units (rad/s^2 per state unit); it compares sizes only."))
    if study.wants_table("modes"):
        tables.append(Table("modes", "Realised damping ratio and natural frequency of every modelled mode on the "
                            "design model (ideal acceleration servo, full state)",
                            ("rig", "n", "method", "mode", "ω", "ζ", "open-loop ζ"),
                            ("", "1", "", "1", "rad/s", "1", "1"), tuple(mode_rows)))
    if study.wants_table("loops"):
        tables.append(Table(
            "loops", "Each design in the exact linear prediction of the sampled loop on the default truth plant "
            "(P plant modes, the rig's sensors, servo and sample time) per estimator: least damping ratio over the "
            "plant's beam modes, over the modelled and the unmodelled ones, how many unmodelled modes lose damping "
            "to the law (or go unstable), spectral radius of the one-period map, verdict",
            ("rig", "n", "method", "estimator", "plant modes", "Ts", "least plant ζ", "least modelled ζ",
             "least unmodelled ζ", "spillover modes", "spectral radius", "verdict", "reason"),
            ("", "1", "", "", "1", "ms", "1", "1", "1", "1", "1", "", ""), tuple(loop_rows),
            note="The static estimator is the paper's one-gauge estimator of one mode: it runs for n = 1 only."))
    if study.wants_table("spillover"):
        tables.append(Table(
            "spillover", "Every beam mode of the truth plant in each loop: frequency, damping ratio with the servo "
            "holding the joint (K = 0) and with the law, the change, and the spillover on unmodelled modes "
            f"(damping lost to the law, by more than {100 * SPILL_LOSS:g} % of the servo-held ζ, or unstable)",
            ("rig", "n", "method", "estimator", "plant modes", "mode", "modelled", "above Nyquist", "ω",
             "ζ servo-held", "ζ closed loop", "Δζ", "spillover"),
            ("", "1", "", "", "1", "1", "", "", "rad/s", "1", "1", "1", ""), tuple(spill_rows)))
    if study.wants_table("responses"):
        tables.append(Table(
            "responses", "The least-damped plant mode of each design (over its estimators) in the realistic "
            "nonlinear loop, started in that mode's shape: predicted and realised damping ratio and rate σ of its "
            f"demodulated envelope (log-linear fit from {START_S:g} s until it falls to {DECAY_END:g} or grows "
            f"{GROWTH_END:g}x, or a limit is met), mean over the noise seeds with its standard error; status ok "
            f"within {100 * RATE_TOLERANCE:g} % or {SE_BOUND:g} standard errors",
            ("rig", "n", "method", "estimator", "plant modes", "mode", "modelled", "ω", "ζ predicted", "ζ realised",
             "σ predicted", "σ realised", "σ standard error", "σ relative error", "seeds", "start tip deflection",
             "samples fitted", "status", "reason"),
            ("", "1", "", "", "1", "1", "", "rad/s", "1", "1", "1/s", "1/s", "1/s", "1", "1", "mm", "1", "", ""),
            tuple(resp_rows),
            note="σ > 0 grows. The sensor noise and the converters' steps are in the simulation, not in the "
                 "prediction; the same-noise run from rest is subtracted, and the rounding that remains drives a "
                 "lightly damped mode, so one run scatters (the standard error says by how much)."))
    return tuple(tables)


def _pole_and_spill_figures(study: Study, p: Mapping[str, Any], label: str, n: int,
                            vals: Mapping[str, Any]) -> list[FigureOut]:
    figures = []
    target = p["target_zeta"]
    first = next(iter(vals.values()))
    if study.wants_figure("pole_map"):
        poles = {"open loop (joint locked)": _open_poles(first["omega_open"][:n], first["zeta_open"][:n])}
        poles.update({m: v["design"]["eigenvalues"] for m, v in vals.items()})
        figures.append(FigureOut(
            "pole_map", f"pole_map_{slug(label)}_n{n}",
            f"{label}, n = {n}: realised closed-loop poles of each method on the design model "
            f"(target ζ = {target:g}; recomputed from K) with the open-loop beam poles: the damping ratio of each "
            "oscillatory pole against its natural frequency (log axis, so that every beam mode is readable; dashed: "
            "the target).",
            pole_chart(poles, target=target, title=f"{label}, n = {n}: closed-loop poles, target ζ = {target:g}")))
    if study.wants_figure("spillover"):
        ests = list(first["loops"])
        panels = []
        for e in ests:
            lp0 = first["loops"][e]
            ks = lp0["mode"].astype(float)
            curves = {"servo-held (K = 0)": (ks, lp0["zeta_held"])}
            curves.update({m: (ks, v["loops"][e]["zeta"]) for m, v in vals.items() if e in v["loops"]})
            curves[f"target ζ = {target:g}"] = (ks, np.full(ks.size, target))
            curves["ζ = 0 (below: unstable)"] = (ks, np.zeros(ks.size))
            panels.append((f"{e} estimator", curves))
        big = int(first["loops"][ests[0]]["plant_modes"])
        figures.append(FigureOut(
            "spillover", f"spillover_{slug(label)}_n{n}",
            f"{label}: gains designed with n = {n} modes in the sampled loop on the {big}-mode truth plant, one panel "
            f"per estimator. Damping ratio of each beam mode of the plant; modes 1..{n} are modelled, "
            f"{n + 1}..{big} are not; below ζ = 0 a mode is unstable.",
            panel_lines_figure(panels, xlabel="beam mode number k [1]", ylabel="damping ratio ζ_k [1]",
                               title=f"{label}: n = {n} designs on the {big}-mode truth plant")))
    return figures


def _response_figures(study: Study, label: str, responses: list[tuple[int, str, dict]]) -> list[FigureOut]:
    """One panel per spillover response (an unmodelled mode, or any mode predicted unstable), at most
    four, the least damped first; the worst response when there is none."""
    if not study.wants_figure("responses") or not responses:
        return []
    spill = [x for x in responses if not x[2]["designed"] or x[2]["zeta_predicted"] <= 0.0]
    shown = sorted(spill or responses, key=lambda x: x[2]["zeta_predicted"])[: 4 if spill else 1]
    panels = []
    for n, m, r in shown:
        t = np.asarray(r["t"])
        env = np.exp(r["sigma_predicted"] * t)
        realised = "" if r["zeta_realised"] is None else f", realised ζ = {r['zeta_realised']:.3g}"
        k = r["mode"]
        panels.append(Panel(f"η_{k} / η_{k}(0)", "1", [
            Trace(f"n = {n}, {m} ({r['estimator']}): plant mode {k} "
                  f"({'modelled' if r['designed'] else 'unmodelled'}){realised}", t, np.asarray(r["eta"]),
                  envelope=env, envelope_label=f"predicted e^(σt), ζ = {r['zeta_predicted']:.3g}")]))
    what = "spillover cases" if spill else "the least-damped case (no spillover found)"
    return [FigureOut(
        "responses", f"responses_{slug(label)}",
        f"{label}: time responses of {what} in the realistic nonlinear loop on the truth plant: the modal "
        "coordinate of the mode, started at rest in its shape (the same-noise run from rest subtracted), against "
        "the predicted envelope.",
        time_response_figure(panels, title=f"{label}: spillover in the realistic loop"))]


def _findings(label: str, n: int, p: Mapping[str, Any], vals: Mapping[str, Any]) -> list[Finding]:
    """One claim per method: its design's verdict (stable, target on the n design modes), each estimator's loop on
    the truth plant (``spillover-unstable`` when a plant mode is destabilised) and the realistic loop's rate of the
    least-damped mode against the prediction."""
    out = []
    for m, v in vals.items():
        d = v["design"]
        what = f"{label}, n = {n}, {m}"
        verdicts = [design_verdict(d, what)]
        loops = []
        for e, lp in v["loops"].items():
            unmod = lp["zeta"][~lp["designed"]]
            least = f" (unmodelled ζ ≥ {num(float(np.min(unmod)))})" if unmod.size else ""
            loops.append(f"{e} {lp['status']}{least}")
            verdicts.append(Verdict(Status(lp["status"]), f"{what}, {e} estimator on the truth plant: {lp['reason']}"))
        r = v["response"]
        spread = "" if r["sigma_se"] is None else f" ± {num(r['sigma_se'])}"
        verdicts.append(Verdict(Status(r["status"]), f"{what}, realistic loop: {r['reason']}"))
        text = (f"{what} (target ζ = {p['target_zeta']:g}): least ζ {num(d['achieved_min_damping'])} on the design "
                "model; on the truth plant " + ", ".join(loops) + f"; realistic loop, plant mode {r['mode']} "
                f"({r['estimator']}): σ {num(r['sigma_realised'], '1/s')}{spread} against "
                f"{num(r['sigma_predicted'], '1/s')} predicted ({r['status']}).")
        out.append(finding(text, verdicts))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    n = p["max_modes"]
    parts = []
    for m in p["methods"]:
        v = out.value(f"{label}/n={n}/{m}")
        if v is not None:
            worst = min(v["loops"].values(), key=lambda lp: float(np.min(lp["zeta"])))
            parts.append(f"{m} {num(v['design']['achieved_min_damping'])} (truth plant of {worst['plant_modes']} "
                         f"modes: least plant ζ {num(float(np.min(worst['zeta'])))}, {worst['status']})")
    return f"{label}, n = {n}, target ζ = {p['target_zeta']:g}: least realised ζ " + ", ".join(parts)

