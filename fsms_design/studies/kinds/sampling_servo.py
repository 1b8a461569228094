"""Study kind ``sampling-servo``: controller sample time (1 ms vs the paper's 32 ms), servo bandwidth, estimator.

The design is continuous (the design model); the realistic loop samples it.  Three
experiments on the same pluck, each in the realistic loop:

- **sampling × estimator**: every sample time of ``sample_times_s`` with every estimator
  (``static``: the paper's one strain gauge as ``q_f1``; ``least-squares``: the three gauges;
  ``kalman``: all channels), closed loop, plus the open loop at each sample time.  The PID
  servo's bandwidth is capped at ``servo.max_bandwidth_sampling / Ts`` (9.4 rad/s at 32 ms,
  below the first beam mode of the default rig);
- **servo bandwidth**: every bandwidth of ``servo_bandwidths`` at ``servo_sample_time_s``,
  open and closed loop, with the Kalman filter;

each with the realised first-mode damping identified from the tip decay, beside the exact
linear prediction of the sampled loop on the truth plant (:func:`fsms_design.prediction.predict`:
the same spec, its converters, filters, estimator and hold) and the prediction of the
continuous servo-loop model (:func:`fsms_design.robustness.servo_loop_matrix`:
motor and PID in continuous time, ideal estimate), the estimation error of ``q_f1`` and the
motor voltage.

The ``z_plane`` figures map, per sample time, every eigenvalue ``z`` of the exact one-period
map ``M`` of the closed loop (:func:`fsms_design.prediction.z_plane_points`: the design's
beam modes, the unmodelled ones, the other poles) in the unit circle on the z-plane grid
(spirals of constant ζ and curves of constant ``ω_n T_s`` of ``z = exp(s T_s)``), with a zoom on
``z = 1`` where the design's modes crowd at a short sample time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...checks import POSITIVE, SAMPLE_TIME, ZETA, Check, Choice, Items
from ...config import Rig
from ...controller import design_servo, law_from_design
from ...design import METHODS, tune
from ...estimator import ESTIMATORS
from ...model import FsmsModel
from ...plant import DisturbanceSpec
from ...plots import Panel, Trace, decay_envelope, time_response_figure, z_damping, z_plane_map
from ...prediction import predict, z_plane_points
from ...robustness import flexible_damping, servo_loop_matrix
from ...sim import SimulationSpec, servo_rate, simulate
from ..core import Case, FigureOut, Finding, Outcomes, Override, Plan, StudyResult, Table, study_kind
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
    panel_lines_figure,
    plant_modes_of,
    sim_plain,
    slug,
    xy_series,
    zeta_text,
)


def loop_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One realistic run (sample time, servo bandwidth, estimator, open or closed) and its linear prediction."""
    rig: Rig = params["rig"]
    if params.get("servo_bandwidth") is not None:
        rig = rig.with_values(servo={"bandwidth": float(params["servo_bandwidth"])})
    model = FsmsModel(rig, int(params["n"]))
    ts = float(params["sample_time_s"])
    design = tune(model, params["method"], float(params["zeta"]))
    closed = bool(params["closed"])
    k = np.array(design.K) if closed else np.zeros_like(design.K)
    servo = design_servo(model, servo_rate(model, ts)[0])
    z_lin, _ = flexible_damping(model, servo_loop_matrix(model, k, servo))
    spec = SimulationSpec(model, law_from_design(design) if closed else None, estimator=params["estimator"],
                          disturbance=DisturbanceSpec("pluck", float(params["pluck_m"])),
                          duration=float(params["duration_s"]), sample_time=ts, seed=int(rng.integers(2**31)))
    # the exact linear prediction of this very loop (truth plant, converters, filters, estimator, hold)
    pred = predict(spec)
    res = simulate(spec)
    channels = ("tip_deflection", "q_r") if params["traces"] else ()
    out = sim_plain(res, design_damping=float(design.damping_ratios[0]) if closed else None, channels=channels)
    if res.n_time > 1 and res.has("q_f1_hat"):
        err = res.column("q_f1_hat") - res.column("q_f1")
        ref = float(np.sqrt(np.mean(res.column("q_f1") ** 2)))
        out["estimate_error_rel"] = float(np.sqrt(np.mean(err**2))) / ref if ref > 0 else float("nan")
    else:
        out["estimate_error_rel"] = float("nan")
    out.update({"linear_zeta1": float(z_lin[0]), "predicted_zeta1": float(pred.modes[0].damping_ratio),
                "design_zeta1": float(design.damping_ratios[0]),
                "servo_bandwidth_rad_s": servo.bandwidth, "omega1_rad_s": float(model.locked_modes[0][0]),
                "samples_per_period": 2 * np.pi / (float(model.locked_modes[0][0]) * ts),
                "z_points": z_plane_points(pred), "spectral_radius": pred.spectral_radius,
                "design_modes": pred.design_modes, "loop_plant_modes": pred.plant_modes})
    return out


