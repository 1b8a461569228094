"""Study kind ``optimised-tuning``: classical gains against gains optimised over the sampled loop the rig runs.

For every controller sample time of ``sample_times_s`` and every damping target (the
absolute ``targets``, and ``low_multiples`` times the damping the loop gives with zero
vibration gain, ``ζ(K = 0)``: at slow sampling the capped servo alone damps the beam
heavily, so the absolute targets can lie below what the loop reaches) one case computes

- the optimised design (:func:`fsms_design.design.optimize.optimize`: default truth plant,
  ``estimator``) and the classical design it started from (the best of ``imsc``, ``place``,
  ``lqr`` in the loop), each with its loop prediction (*predicted* ζ,
  :func:`fsms_design.prediction.predict_loop`) and the damping fitted to the tip decay of the
  realistic nonlinear simulation after a pluck (*realised* ζ,
  :func:`fsms_design.design.loop_check.realised_damping`), and between them the same fit applied
  to the linear loop's own response to the pluck (:func:`linear_fit_zeta`): where one pole
  pair carries the first mode the three agree; where a beam mode and a servo pair share the
  beam (the paper's 32 ms) the fits see their mixture and the named mode's damping is not what
  the tip decay shows;
- the *matched* classical design: the start's method with its design target searched (grid,
  then Brent's method) until its loop prediction is the target, so that the efforts are
  compared at the same damping on the loop;
- the effort of each: the peak joint acceleration per millimetre of tip deflection of the
  sampled loop released from a static pluck (:func:`~fsms_design.design.loop_family.map_peak_accel`)
  and the peak motor voltage per millimetre of pluck in the simulation.

A target outside the loop's reachable range is a row with the optimiser's error (the range,
with numbers) beside what the classical ``classical_method`` design does on the loop.  For each
sample time of ``robust_sample_times_s`` the robust design at ``robust_target`` (worst case over
``scenarios`` scenario plants of the robustness study's uncertainty) and the nominal
optimised design are evaluated on ``validation`` fresh samples (the distribution figure).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.optimize as so

from ...checks import SAMPLE_TIME, ZETA, Check, Choice, Items
from ...config import Rig
from ...design import METHODS, tune
from ...design.loop_check import linear_fit_damping, realised_damping
from ...design.loop_family import loop_parts, map_peak_accel
from ...design.optimize import TIP_TOL, UNMODELLED_SHARE, optimize
from ...design.optimized import MAX_SCENARIOS, MAX_VALIDATION, OptimizedDesign, RobustSpec
from ...errors import DesignError, InputError
from ...estimator import ESTIMATORS
from ...model import FsmsModel
from ...plots import distribution_figure
from ...prediction import LoopPrediction, predict_loop
from ...status import Status, Verdict, worst
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import check_params, finite, panel_lines_figure, slug

#: The issue's bounds on the realised damping: within 10 % of the target and 3 % of the prediction.
TARGET_BAND = 0.10
PREDICTION_BAND = 0.03
#: The optimiser meets its damping constraint to this share (:data:`fsms_design.design.optimize.TARGET_TOL`).
PREDICTED_BAND = 2.0e-3
#: Design targets searched for the matched classical design (geometric grid, then Brent).
MATCH_GRID = tuple(float(z) for z in np.geomspace(0.005, 0.8, 13))
#: A matched design's loop damping must be this close to the target (relative; Brent ends ~1e-7 from the root).
MATCH_TOL = 1.0e-4


# --------------------------------------------------------------------------- cases
def linear_fit_zeta(model: FsmsModel, gain: Any, pred: LoopPrediction, duration_s: float,
                    est: str) -> float | None:
    """:func:`~fsms_design.design.loop_check.linear_fit_damping` of ``gain``'s loop over the simulation's duration."""
    plant = FsmsModel(model.rig, pred.plant_modes)
    parts = loop_parts(model, plant, np.asarray(gain, float), sample_time=pred.sample_time, estimator=est)
    return linear_fit_damping(parts, plant, duration_s)


def _plain(method: str, pred: LoopPrediction, realised: Mapping[str, Any], loop_accel: float,
           design_accel: float, linear_fit: float | None = None) -> dict[str, Any]:
    """One design on the loop: predicted and realised damping, effort."""
    return {"method": method, "predicted_zeta": float(pred.design_zeta), "stable": bool(pred.stable),
            "linear_fit_zeta": linear_fit,
            "realised_zeta": realised["zeta"], "realised_status": realised["status"],
            "realised_reason": realised["reason"], "realised_mode": int(realised["predicted_mode"]),
            "mode_zeta": [float(m.damping_ratio) for m in pred.modes], "design_modes": int(pred.design_modes),
            "loop_peak_accel_per_mm": finite(loop_accel), "design_peak_accel_per_mm": finite(design_accel),
            "peak_voltage_per_mm": realised.get("peak_voltage_per_mm"),
            "peak_joint_swing_rad": realised.get("peak_joint_swing_rad")}


def _on_loop(model: FsmsModel, method: str, zeta: float, ts: float, est: str) -> tuple[Any, LoopPrediction]:
    d = tune(model, method, zeta)
    return d, predict_loop(model, np.asarray(d.K), sample_time=ts, estimator=est)


def _classical(model: FsmsModel, method: str, zeta: float, ts: float, est: str, seed: int,
               design_target: float | None = None) -> dict[str, Any]:
    """``method`` designed for ``design_target`` (default ``zeta``) on the loop, simulated."""
    d, pred = _on_loop(model, method, zeta if design_target is None else design_target, ts, est)
    real = realised_damping(model, np.asarray(d.K), pred, estimator=est, seed=seed)
    accel = map_peak_accel(pred.matrix.A, FsmsModel(model.rig, pred.plant_modes))
    fit = linear_fit_zeta(model, d.K, pred, real["duration_s"], est)
    return {**_plain(method, pred, real, accel, d.peak_accel_per_mm, fit), "design_target": float(d.zeta_target)}


def matched_classical(model: FsmsModel, method: str, zeta: float, ts: float, est: str, seed: int) -> dict[str, Any]:
    """``method`` with the design target whose loop prediction is ``zeta`` (grid :data:`MATCH_GRID`, then Brent)."""
    def gap(zd: float) -> float:
        try:
            _, pred = _on_loop(model, method, zd, ts, est)
        except DesignError:
            return float("nan")
        if not pred.stable or not any(m.designed for m in pred.modes):  # no beam mode left to name (overdamped)
            return float("nan")
        return float(pred.design_zeta) - zeta

    vals = [gap(z) for z in MATCH_GRID]
    for i in range(len(MATCH_GRID) - 1):
        if np.isfinite(vals[i]) and np.isfinite(vals[i + 1]) and vals[i] * vals[i + 1] <= 0.0:
            zd = float(so.brentq(gap, MATCH_GRID[i], MATCH_GRID[i + 1], xtol=1e-7, rtol=1e-10))
            if abs(gap(zd)) <= MATCH_TOL * zeta:
                return {"found": True, **_classical(model, method, zeta, ts, est, seed, design_target=zd)}
            # a jump across the target (the beam mode's name passes to another pair), no root
            return {"found": False, "method": method,
                    "reason": f"the loop's least design-mode damping of {method} jumps across {zeta:.4g} at its "
                              f"ζ setting {zd:.4g} (from {gap(MATCH_GRID[i]) + zeta:.4g} to "
                              f"{gap(MATCH_GRID[i + 1]) + zeta:.4g} over [{MATCH_GRID[i]:.3g}, {MATCH_GRID[i + 1]:.3g}]"
                              "): no design puts it on the target"}
    fin = [v + zeta for v in vals if np.isfinite(v)]
    span = f"{min(fin):.4g} to {max(fin):.4g}" if fin else "no stable loop"
    return {"found": False, "method": method,
            "reason": f"no {method} design target in [{MATCH_GRID[0]:g}, {MATCH_GRID[-1]:g}] puts the loop's "
                      f"least design-mode damping at {zeta:.4g} (loop damping {span})"}


def _optimised_plain(model: FsmsModel, res: OptimizedDesign) -> dict[str, Any]:
    info, real = res.design.info, res.realised or {}
    out = _plain("optimize", res.predicted, real, info["loop_peak_accel_per_mm"], res.design.peak_accel_per_mm,
                 linear_fit_zeta(model, res.design.K, res.predicted, real["duration_s"], res.design.info["estimator"]))
    # the optimiser's prediction: the named design mode's damping, or where several pairs share the beam the tip fit
    out.update({"predicted_zeta": res.predicted_zeta, "prediction_basis": info.get("prediction_basis", "design mode"),
                "design_mode_zeta": float(res.predicted.design_zeta)})
    out.update({"iterations": len(res.history), "elapsed_s": res.elapsed_s, "effort_rel": info["effort_rel"],
                "warnings": list(info.get("warnings", [])), "objective": [h["objective"] for h in res.history],
                "peak_stage_kept": any(h.get("stage") == "peak" for h in res.history),
                "K": np.asarray(res.design.K)})
    return out


def design_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One sample time and target: optimised, its classical start and the matched classical design, on the loop."""
    rig: Rig = params["rig"]
    model = FsmsModel(rig, int(params["n"]))
    ts, est = float(params["sample_time_s"]), str(params["estimator"])
    seed = int(rng.integers(2**31))
    zero = predict_loop(model, np.zeros(2 * model.n + 2), sample_time=ts, estimator=est)
    low = float(zero.design_zeta)
    mult = params["multiple"]
    target = float(params["target"]) if mult is None else float(mult) * low
    out: dict[str, Any] = {"target": target, "multiple": mult, "zero_gain_zeta": low, "sample_time_s": ts,
                           "zero_gain_mode_zeta": [float(m.damping_ratio) for m in zero.modes]}
    try:
        res = optimize(model, target, sample_time=ts, estimator=est, realistic=True, seed=seed)
    except InputError as exc:
        out.update(reachable=False, reason=str(exc),
                   classical=_classical(model, params["classical_method"], target, ts, est, seed))
        return out
    sr = res.start_realised or {}
    start = _plain(res.start.method, res.start_predicted, sr, res.start.info["loop_peak_accel_per_mm"],
                   res.start.peak_accel_per_mm,
                   linear_fit_zeta(model, res.start.K, res.start_predicted, sr["duration_s"], est))
    out.update(reachable=True, optimised=_optimised_plain(model, res), start=start,
               matched=matched_classical(model, res.start.method, target, ts, est, seed))
    return out


def robust_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """The robust design and the nominal optimised one on a fresh validation set."""
    model = FsmsModel(params["rig"], int(params["n"]))
    spec = RobustSpec(scenarios=int(params["scenarios"]), validation=int(params["validation"]),
                      seed=int(rng.integers(2**31)))
    res = optimize(model, float(params["target"]), sample_time=float(params["sample_time_s"]),
                   estimator=str(params["estimator"]), robust=spec)
    rb = res.robust or {}
    return {"target": float(params["target"]), "sample_time_s": float(params["sample_time_s"]), "met": rb["met"],
            "scenarios": rb["scenarios"], "validation_samples": rb["validation_samples"], "keys": rb["keys"],
            "training_worst": rb["training_worst"],
            "training_worst_nominal_design": rb["training_worst_nominal_design"],
            "validation": rb["validation"], "predicted_zeta": res.predicted_zeta, "elapsed_s": res.elapsed_s}


# --------------------------------------------------------------------------- plan
def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {
        "modes": Check(low=1, high=3, integer=True), "estimator": Choice(ESTIMATORS),
        "sample_times_s": Items(SAMPLE_TIME, distinct=True), "targets": Items(ZETA, low=0, distinct=True),
        "low_multiples": Items(Check(low=1.0, high=10.0, low_open=True), low=0, distinct=True),
        "classical_method": Choice(METHODS), "robust_target": ZETA,
        "robust_sample_times_s": Items(SAMPLE_TIME, low=0, distinct=True),
        "scenarios": Check(low=1, high=MAX_SCENARIOS, integer=True),
        "validation": Check(low=200, high=MAX_VALIDATION, integer=True)})
    for key in ("sample_times_s", "targets", "low_multiples", "robust_sample_times_s"):
        p[key] = tuple(sorted(p[key]))
    return p