def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {
        "modes": Check(low=1, high=3, integer=True), "method": Choice(METHODS), "target_zeta": ZETA,
        "sample_times_s": Items(SAMPLE_TIME), "estimators": distinct(ESTIMATORS), "servo_bandwidths": Items(POSITIVE),
        "servo_sample_time_s": SAMPLE_TIME, "pluck_mm": POSITIVE, "duration_s": POSITIVE,
        "servo_estimator": Choice(ESTIMATORS)})
    for key in ("sample_times_s", "servo_bandwidths"):
        p[key] = tuple(sorted(p[key]))
    return p


@study_kind(
    "sampling-servo",
    params={"modes": 1, "method": "imsc", "target_zeta": 0.05, "sample_times_s": [0.001, 0.032],
            "estimators": list(ESTIMATORS), "servo_bandwidths": [10.0, 30.0, 100.0, 300.0],
            "servo_sample_time_s": 0.001, "servo_estimator": "kalman", "pluck_mm": 20.0, "duration_s": 30.0},
    figures=("sampling", "servo", "responses", "z_plane"),
    tables=("runs",),
)
def sampling_servo(study: Study) -> Plan:
    """Ts = 1 ms vs the paper's 32 ms with each estimator, and the servo bandwidth, in the realistic loop."""
    p = _check(study)
    common = {"n": p["modes"], "method": p["method"], "zeta": p["target_zeta"], "pluck_m": 1e-3 * p["pluck_mm"],
              "duration_s": p["duration_s"]}
    cases = []
    for label, rig in study.rigs:
        for ts in p["sample_times_s"]:
            tag = f"{label}/Ts={1e3 * ts:g}ms"
            cases.append(Case(f"{tag}/open", loop_case, {"rig": rig, **common, "sample_time_s": ts, "closed": False,
                                                         "estimator": p["servo_estimator"], "traces": True}))
            cases += [Case(f"{tag}/{est}", loop_case,
                           {"rig": rig, **common, "sample_time_s": ts, "closed": True, "estimator": est,
                            "traces": est == p["servo_estimator"]}) for est in p["estimators"]]
        for bw in p["servo_bandwidths"]:
            for closed in (False, True):
                cases.append(Case(f"{label}/servo={bw:g}/{'closed' if closed else 'open'}", loop_case,
                                  {"rig": rig, **common, "sample_time_s": p["servo_sample_time_s"], "closed": closed,
                                   "estimator": p["servo_estimator"], "servo_bandwidth": bw, "traces": False}))
    return Plan(tuple(cases), _assemble)