def _key(label: str, ts: float, target: float | None, mult: float | None) -> str:
    what = f"zeta={target:g}" if mult is None else f"zeta={mult:g}x_zero_gain"
    return f"{label}/Ts={1e3 * ts:g}ms/{what}"


@study_kind(
    "optimised-tuning",
    params={"modes": 1, "estimator": "kalman", "sample_times_s": [0.001, 0.01, 0.032],
            "targets": [0.02, 0.05, 0.1, 0.2], "low_multiples": [1.25, 1.5, 2.0], "classical_method": "imsc",
            "robust_target": 0.05, "robust_sample_times_s": [0.01], "scenarios": 50, "validation": 500},
    figures=("damping", "effort", "robust"),
    tables=("designs", "robust"),
)
def optimised_tuning(study: Study) -> Plan:
    """Classical vs optimised gains on the sampled loop: predicted and realised damping, effort, robustness."""
    p = _check(study)
    common = {"n": p["modes"], "estimator": p["estimator"], "classical_method": p["classical_method"]}
    cases = []
    for label, rig in study.rigs:
        for ts in p["sample_times_s"]:
            grid = [(z, None) for z in p["targets"]] + [(None, m) for m in p["low_multiples"]]
            cases += [Case(_key(label, ts, z, m), design_case,
                           {"rig": rig, **common, "sample_time_s": ts, "target": z, "multiple": m}) for z, m in grid]
        cases += [Case(f"{label}/robust/Ts={1e3 * ts:g}ms", robust_case,
                       {"rig": rig, **common, "sample_time_s": ts, "target": p["robust_target"],
                        "scenarios": p["scenarios"], "validation": p["validation"]})
                  for ts in p["robust_sample_times_s"]]
    return Plan(tuple(cases), _assemble)


# --------------------------------------------------------------------------- assembly
def _rel(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or not b else float(a) / float(b) - 1.0


def _design_row(label: str, v: Mapping[str, Any], role: str, d: Mapping[str, Any]) -> tuple:
    basis = "absolute" if v["multiple"] is None else f"{v['multiple']:g} × ζ(K = 0)"
    if not d.get("found", True):
        return (label, 1e3 * v["sample_time_s"], v["target"], basis, v["zero_gain_zeta"], role, d["method"], None,
                None, None, None, None, None, None, None, None, None, d["reason"])
    note = "; ".join(d.get("warnings", [])) or (d["realised_reason"] or "")
    return (label, 1e3 * v["sample_time_s"], v["target"], basis, v["zero_gain_zeta"], role, d["method"],
            d.get("design_target"), d["predicted_zeta"], d["linear_fit_zeta"], d["realised_zeta"],
            _rel(d["realised_zeta"], v["target"]),
            _rel(d["realised_zeta"], d["predicted_zeta"]), d["realised_status"], d["loop_peak_accel_per_mm"],
            d["design_peak_accel_per_mm"], d["peak_voltage_per_mm"], note)


def _rows(label: str, v: Mapping[str, Any]) -> list[tuple]:
    if not v["reachable"]:
        return [(*_design_row(label, v, "classical (no optimised design)", v["classical"])[:-1], v["reason"])]
    return [_design_row(label, v, role, v[key]) for role, key in
            (("optimised", "optimised"), ("classical start", "start"), ("classical, matched on the loop", "matched"))]


DESIGN_COLUMNS = ("rig", "Ts", "target", "target basis", "ζ(K = 0)", "design", "method", "design target",
                  "ζ predicted", "ζ fitted, linear loop", "ζ realised", "realised vs target", "realised vs predicted",
                  "fit status",
                  "peak accel per mm, loop", "peak accel per mm, design model", "peak voltage per mm", "note")
DESIGN_UNITS = ("", "ms", "1", "", "1", "", "", "1", "1", "1", "1", "1", "1", "", "rad/s²/mm", "rad/s²/mm", "V/mm", "")


def _robust_rows(label: str, v: Mapping[str, Any]) -> list[tuple]:
    rows = []
    for lab, key, train in (("nominal optimised", "nominal", v["training_worst_nominal_design"]),
                            ("robust", "robust", v["training_worst"])):
        s = v["validation"][key]
        rows.append((label, 1e3 * v["sample_time_s"], v["target"], lab, v["scenarios"], v["validation_samples"],
                     train, s["min"], s["p05"], s["median"], s["max"], s["stable_share"]))
    return rows


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows, rrows, figures, findings = [], [], [], []
    data: dict[str, Any] = {}
    for label, _rig in study.rigs:
        per_ts: dict[float, list[Mapping[str, Any]]] = {}
        for ts in p["sample_times_s"]:
            grid = [(z, None) for z in p["targets"]] + [(None, m) for m in p["low_multiples"]]
            vals = [v for z, m in grid if (v := out.value(_key(label, ts, z, m))) is not None]
            per_ts[ts] = sorted(vals, key=lambda v: v["target"])
            for v in per_ts[ts]:
                rows += _rows(label, v)
                data[_key(label, ts, v["target"], v["multiple"])] = _data_entry(v)
            findings += _findings(label, ts, per_ts[ts])
        robust = [(ts, v) for ts in p["robust_sample_times_s"] if (v := out.value(f"{label}/robust/Ts={1e3 * ts:g}ms"))]
        for ts, v in robust:
            rrows += _robust_rows(label, v)
            data[f"{label}/robust/Ts={1e3 * ts:g}ms"] = v
            findings.append(_robust_finding(label, v))
        figures += _figures(study, label, per_ts, robust)
    tables = []
    if study.wants_table("designs"):
        tables.append(Table(
            "designs", "Each target and sample time: the optimised design, the classical design it started from, and "
            "the classical method retuned until its loop prediction is the target; predicted (loop prediction: the "
            "damping of the pole pair named the first beam mode), fitted to the tip decay of the linear loop's own "
            "response to the pluck (the same fit as the simulation's: where several pairs share the beam the fit sees "
            "their mixture), and realised (fitted to the tip decay of the realistic nonlinear simulation after a "
            "20 mm pluck) damping of the least damped design mode; the effort as peak joint acceleration per mm of "
            "tip deflection in the sampled loop and in the design model, and peak motor voltage per mm of pluck in "
            "the simulation",
            DESIGN_COLUMNS, DESIGN_UNITS, tuple(rows)))
    if study.wants_table("robust") and rrows:
        tables.append(Table(
            "robust", "Robust design (worst case over the training scenarios raised to the target) against the "
            "nominal optimised design: the worst case over the training scenarios and the least design-mode damping "
            "on a fresh validation set of samples of the robustness study's uncertainty (an unstable loop counts "
            "as minus its damping ratio)",
            ("rig", "Ts", "target", "design", "scenarios", "validation samples", "training worst", "validation min",
             "validation P5", "validation median", "validation max", "stable share"),
            ("", "ms", "1", "", "1", "1", "1", "1", "1", "1", "1", "1"), tuple(rrows)))
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings), tables=tuple(tables),
                       figures=tuple(figures), data=data)