def _row(label: str, experiment: str, ts: float, bw: float | None, est: str, law: str, v: Mapping[str, Any]) -> tuple:
    return (label, experiment, 1e3 * ts, bw, v["servo_bandwidth_rad_s"], v["samples_per_period"], est, law,
            v["status"], v.get("plant_modes"), metric(v, "estimated_damping_ratio"), v["predicted_zeta1"],
            v["linear_zeta1"],
            v["design_zeta1"] if law == "closed" else None, metric(v, "settling_time_s"),
            finite(v["estimate_error_rel"]) if law == "closed" else None,
            DEG * (metric(v, "peak_joint_rad") or np.nan), metric(v, "peak_voltage_v"), metric(v, "rms_voltage_v"))


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows, figures, findings = [], [], []
    data: dict[str, Any] = {}
    for label, _rig in study.rigs:
        samp: dict[tuple[float, str], Any] = {}
        for ts in p["sample_times_s"]:
            tag = f"{label}/Ts={1e3 * ts:g}ms"
            for est in ("open", *p["estimators"]):
                v = out.value(f"{tag}/{est}")
                if v is None:
                    continue
                samp[(ts, est)] = v
                rows.append(_row(label, "sampling", ts, None, p["servo_estimator"] if est == "open" else est,
                                 "open" if est == "open" else "closed", v))
                data[f"{tag}/{est}"] = {"metrics": v["metrics"], "linear_zeta1": v["linear_zeta1"],
                                        "predicted_zeta1": v["predicted_zeta1"],
                                        "estimate_error_rel": v["estimate_error_rel"], "status": v["status"]}
        serv: dict[tuple[float, str], Any] = {}
        for bw in p["servo_bandwidths"]:
            for law in ("open", "closed"):
                v = out.value(f"{label}/servo={bw:g}/{law}")
                if v is None:
                    continue
                serv[(bw, law)] = v
                rows.append(_row(label, "servo", p["servo_sample_time_s"], bw, p["servo_estimator"], law, v))
                data[f"{label}/servo={bw:g}/{law}"] = {"metrics": v["metrics"], "linear_zeta1": v["linear_zeta1"],
                                                       "predicted_zeta1": v["predicted_zeta1"],
                                                       "status": v["status"]}
        figures += _figures(study, p, label, samp, serv)
        findings += _findings(label, p, samp, serv)
    tables = []
    if study.wants_table("runs"):
        tables.append(Table(
            "runs", "Every run after the pluck (realistic loop): controller sample time, servo bandwidth requested and "
            "in use (capped at max_bandwidth_sampling/Ts), samples per first-mode period, estimator, realised "
            "first-mode damping (identified from the tip decay) beside the exact linear prediction of the sampled "
            "loop on the truth plant, the continuous servo-loop model (design model, ideal estimate) and the "
            "design, settling, RMS error of the q_f1 estimate relative to the RMS of q_f1, joint angle and voltage",
            ("rig", "experiment", "Ts", "servo bandwidth requested", "servo bandwidth in use", "samples per period",
             "estimator", "law", "status", "plant modes", "ζ realised", "ζ loop prediction", "ζ servo-loop model",
             "ζ design", "settling", "estimate error", "peak |q_r|", "peak voltage", "RMS voltage"),
            ("", "", "ms", "rad/s", "rad/s", "1", "", "", "", "1", "1", "1", "1", "1", "s", "1", "deg", "V", "V"),
            tuple(rows)))
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings), tables=tuple(tables),
                       figures=tuple(figures), data=data, overrides=sampling_overrides(study, p, out))


def sampling_overrides(study: Study, p: Mapping[str, Any], out: Outcomes) -> tuple[Override, ...]:
    """The sample times the study runs in place of the rig's, and the servo bandwidth in force at each
    (the servo design caps the rig's bandwidth at a long sample time)."""
    res = []
    for label, rig in study.rigs:
        res.append(Override(label, "control.sample_time", list(p["sample_times_s"]), "s",
                            "study.sample_times_s: one set of runs per sample time"))
        for ts in p["sample_times_s"]:
            v = out.value(f"{label}/Ts={1e3 * ts:g}ms/open")
            if v is not None and abs(v["servo_bandwidth_rad_s"] - rig.servo.bandwidth) > 1e-9 * rig.servo.bandwidth:
                res.append(Override(label, f"servo.bandwidth at Ts = {1e3 * ts:g} ms", v["servo_bandwidth_rad_s"],
                                    "rad/s", f"in force at Ts = {1e3 * ts:g} ms: the servo design caps the rig's "
                                             f"{num(rig.servo.bandwidth)} rad/s"))
    return tuple(res)