def _data_entry(v: Mapping[str, Any]) -> dict[str, Any]:
    keep = {k: v[k] for k in ("target", "multiple", "zero_gain_zeta", "sample_time_s", "reachable")}
    keep["zero_gain_mode_zeta"] = v.get("zero_gain_mode_zeta")
    if not v["reachable"]:
        return {**keep, "reason": v["reason"], "classical": v["classical"]}
    return {**keep, "optimised": v["optimised"], "start": v["start"], "matched": v["matched"]}


def claim(target: float, opt: Mapping[str, Any]) -> Verdict:
    """The issue's claim on one optimised design: predicted = target, realised within 10 % / 3 %.

    Predicted = target to the optimiser's acceptance: :data:`PREDICTED_BAND` for the named
    design mode's damping, :data:`~fsms_design.design.optimize.TIP_TOL` for the tip-decay fit
    (the prediction where several pole pairs share the beam).
    """
    z, zp = opt["realised_zeta"], opt["predicted_zeta"]
    if z is None:
        return Verdict(Status(opt["realised_status"]) if opt["realised_status"] != "ok" else Status.NO_DECAY,
                       f"no damping fitted at target {target:.4g}: {opt['realised_reason']}")
    miss = []
    band = TIP_TOL if opt.get("prediction_basis") == "tip decay" else PREDICTED_BAND
    if not math.isfinite(zp) or abs(zp / target - 1.0) > band:
        miss.append(f"predicted {zp:.4g} is not the target {target:.4g}")
    if abs(z / target - 1.0) > TARGET_BAND:
        miss.append(f"realised {z:.4g} is {100 * (z / target - 1):+.1f} % off the target {target:.4g}")
    if abs(z / zp - 1.0) > PREDICTION_BAND:
        miss.append(f"realised {z:.4g} is {100 * (z / zp - 1):+.1f} % off the prediction {zp:.4g}"
                    + _nonlinear_note(opt))
    return Verdict(Status.TARGET_MISSED, "; ".join(miss)) if miss else Verdict(Status.OK, "")