def _pick(d: Mapping[tuple[float, str], Any], keys: tuple[float, ...], which: str, fn: Any) -> tuple[np.ndarray, ...]:
    return xy_series(keys, lambda k: d.get((k, which)), fn)


def _zeta(v: Any) -> float | None:
    return metric(v, "estimated_damping_ratio")


def _ms(xy: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    return 1e3 * xy[0], xy[1]


def _sampling_figure(p: Mapping[str, Any], label: str, samp: Mapping[tuple[float, str], Any]) -> FigureOut:
    """Realised damping and estimation error against the controller sample time, per estimator."""
    ts_ms = tuple(p["sample_times_s"])
    left = {f"{est}, simulated": _ms(_pick(samp, ts_ms, est, _zeta)) for est in p["estimators"]}
    left["open loop, simulated"] = _ms(_pick(samp, ts_ms, "open", _zeta))
    left["servo-loop model, closed"] = _ms(_pick(samp, ts_ms, p["servo_estimator"], lambda v: v["linear_zeta1"]))
    left["servo-loop model, open"] = _ms(_pick(samp, ts_ms, "open", lambda v: v["linear_zeta1"]))
    right = {f"{est}, simulated": _ms(_pick(samp, ts_ms, est, lambda v: finite(v["estimate_error_rel"])))
             for est in p["estimators"]}
    return FigureOut(
        "sampling", f"sampling_{slug(label)}",
        f"{label}: realised first-mode damping (left) and the RMS error of the q_f1 estimate relative to the RMS "
        f"of q_f1 (right) against the controller sample time, per estimator ({p['method']}, target ζ = "
        f"{p['target_zeta']:g}). The continuous servo-loop model includes the servo bandwidth cap but not the "
        "sampling of the law.",
        panel_lines_figure([("realised damping", left, "damping ratio ζ_1 [1]"),
                            ("estimation error", right, "RMS error of q_f1 / RMS q_f1 [1]")],
                           xlabel="controller sample time Ts [ms]", logx=True, logy=True, sharey=False,
                           title=f"{label}: sample time and estimator"))


def _servo_figure(p: Mapping[str, Any], label: str, serv: Mapping[tuple[float, str], Any]) -> FigureOut:
    """First-mode damping and motor voltage against the PID servo's bandwidth, open and closed loop."""
    bws = tuple(p["servo_bandwidths"])
    left = {"closed loop, simulated": _pick(serv, bws, "closed", _zeta),
            "closed loop, servo-loop model": _pick(serv, bws, "closed", lambda v: v["linear_zeta1"]),
            "open loop, simulated": _pick(serv, bws, "open", _zeta),
            "open loop, servo-loop model": _pick(serv, bws, "open", lambda v: v["linear_zeta1"])}
    right = {"closed loop, peak": _pick(serv, bws, "closed", lambda v: metric(v, "peak_voltage_v")),
             "closed loop, RMS": _pick(serv, bws, "closed", lambda v: metric(v, "rms_voltage_v")),
             "open loop, peak": _pick(serv, bws, "open", lambda v: metric(v, "peak_voltage_v")),
             "open loop, RMS": _pick(serv, bws, "open", lambda v: metric(v, "rms_voltage_v"))}
    return FigureOut(
        "servo", f"servo_{slug(label)}",
        f"{label}: first-mode damping (left) and motor voltage (right) against the PID servo's bandwidth at "
        f"Ts = {1e3 * p['servo_sample_time_s']:g} ms. A soft servo lets the joint move with the beam (the open "
        "loop is then damped, or fed, by the servo); a stiff one amplifies the potentiometer's quantisation.",
        panel_lines_figure([("damping", left, "damping ratio ζ_1 [1]"), ("voltage", right, "motor voltage [V]")],
                           xlabel="servo bandwidth ω_s [rad/s]", logx=True, logy=True, sharey=False,
                           title=f"{label}: servo bandwidth"))


def _response_panels(p: Mapping[str, Any], samp: Mapping[tuple[float, str], Any]) -> tuple[list[Panel], list[Trace]]:
    """Tip-deflection panels (one per sample time, open and closed loop) and the joint-angle traces."""
    tips, joint = [], []
    for ts in p["sample_times_s"]:
        tip = []
        for est in ("open", p["servo_estimator"]):
            v = samp.get((ts, est))
            if v is None or "tip_deflection" not in v["traces"]:
                continue
            tr = v["traces"]
            kind = "open loop" if est == "open" else "closed loop"
            z = _zeta(v)
            env = None
            if z is not None and est != "open":
                env = decay_envelope(tr["t"], p["pluck_mm"], z, v["omega1_rad_s"])
            tip.append(Trace(kind, tr["t"], 1e3 * tr["tip_deflection"], envelope=env,
                             envelope_label=f"± e^(−ζωt), ζ = {z:.3g} (identified)" if env is not None else ""))
            joint.append(Trace(f"Ts = {1e3 * ts:g} ms, {kind}", tr["t"], DEG * tr["q_r"]))
        if tip:
            tips.append(Panel(f"tip deflection, Ts = {1e3 * ts:g} ms", "mm", tip))
    return tips, joint


def _z_figure(p: Mapping[str, Any], label: str, ts: float, v: Mapping[str, Any]) -> FigureOut:
    """The eigenvalues of the one-period map of the closed loop at ``ts`` on the z-plane grid, zoomed on z = 1."""
    pts = v["z_points"]
    n = int(v["design_modes"])
    sets = {f"the design's beam modes 1–{n}" if n > 1 else "the design's beam mode 1": pts["design"],
            "unmodelled beam modes": pts["unmodelled"], "other loop poles": pts["other"]}
    est, ms = p["servo_estimator"], f"{1e3 * ts:g}"
    top = complex(pts["design"][np.argmax(pts["design"].imag)]) if pts["design"].size else None
    where = ""
    if top is not None:  # read back from z itself: ω_n T_s = |ln z|, ζ = −ln|z| / |ln z|
        where = (f" The design's first mode sits at ω_n T_s = {num(abs(np.log(top)))} with ζ = "
                 f"{num(float(z_damping(top)))} read from its z.")
    fig = z_plane_map(sets, focus=pts["design"], title=f"{label}: closed loop at Ts = {ms} ms, {est} estimator")
    return FigureOut(
        "z_plane", f"z_plane_{slug(label)}_Ts{slug(ms)}ms",
        f"{label}, closed loop sampled at Ts = {ms} ms ({p['method']}, {est} estimator): the "
        f"{sum(a.size for a in pts.values())} eigenvalues z of the exact one-period map of the sampled loop on the "
        f"{v['loop_plant_modes']}-mode truth plant (converters, filters, estimator, hold), inside the unit circle, "
        "with the spirals of constant ζ (dashed) and the curves of constant ω_n T_s (dotted) of z = exp(s T_s). "
        "Crosses: the beam modes the design knows; circles: the unmodelled beam modes; plus signs: the loop's other "
        "poles (joint, servo, motor, filters, estimator). Right: the zoom on z = 1 around the design's modes."
        + _radius_text(float(v["spectral_radius"])) + where, fig)


def _radius_text(rho: float) -> str:
    """The spectral radius in words: how far inside the unit circle (or outside: unstable)."""
    if rho < 1.0:
        return f" The largest |z| is 1 − {num(1.0 - rho)}: inside the unit circle."
    return f" The largest |z| is {num(rho)}: outside the unit circle, the loop is unstable."


def _figures(study: Study, p: Mapping[str, Any], label: str, samp: Mapping[tuple[float, str], Any],
             serv: Mapping[tuple[float, str], Any]) -> list[FigureOut]:
    figs = []
    if study.wants_figure("sampling") and samp:
        figs.append(_sampling_figure(p, label, samp))
    if study.wants_figure("servo") and serv:
        figs.append(_servo_figure(p, label, serv))
    if study.wants_figure("responses") and samp:
        tips, joint = _response_panels(p, samp)
        if tips:
            fig = time_response_figure(
                [*tips, Panel("joint angle q_r", "deg", joint)],
                title=f"{label}: pluck of {p['pluck_mm']:g} mm, {p['servo_estimator']} estimator")
            figs.append(FigureOut(
                "responses", f"responses_{slug(label)}",
                f"{label}: tip deflection and joint angle after the pluck at each sample time, open and closed loop "
                f"({p['method']}, target ζ = {p['target_zeta']:g}); dashed: the decay envelope of the identified "
                "damping.", fig))
    if study.wants_figure("z_plane"):
        figs += [_z_figure(p, label, ts, v) for ts in p["sample_times_s"]
                 if (v := samp.get((ts, p["servo_estimator"]))) is not None]
    return figs


def _findings(label: str, p: Mapping[str, Any], samp: Mapping[tuple[float, str], Any],
              serv: Mapping[tuple[float, str], Any]) -> list[Finding]:
    """Per sample time the realised ζ_1 of each estimator, a claim against the exact prediction of that loop;
    the servo-bandwidth runs and their amplifier saturation as observations."""
    out: list[Finding] = []
    for ts in p["sample_times_s"]:
        runs = {est: v for est in p["estimators"] if (v := samp.get((ts, est))) is not None}
        parts = [f"{est} {zeta_text(v)} (predicted {num(v['predicted_zeta1'])})" for est, v in runs.items()]
        o = samp.get((ts, "open"))
        if parts:
            extra = ""
            if o is not None:
                extra = (f"; open loop {zeta_text(o)} (servo {num(o['servo_bandwidth_rad_s'], 'rad/s')}, "
                         f"{num(o['samples_per_period'])} samples per period)")
            claims = [loop_claim(v, v["predicted_zeta1"], f"Ts = {1e3 * ts:g} ms, {est}") for est, v in runs.items()]
            out.append(finding(f"{label}, Ts = {1e3 * ts:g} ms: realised ζ_1 " + ", ".join(parts) + extra + ".",
                               claims))
    if serv:
        parts = [f"{bw:g} rad/s: open {zeta_text(o)} / closed {zeta_text(c)}" for bw in p["servo_bandwidths"]
                 if (o := serv.get((bw, "open"))) is not None and (c := serv.get((bw, "closed"))) is not None]
        out.append(Finding(f"{label}, servo bandwidth (ζ_1): " + "; ".join(parts) + "."))
        for (bw, law), v in serv.items():
            rms_v, n_sat = metric(v, "rms_voltage_v"), v["saturation"].get("voltage", 0)
            if n_sat:
                out.append(Finding(f"{label}, servo {bw:g} rad/s, {law} loop: the motor voltage is at the amplifier "
                                   f"limit in {n_sat} samples (RMS {num(rms_v, 'V')}): the stiff servo turns the "
                                   "potentiometer's quantisation steps into a limit cycle."))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    parts = []
    for ts in p["sample_times_s"]:
        v = out.value(f"{label}/Ts={1e3 * ts:g}ms/{p['servo_estimator']}")
        if v is not None:
            parts.append(f"Ts = {1e3 * ts:g} ms: ζ_1 {zeta_text(v)} (truth plant of {plant_modes_of((v,))} modes)")
    return (f"{label}, {p['method']} ζ = {p['target_zeta']:g}, {p['servo_estimator']}: " + ", ".join(parts)
            + f" ({len(p['estimators'])} estimators, {len(p['servo_bandwidths'])} servo bandwidths in the report)")