def _nonlinear_note(opt: Mapping[str, Any]) -> str:
    """Where the linear loop's tip fit is the prediction (1 %), the miss is the nonlinear loop's: the joint's swing."""
    fit, zp, swing = opt.get("linear_fit_zeta"), opt["predicted_zeta"], opt.get("peak_joint_swing_rad")
    if fit is None or swing is None or abs(fit / zp - 1.0) > 0.01:
        return ""
    return (f" (the linear loop's tip fit is {fit:.4g}: the gap is the nonlinear loop's; the 20 mm pluck swings the "
            f"joint by {swing:.3g} rad, where the coupling is cos q_r = {np.cos(swing):.3g} of its value at rest)")


def _findings(label: str, ts: float, vals: Sequence[Mapping[str, Any]]) -> list[Finding]:
    out = []
    ok = [v for v in vals if v["reachable"]]
    if ok:
        parts, verdicts = [], []
        for v in ok:
            o, s = v["optimised"], v["start"]
            verdicts.append(claim(v["target"], o))
            zr = "–" if o["realised_zeta"] is None else f"{o['realised_zeta']:.4g}"
            sr = "–" if s["realised_zeta"] is None else f"{s['realised_zeta']:.4g}"
            parts.append(f"ζ = {v['target']:.4g}: optimised predicted {o['predicted_zeta']:.4g} / realised {zr} "
                         f"(classical {s['method']}: predicted {s['predicted_zeta']:.4g} / realised {sr})")
        w = worst(verdicts)
        out.append(Finding(f"{label}, Ts = {1e3 * ts:g} ms: " + "; ".join(parts) + f". Claim: realised within "
                           f"{100 * TARGET_BAND:g} % of the target and {100 * PREDICTION_BAND:g} % of the prediction.",
                           w.status, w.reason))
        out.append(_effort_finding(label, ts, ok))
    for v in vals:
        if not v["reachable"]:
            c = v["classical"]
            cr = "–" if c["realised_zeta"] is None else f"{c['realised_zeta']:.4g}"
            out.append(Finding(f"{label}, Ts = {1e3 * ts:g} ms, ζ = {v['target']:.4g}: no optimised design "
                               f"({v['reason']}); the classical {c['method']} design gives predicted "
                               f"{c['predicted_zeta']:.4g} / realised {cr} on the loop."))
    return out


def _effort_finding(label: str, ts: float, vals: Sequence[Mapping[str, Any]]) -> Finding:
    parts, more = [], []
    for v in vals:
        o, m = v["optimised"], v["matched"]
        if not m.get("found") or o["loop_peak_accel_per_mm"] is None or m["loop_peak_accel_per_mm"] is None:
            parts.append(f"ζ = {v['target']:.4g}: optimised {o['loop_peak_accel_per_mm'] or float('nan'):.4g}, "
                         f"matched classical – ({m.get('reason', 'effort not computed')})")
            continue
        ratio = o["loop_peak_accel_per_mm"] / m["loop_peak_accel_per_mm"]
        parts.append(f"ζ = {v['target']:.4g}: optimised {o['loop_peak_accel_per_mm']:.4g} vs matched "
                     f"{m['method']} {m['loop_peak_accel_per_mm']:.4g} ({100 * (ratio - 1):+.1f} %)")
        if ratio > 1.0 + 1e-3:
            more.append(f"ζ = {v['target']:.4g} ({100 * (ratio - 1):+.1f} %: {_why_more(v)})")
    reason = ""
    if more:
        reason = "more peak acceleration than the matched classical design at " + "; ".join(more)
    return Finding(f"{label}, Ts = {1e3 * ts:g} ms, effort (peak joint acceleration per mm of tip deflection in the "
                   "sampled loop, rad/s²/mm; matched: the classical method retuned to the same loop damping): "
                   + "; ".join(parts) + ".", Status.WARNING if more else Status.OK, reason)


def _why_more(v: Mapping[str, Any]) -> str:
    """Why the optimised design needs more peak acceleration than the matched classical one, in numbers."""
    o, m, zero = v["optimised"], v["matched"], v.get("zero_gain_mode_zeta") or []
    lost = [(k + 1, z / z0) for k, (z, z0) in enumerate(zip(m.get("mode_zeta", []), zero, strict=False))
            if k >= m.get("design_modes", len(zero)) and z0 > 0 and z / z0 < UNMODELLED_SHARE]
    if lost:
        k, share = min(lost, key=lambda x: x[1])
        return (f"the matched design is outside the optimiser's constraints: its unmodelled mode {k} keeps "
                f"{100 * share:.1f} % of its damping without the law, the optimiser keeps at least "
                f"{100 * UNMODELLED_SHARE:g} %")
    if o.get("prediction_basis") == "tip decay" and m["realised_zeta"] is not None and o["realised_zeta"] is not None:
        return (f"not the same realised damping: the matched design is matched on the named mode and realises "
                f"{m['realised_zeta']:.4g}, the optimised one {o['realised_zeta']:.4g} (several pairs share the beam)")
    if o.get("prediction_basis") == "tip decay":
        return "the tip-decay search set the design (the peak stage is not run for it)"
    if o.get("peak_stage_kept"):
        return ("the peak stage lowered the least-‖K T‖ answer's peak, not to the matched design's (a local optimum "
                "under the constraints, the tip on the named mode and the joint's swing within the classical start's)")
    return ("the peak stage found no lower peak with the tip on the named mode (1 %) and the joint's swing within "
            "the classical start's; the least-‖K T‖ answer stands")


def _robust_finding(label: str, v: Mapping[str, Any]) -> Finding:
    nom, rob = v["validation"]["nominal"], v["validation"]["robust"]
    text = (f"{label}, Ts = {1e3 * v['sample_time_s']:g} ms, robust design at ζ = {v['target']:g} over "
            f"{v['scenarios']} scenarios: worst case {v['training_worst']:.4g} (nominal optimised design "
            f"{v['training_worst_nominal_design']:.4g}); on {v['validation_samples']} fresh samples the minimum is "
            f"{rob['min']:.4g} against the nominal design's {nom['min']:.4g} (P5 {rob['p05']:.4g} vs "
            f"{nom['p05']:.4g}).")
    if rob["min"] >= nom["min"]:
        return Finding(text, Status.OK)
    return Finding(text, Status.WARNING, f"the robust design's validation minimum {rob['min']:.4g} is below the "
                                         f"nominal design's {nom['min']:.4g} (too few training scenarios)")


def _figures(study: Study, label: str, per_ts: Mapping[float, Sequence[Mapping[str, Any]]],
             robust: Sequence[tuple[float, Mapping[str, Any]]]) -> list[FigureOut]:
    figs = []
    s = slug(label)

    def at_targets(vals: Sequence[Mapping[str, Any]], key: str, name: str) -> tuple[np.ndarray, ...]:
        pts = [(v["target"], v[key][name]) for v in vals if v["reachable"] and v[key].get(name) is not None]
        return np.array([a for a, _ in pts]), np.array([b for _, b in pts])

    panels_z, panels_e = [], []
    for ts, vals in per_ts.items():
        if not any(v["reachable"] for v in vals):
            continue
        name = f"Ts = {1e3 * ts:g} ms"
        panels_z.append((name, {"optimised, realised": at_targets(vals, "optimised", "realised_zeta"),
                                "optimised, predicted": at_targets(vals, "optimised", "predicted_zeta"),
                                "classical start, realised": at_targets(vals, "start", "realised_zeta"),
                                "classical start, predicted": at_targets(vals, "start", "predicted_zeta")},
                         "damping ratio ζ [1]"))
        panels_e.append((name, {"optimised, loop": at_targets(vals, "optimised", "loop_peak_accel_per_mm"),
                                "classical start, loop": at_targets(vals, "start", "loop_peak_accel_per_mm"),
                                "classical matched, loop": at_targets(vals, "matched", "loop_peak_accel_per_mm")},
                         "peak joint acceleration per mm [rad/s²/mm]"))
    if study.wants_figure("damping") and panels_z:
        figs.append(FigureOut(
            "damping", f"damping_{s}",
            f"{label}: least design-mode damping against the target, per sample time: the optimised design's loop "
            "prediction and its realisation in the nonlinear simulation (fit to the tip decay), beside the classical "
            "design it started from; dashed grey: realised = target.",
            panel_lines_figure(panels_z, xlabel="target ζ [1]", identity=True, logx=True, logy=True, sharey=False,
                               title=f"{label}: predicted and realised damping")))
    if study.wants_figure("effort") and panels_e:
        figs.append(FigureOut(
            "effort", f"effort_{s}",
            f"{label}: peak joint acceleration per mm of tip deflection of the sampled loop after a static pluck, "
            "against the target: optimised, the classical start, and the classical method retuned until its loop "
            "prediction is the target (matched).",
            panel_lines_figure(panels_e, xlabel="target ζ [1]", logx=True, logy=True, sharey=False,
                               title=f"{label}: effort")))
    if study.wants_figure("robust"):
        for ts, v in robust:
            val = v["validation"]
            figs.append(FigureOut(
                "robust", f"robust_{s}_Ts{1e3 * ts:g}ms",
                f"{label}, Ts = {1e3 * ts:g} ms: least design-mode damping of the loop prediction on "
                f"{v['validation_samples']} fresh samples of the uncertainty ({', '.join(v['keys'])}), the robust "
                f"design ({v['scenarios']} training scenarios) against the nominal optimised design.",
                distribution_figure({"nominal optimised": val["nominal"]["values"],
                                     "robust": val["robust"]["values"]},
                                    xlabel="least design-mode damping ζ [1]", reference=v["target"],
                                    title=f"{label}: validation set, Ts = {1e3 * ts:g} ms")))
    return figs


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    vals = [v for ts in p["sample_times_s"] for z, m in
            [(z, None) for z in p["targets"]] + [(None, m) for m in p["low_multiples"]]
            if (v := out.value(_key(label, ts, z, m))) is not None and v["reachable"]]
    met = sum(claim(v["target"], v["optimised"]).ok for v in vals)
    cls = sum(v["start"]["realised_zeta"] is not None and abs(v["start"]["realised_zeta"] / v["target"] - 1.0)
              <= TARGET_BAND for v in vals)
    text = (f"{label}, {p['estimator']}: optimised designs realise their target (±{100 * TARGET_BAND:g} %, "
            f"±{100 * PREDICTION_BAND:g} % of the prediction) in {met} of {len(vals)} reachable cases; the "
            f"classical start is within ±{100 * TARGET_BAND:g} % in {cls}")
    rob = [v for ts in p["robust_sample_times_s"] if (v := out.value(f"{label}/robust/Ts={1e3 * ts:g}ms"))]
    if rob:
        v = rob[0]
        text += (f"; robust validation minimum {v['validation']['robust']['min']:.4g} vs nominal "
                 f"{v['validation']['nominal']['min']:.4g} at Ts = {1e3 * v['sample_time_s']:g} ms")
    return text
