"""Study kind ``paper-reproduction``: the paper's rig, its reported observations and ours, side by side.

For every rig (both presets in ``studies/paper-reproduction.toml``): the modal table
(n = 1..modes, joint locked and free, with the exact reference and the joint-to-mode
coupling), the exact open-loop free decay of the beam, the paper's Figs. 4–7 in the
realistic loop, and a side-by-side table of the paper's reported observations and ours.

Figs. 4–7 (Section 5): the rig is excited by a doublet (here a raised-cosine doublet of
the joint reference, ``doublet_rad`` and ``doublet_width_s``) and left to the servo alone
(open loop, Figs. 4–5) or to the paper's law with a damping of 0.02 (Figs. 6–7): Eq. 28
with the gains of the IMSC design for ``target_zeta`` on ``closed_loop_modes`` modes, plus
the design's slow joint regulation (the literal law drifts, see the ``eq28-drift`` study).
Both run in the realistic loop (DC motor, PID servo, sensors with noise and 12-bit
quantisation, the estimator, the rig's sample time); the strain-gauge signal is the
AD-converted voltage of the gauge at ``L_f/4``, the tip deflection that of the model.  The
damping ratio is identified from the tip-deflection decay after the doublet (damped-sinusoid
fit above 5 % of the first peak) and the decay time to 2 % is ``ln(50)/σ`` of that fit: the
realistic loop settles on a noise floor (the servo dithers on the potentiometer's 12-bit
steps) too close to 2 % for the envelope's own 2 % crossing to be a stable measure (it is
kept in the data as ``decay_envelope_s``).
The figure shows the tip deflection, the joint angle, the motor voltage the amplifier
applies (as held each sample, and low-passed forward and backward for display, the corner at
:data:`VOLTAGE_FILTER_CORNER` first-mode frequencies) and the armature current; a tip panel
whose decay lasts longer than :data:`LONG_DECAY_PERIODS` periods of mode 1 gets an inset of its
first :data:`INSET_PERIODS` periods (the exact open-loop decay too).

The open-loop response is exact, not simulated: with the joint locked (the servo holds
``q_r``) the beam equations are linear (``M_ff ddq_f + B_f dq_f + K_ff q_f = 0``), so the
release from a static tip deflection is propagated with the matrix exponential of the
locked linearisation.  The decay time to 2 % is measured on its peak envelope and
compared with ``ln(50)/(ζ ω_1)`` of the configured damping; the damping ratio is
identified back by the damped-sinusoid fit (decrement as fallback) of
:func:`~fsms_design.decay.decay_damping`, the measurement the realistic loop uses too.
The "ideal" closed-loop entries are the prediction of a design that realises the paper's
ζ = 0.02 exactly on the first mode, beside the realised values of the realistic loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.linalg as sla

from ...checks import MODE_COUNT, POSITIVE, ZETA, Check, Choice
from ...config import Rig
from ...controller import law_from_design
from ...decay import decay_damping, decay_time
from ...design import tune
from ...errors import ConfigError
from ...estimator import ESTIMATORS
from ...linearize import GAUGE_FRACTIONS, linearize
from ...modal import modal_analysis
from ...model import FsmsModel
from ...modes import cantilever_tip_mass_frequencies
from ...plant import DisturbanceSpec
from ...plots import Panel, Trace, decay_envelope, oscillation_window, pole_chart, time_response_figure
from ...prediction import predict
from ...sim import SimulationSpec, simulate
from ...status import worst
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import (
    DEG,
    check_params,
    decimate,
    finding,
    finite,
    metric,
    num,
    realised_verdict,
    run_verdict,
    sim_plain,
    zero_phase_lowpass,
)

#: Envelope level that defines the decay time (2 %: the usual settling criterion).
DECAY_FRACTION = 0.02


def modal_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Modal analysis of one rig with ``n`` modes and the joint locked or free (q_r0 = 0), plus its poles."""
    model = FsmsModel(params["rig"], int(params["n"]))
    res = modal_analysis(model, params["joint"], 0.0)
    poles = np.linalg.eigvals(linearize(model, 0.0, params["joint"]).A)
    keys = ("frequencies_rad_s", "damping_ratios", "undamped_rad_s", "exact_rad_s", "coupling_factor")
    return {**{k: np.array(getattr(res, k)) for k in keys}, "tip_mass_kg": res.tip_mass_kg, "poles": poles}


def decay_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Free decay of the locked-joint beam released from a static tip deflection (exact, matrix exponential).

    The initial shape is the static deflection under a tip force scaled to ``w0``:
    ``q_f0 = K_ff^-1 φ(L) w0 / (φ(L)^T K_ff^-1 φ(L))``, at rest.
    """
    rig: Rig = params["rig"]
    n = int(params["n"])
    model = FsmsModel(rig, n)
    lin = linearize(model, 0.0, "locked")
    w0 = float(params["w0_m"])
    flex = np.linalg.solve(model.K_ff, model.tip)
    x0 = np.r_[flex * w0 / (model.tip @ flex), np.zeros(n)]
    dt = float(params["dt_s"])
    steps = round(float(params["duration_s"]) / dt)
    phi = sla.expm(lin.A * dt)
    xs = np.empty((steps + 1, x0.size))
    xs[0] = x0
    for k in range(steps):
        xs[k + 1] = phi @ xs[k]
    t = dt * np.arange(steps + 1)
    out = {name: xs @ lin.C[lin.outputs.index(name)] for name in ("w_tip", "strain_1", "strain_2", "strain_3")}
    omega1, zeta1 = _first_mode(model)
    # two first-mode periods skipped: the static shape's faster higher modes have died out by then
    fit = decay_damping(t, out["w_tip"], t_start=4 * np.pi / omega1)
    return {"t_s": t, **out, "decay_s": decay_time(t, out["w_tip"], DECAY_FRACTION),
            "zeta_identified": fit.zeta, "omega1_rad_s": omega1, "zeta1": zeta1, "w0_m": w0}


def _first_mode(model: FsmsModel) -> tuple[float, float]:
    res = modal_analysis(model, "locked", 0.0)
    return float(res.frequencies_rad_s[0]), float(res.damping_ratios[0])


def observations_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """The rig's counterparts of the paper's reported numbers (section, density, modes, sampling, decay)."""
    rig: Rig = params["rig"]
    b = rig.beam
    model = FsmsModel(rig, 1)
    w_locked = float(cantilever_tip_mass_frequencies(b, rig.tip_mass, 1)[0])
    w_free = float(cantilever_tip_mass_frequencies(b, model.free_joint_tip_mass(0.0), 1)[0])
    zeta = float(b.damping_ratios(1)[0])
    target = float(params["target_zeta"])
    paper_ts = float(params["paper_sample_time_s"])
    decay_ol = np.log(1 / DECAY_FRACTION) / (zeta * w_locked) if zeta > 0 else float("inf")
    decay_cl = np.log(1 / DECAY_FRACTION) / (target * w_locked)
    return {
        "I_m4": b.I, "section_I_m4": b.width * b.thickness**3 / 12.0, "rho_kg_m": b.mass_per_length,
        "density_area_kg_m": b.density * b.width * b.thickness, "omega_locked_rad_s": w_locked,
        "omega_free_rad_s": w_free, "zeta": zeta, "sample_time_s": rig.control.sample_time,
        "samples_per_period_paper_ts": 2 * np.pi / (w_locked * paper_ts),
        "decay_open_loop_s": decay_ol, "decay_closed_loop_ideal_s": decay_cl,
        "decay_ratio_ideal": decay_cl / decay_ol,
    }


LOOP_CHANNELS = ("tip_deflection", "adc_strain_1", "q_r", "voltage", "current")
#: Corner of the display filter of the motor voltage, in first-mode frequencies: the filter run forward and
#: backward passes the first mode (``|H|² = 0.998`` at ω_1 for a second-order Butterworth) and takes off the
#: servo's dither on the potentiometer's quantisation steps, far above it.
VOLTAGE_FILTER_CORNER = 5.0
#: Periods of mode 1 a zoomed inset shows, and the decay (to 2 %, in periods) beyond which a panel gets one.
INSET_PERIODS = 5
LONG_DECAY_PERIODS = 20.0


def loop_spec(params: Mapping[str, Any], seed: int) -> tuple[SimulationSpec, Any]:
    """The realistic loop of Figs. 4–7 (:func:`loop_case`) and its IMSC design, the noise seeded by ``seed``."""
    rig: Rig = params["rig"]
    model = FsmsModel(rig, int(params["n"]))
    design = tune(model, "imsc", float(params["zeta"]))
    law = (law_from_design(design, "eq28", model=model, joint_regulation=True) if params["closed"] else None)
    dist = DisturbanceSpec("doublet", float(params["doublet_rad"]), float(params["doublet_width_s"]))
    return SimulationSpec(model, law, estimator=params["estimator"], disturbance=dist,
                          duration=float(params["duration_s"]), seed=int(seed)), design


def loop_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Figs. 4–7: the realistic loop after a joint-reference doublet, open loop or with the 0.02 law (Eq. 28)."""
    spec, design = loop_spec(params, int(rng.integers(2**31)))
    model = spec.model
    res = simulate(spec)
    out = sim_plain(res, design_damping=float(design.damping_ratios[0]) if params["closed"] else None,
                    channels=LOOP_CHANNELS)
    t, w = res.t, res.column("tip_deflection")
    after = t >= res.disturbance.end_time
    out["decay_envelope_s"] = (decay_time(t[after], w[after], DECAY_FRACTION) - float(t[after][0])
                               if after.sum() > 2 else float("nan"))
    out["decay_s"], out["decay_note"] = loop_decay_time((out["metrics"] or {}).get("decay") or {})
    out["excitation_end_s"] = res.disturbance.end_time
    # the voltage filtered on the full record (the traces are decimated), for display beside the raw one
    filtered, corner = zero_phase_lowpass(res.column("voltage"), res.sample_time,
                                          VOLTAGE_FILTER_CORNER * float(model.locked_modes[0][0]))
    out["traces"]["voltage_filtered"] = np.array(filtered[decimate(t)])
    out["voltage_filter_rad_s"] = corner
    # the exact linear prediction of the same loop (truth plant, sensors, filters, estimator, hold)
    out["predicted_zeta1"] = float(predict(spec).modes[0].damping_ratio)
    out["omega1_rad_s"] = float(model.locked_modes[0][0])
    out["sample_time_s"] = res.sample_time
    return out


def loop_decay_time(dec: Mapping[str, Any]) -> tuple[float | None, str]:
    """The 2 % decay time ``ln(50)/σ`` of a decay identified well, else ``None`` with the reason.

    The realistic loop's tip settles on a noise floor (servo dither, ~0.1 mm) near 2 % of the doublet's
    response, so the 2 % time of the envelope measures the noise floor, not the damping: a decay time is
    only given where the damped-sinusoid fit above the floor (``dec["zeta"]`` not ``None``) measured σ.
    """
    sigma = dec.get("sigma_1_s")
    if dec.get("zeta") is None or not sigma or sigma <= 0:
        why = dec.get("reason") or dec.get("message") or "no decay identified"
        return None, f"no decay time: {dec.get('status', 'no-decay')} ({why})"
    return float(np.log(1.0 / DECAY_FRACTION) / sigma), ""


def _check(study: Study) -> dict[str, Any]:
    positive = ("initial_tip_mm", "duration_s", "dt_s", "paper_decay_s", "paper_sample_time_s",
                "closed_loop_duration_s", "doublet_rad", "doublet_width_s")
    p = check_params(study.params, {
        "modes": MODE_COUNT, "target_zeta": ZETA, "closed_loop_modes": Check(low=1, high=3, integer=True),
        "estimator": Choice(ESTIMATORS), **dict.fromkeys(positive, POSITIVE)})
    if p["duration_s"] / p["dt_s"] > 200_000:
        raise ConfigError("study.dt_s", p["dt_s"], f"at most 200000 steps over duration_s = {p['duration_s']} s")
    return p


@study_kind(
    "paper-reproduction",
    params={"modes": 3, "initial_tip_mm": 20.0, "duration_s": 45.0, "dt_s": 0.005, "target_zeta": 0.02,
            "paper_decay_s": 40.0, "paper_sample_time_s": 0.032, "paper_I_m4": 2.97e-9,
            "paper_rho_kg_m": 0.32, "paper_decay_ratio": 0.5, "closed_loop": True, "closed_loop_modes": 1,
            "closed_loop_duration_s": 45.0, "doublet_rad": 0.05, "doublet_width_s": 0.2, "estimator": "kalman"},
    figures=("open_loop_decay", "closed_loop", "pole_map"),
    tables=("observations", "modal"),
)
def paper_reproduction(study: Study) -> Plan:
    """The paper's observations against ours: parameter audit, modal table, open-loop decay, Figs. 4–7."""
    p = _check(study)
    cases = []
    for label, rig in study.rigs:
        cases.append(Case(f"{label}/observations", observations_case,
                          {"rig": rig, "target_zeta": p["target_zeta"],
                           "paper_sample_time_s": p["paper_sample_time_s"]}))
        cases.append(Case(f"{label}/decay", decay_case,
                          {"rig": rig, "n": p["modes"], "w0_m": p["initial_tip_mm"] * 1e-3,
                           "dt_s": p["dt_s"], "duration_s": p["duration_s"]}))
        for joint in ("locked", "free"):
            cases += [Case(f"{label}/modal/{joint}/n={n}", modal_case, {"rig": rig, "joint": joint, "n": n})
                      for n in range(1, p["modes"] + 1)]
        if p["closed_loop"]:
            cases += [Case(f"{label}/loop/{'law' if closed else 'open'}", loop_case,
                           {"rig": rig, "n": p["closed_loop_modes"], "zeta": p["target_zeta"], "closed": closed,
                            "doublet_rad": p["doublet_rad"], "doublet_width_s": p["doublet_width_s"],
                            "estimator": p["estimator"], "duration_s": p["closed_loop_duration_s"]})
                      for closed in (False, True)]
    return Plan(tuple(cases), _assemble)


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    labels = [lab for lab, _ in study.rigs]
    obs = {lab: out.value(f"{lab}/observations") for lab in labels}
    dec = {lab: out.value(f"{lab}/decay") for lab in labels}
    loops = {lab: _loop_summary(out.value(f"{lab}/loop/open"), out.value(f"{lab}/loop/law"), study.rig(lab))
             for lab in labels} if p["closed_loop"] else {}
    tables, figures = [], []
    if study.wants_table("observations"):
        tables.append(_observations_table(p, labels, obs, dec, loops))
    if study.wants_table("modal"):
        tables.append(_modal_table(p, labels, out))
    if study.wants_figure("open_loop_decay") and any(v is not None for v in dec.values()):
        figures.append(_decay_figure(p, dec))
    if study.wants_figure("closed_loop"):
        for lab in labels:
            pair = (out.value(f"{lab}/loop/open"), out.value(f"{lab}/loop/law"))
            if any(v is not None for v in pair):
                figures.append(_loop_figure(p, lab, *pair))
    if study.wants_figure("pole_map"):
        for lab in labels:
            poles = {f"joint {j}, n = {p['modes']}": v["poles"] for j in ("locked", "free")
                     if (v := out.value(f"{lab}/modal/{j}/n={p['modes']}")) is not None}
            if poles:
                safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in lab)
                figures.append(FigureOut(
                    "pole_map", f"pole_map_{safe}",
                    f"Open-loop poles of {lab} (linearised at q_r0 = 0) with the joint locked and free: the damping "
                    "ratio of each oscillatory pole against its natural frequency (log axis). The flexible poles sit "
                    "at the configured modal damping.",
                    pole_chart(poles, title=f"Open-loop poles, {lab}")))
    findings = (*_findings(p, labels, obs, dec), *_loop_findings(p, loops))
    summary = _summary(p, obs, loops)
    data = {lab: {k: v for k, v in d.items() if k not in ("t_s", "w_tip", "strain_1", "strain_2", "strain_3")}
            for lab, d in dec.items() if d is not None}
    return StudyResult(summary=summary, findings=findings, tables=tuple(tables), figures=tuple(figures),
                       data={"observations": {k: v for k, v in obs.items() if v is not None}, "decay": data,
                             "closed_loop": {k: {**v, "verdict": v["verdict"].to_json()}
                                             for k, v in loops.items() if v is not None}})


def _summary(p: dict[str, Any], obs: dict[str, Any], loops: dict[str, Any]) -> str:
    """The headline: per rig ω1, the open-loop decay time and the realistic loop's decay times and ratio
    (a "–" where a decay time was not measured, with the reason in the findings)."""
    parts = []
    for lab, o in obs.items():
        if o is None:
            continue
        text = (f"{lab}: ω1 = {num(o['omega_locked_rad_s'], 'rad/s')}, "
                f"open-loop decay {num(o['decay_open_loop_s'], 's')}")
        lp = loops.get(lab)
        if lp:
            ratio = num(lp["decay_ratio"]) if lp["decay_ratio"] is not None else "– (no measured decay time)"
            text += (f", realistic loop on the {lp['plant_modes']}-mode truth plant {num(lp['decay_open_s'], 's')} → "
                     f"{num(lp['decay_law_s'], 's')} with the "
                     f"{p['target_zeta']:g} law (ratio {ratio})")
        parts.append(text)
    return "; ".join(parts) + f" (paper: ≈ {p['paper_decay_s']:g} s, ratio ≈ {p['paper_decay_ratio']:g})"


def _observations_table(p: dict[str, Any], labels: list[str], obs: dict[str, Any], dec: dict[str, Any],
                        loops: dict[str, Any]) -> Table:
    def row(quantity: str, unit: str, paper: str, key: str, note: str, src: dict[str, Any] = obs) -> tuple:
        return (quantity, unit, paper, *[None if src.get(lab) is None else src[lab][key] for lab in labels], note)

    rows = [
        row("second moment of area I", "m^4", f"{p['paper_I_m4']:g} (Table 1)", "I_m4",
            "Table 1's I is ten times the listed section's"),
        row("I of the listed section, width·thickness³/12", "m^4", "–", "section_I_m4", "25.4 mm × 5.2 mm strip"),
        row("mass per length ρ", "kg/m", f"{p['paper_rho_kg_m']:g} (Table 1)", "rho_kg_m", ""),
        row("density × section (aluminium)", "kg/m", "–", "density_area_kg_m", "ρ is ~10 % below a solid strip"),
        row("first beam mode, joint locked (exact)", "rad/s", "not stated", "omega_locked_rad_s",
            "cantilever with tip mass m_r + m_m"),
        row("first beam mode, joint free (exact)", "rad/s", "not stated", "omega_free_rad_s", "reduced tip mass"),
        row("controller sample time", "s", f"{p['paper_sample_time_s']:g} (1000 samples in ≈ 32 s)",
            "sample_time_s", "the workbench's unitau preset uses 1 ms"),
        row("samples per first-mode period at the paper's Ts", "1", "–", "samples_per_period_paper_ts",
            "≥ 10 is advisable for sampled control"),
        row("open-loop modal damping ratio ζ", "1", "not stated", "zeta", "an assumption in both presets"),
        row("open-loop decay to 2 %, ln(50)/(ζ ω1)", "s", f"≈ {p['paper_decay_s']:g} (Figs. 4–5)",
            "decay_open_loop_s", "from the configured damping"),
        row("open-loop decay to 2 %, measured on the free response", "s", f"≈ {p['paper_decay_s']:g} (Figs. 4–5)",
            "decay_s", "peak envelope of the tip deflection (exact locked-joint response)", dec),
        row("ζ identified from the free response (damped-sinusoid fit)", "1", "–", "zeta_identified",
            "checks the damping model", dec),
        row(f"closed-loop decay to 2 %, ideal ζ = {p['target_zeta']:g}", "s", "–", "decay_closed_loop_ideal_s",
            "a design realising the target exactly on mode 1"),
        row("closed-loop / open-loop decay time, ideal", "1", f"≈ {p['paper_decay_ratio']:g} ('half the time', Fig. 6)",
            "decay_ratio_ideal", "ζ_ol/ζ_target; the realistic loop below gives the realised value"),
    ]
    if loops:
        tz = p["target_zeta"]
        rows += [
            row("truth plant of the realistic loop", "modes", "–", "plant_modes",
                "every beam mode below the sensors' Nyquist frequency, at least n + 3", loops),
            row("time of 1000 controller samples", "s", "≈ 32 (Fig. 6: 1000 samples, 32.29 s)", "thousand_samples_s",
                "1000 × Ts", loops),
            row("open-loop decay to 2 % after the doublet, realistic loop", "s",
                f"≈ {p['paper_decay_s']:g} (Figs. 4–5)", "decay_open_s",
                "servo holds the joint; ln(50)/σ of the identified decay", loops),
            row("ζ identified from the open-loop doublet response", "1", "–", "zeta_open",
                "damped-sinusoid fit (else log decrement)", loops),
            row(f"closed-loop decay to 2 %, {tz:g} law, realistic loop", "s", "about half the open loop (Fig. 6)",
                "decay_law_s", "Eq. 28 with the IMSC gains and joint regulation; ln(50)/σ", loops),
            row("ζ identified from the closed-loop response", "1", f"{tz:g} (the law's damping)", "zeta_law",
                "the realised damping of the law", loops),
            row("ζ of the closed loop, exact sampled-loop prediction", "1", "–", "zeta_law_predicted",
                "truth plant, sensors, filters, estimator and hold, linearised", loops),
            row("closed-loop / open-loop decay time, realistic loop", "1",
                f"≈ {p['paper_decay_ratio']:g} ('half the time', Fig. 6)", "decay_ratio",
                "; ".join(["measured", *(f"{lab}: – {lp['ratio_note']}" for lab, lp in loops.items()
                                        if lp and lp["ratio_note"])]), loops),
            row(f"peak joint angle, {tz:g} law", "deg", "not stated", "peak_joint_deg", "doublet included", loops),
            row(f"peak motor voltage, {tz:g} law", "V", "not stated", "peak_voltage_v",
                "amplifier limit in the rig parameters", loops),
        ]
    return Table("observations", "The paper's reported observations and ours, side by side",
                 ("quantity", "unit", "paper", *labels, "note"), ("", "", "", *[""] * len(labels), ""),
                 tuple(rows))


def _modal_table(p: dict[str, Any], labels: list[str], out: Outcomes) -> Table:
    rows = []
    for lab in labels:
        for joint in ("locked", "free"):
            for n in range(1, p["modes"] + 1):
                v = out.value(f"{lab}/modal/{joint}/n={n}")
                if v is None:
                    continue
                for k in range(n):
                    w, z = float(v["frequencies_rad_s"][k]), float(v["damping_ratios"][k])
                    ex = float(v["exact_rad_s"][k])
                    rows.append((lab, joint, n, k + 1, w, w / (2 * np.pi), z, ex,
                                 float(v["undamped_rad_s"][k]) / ex - 1.0, float(v["coupling_factor"][k])))
    return Table("modal", "Modal table at q_r0 = 0: damped frequency |λ|, damping ratio, exact undamped "
                 "reference, error of the undamped assumed-mode frequency and joint-to-mode coupling κ = b²/M_rr",
                 ("rig", "joint", "n", "mode", "ω", "f", "ζ", "exact ω", "error", "κ"),
                 ("", "", "1", "1", "rad/s", "Hz", "1", "rad/s", "1", "1"), tuple(rows))


def _decay_figure(p: dict[str, Any], dec: dict[str, Any]) -> FigureOut:
    panels, zoomed = [], []
    microstrain = 1e6  # strain [1] -> [µε]
    for lab, d in dec.items():
        if d is None:
            continue
        t = d["t_s"]
        w_mm = 1e3 * d["w_tip"]
        amp = float(np.max(np.abs(w_mm)))
        window = _inset(d["omega1_rad_s"], d["zeta1"], 0.0, finite(d["decay_s"]))
        panels.append(Panel("tip deflection", "mm", [
            Trace(f"{lab}: free response, joint locked", t, w_mm,
                  envelope=decay_envelope(t, amp, d["zeta1"], d["omega1_rad_s"]),
                  envelope_label=f"± exp(−ζω1 t), ζ = {d['zeta1']:.3g}"),
            Trace(f"ideal closed-loop envelope, ζ = {p['target_zeta']:g}", t, None,
                  envelope=decay_envelope(t, amp, p["target_zeta"], d["omega1_rad_s"])),
        ], inset=window, inset_label=f"first {INSET_PERIODS} periods of mode 1"))
        if window is not None:
            zoomed.append(f"{lab} (the first {num(window[1], 's')})")
    strain = [Trace(f"{lab}", d["t_s"], microstrain * d["strain_1"]) for lab, d in dec.items() if d is not None]
    panels.append(Panel(f"strain at {GAUGE_FRACTIONS[0]:g} L_f", "µε", strain))
    fig = time_response_figure(panels, title="Open-loop free decay after a static tip deflection "
                               f"of {p['initial_tip_mm']:g} mm (cf. Figs. 4–5)")
    return FigureOut("open_loop_decay", "open_loop_decay",
                     "Open-loop free decay of the beam tip and the strain-gauge signal after release from a static "
                     f"tip deflection of {p['initial_tip_mm']:g} mm, joint locked (exact solution of the locked "
                     "linear beam equations). Dashed: the first-mode envelope of the configured damping and the "
                     f"ideal closed-loop envelope of ζ = {p['target_zeta']:g}." + (
                         f" Insets: the first {INSET_PERIODS} damped periods of mode 1 of " + " and ".join(zoomed)
                         + f", where the decay lasts longer than {LONG_DECAY_PERIODS:g} periods." if zoomed else ""),
                     fig)


def _findings(p: dict[str, Any], labels: list[str], obs: dict[str, Any], dec: dict[str, Any]) -> tuple[str, ...]:
    """The observations (no claims): the rig's numbers against the paper's."""
    out = []
    for lab in labels:
        o, d = obs[lab], dec[lab]
        if o is None:
            continue
        ratio = o["I_m4"] / o["section_I_m4"]
        out.append(f"{lab}: I = {num(o['I_m4'], 'm^4')} is {num(ratio)} × the listed section's "
                   f"{num(o['section_I_m4'], 'm^4')}; first mode {num(o['omega_locked_rad_s'], 'rad/s')} "
                   f"({num(o['omega_locked_rad_s'] / 2 / np.pi, 'Hz')}), {num(o['samples_per_period_paper_ts'])} "
                   f"samples per period at the paper's {p['paper_sample_time_s'] * 1e3:g} ms.")
        if d is not None:
            out.append(f"{lab}: with ζ = {num(o['zeta'])} the open-loop oscillation decays to 2 % in "
                       f"{num(d['decay_s'], 's')} (formula {num(o['decay_open_loop_s'], 's')}; "
                       f"paper ≈ {p['paper_decay_s']:g} s); ζ identified back from the response: "
                       f"{num(d['zeta_identified'])}.")
        out.append(f"{lab}: a design realising ζ = {p['target_zeta']:g} exactly would decay in "
                   f"{num(o['decay_closed_loop_ideal_s'], 's')}, {num(o['decay_ratio_ideal'])} of the open-loop time "
                   f"(the paper reports about {p['paper_decay_ratio']:g}).")
    return tuple(out)


def _loop_summary(open_v: dict[str, Any] | None, law_v: dict[str, Any] | None, rig: Rig) -> dict[str, Any] | None:
    """The closed-loop numbers of one rig for the observation table (``None`` if both runs failed).

    The decay ratio is only computed from two measured decay times; otherwise it is ``None`` and
    ``ratio_note`` says which is missing and why (never a ratio of a noise-floor time).
    """
    if open_v is None and law_v is None:
        return None

    def num(v: dict[str, Any] | None, key: str) -> float | None:
        return None if v is None or v.get(key) is None else finite(v[key])

    def note(v: dict[str, Any] | None, what: str) -> str:
        return f"{what}: the run failed" if v is None else (f"{what}: {v['decay_note']}" if v.get("decay_note") else "")

    d_open, d_law = num(open_v, "decay_s"), num(law_v, "decay_s")
    q = metric(law_v, "peak_joint_rad")
    notes = [n for n in (note(open_v, "open loop") if d_open is None else "",
                         note(law_v, "law") if d_law is None else "") if n]
    return {"thousand_samples_s": 1000.0 * rig.control.sample_time, "decay_open_s": d_open,
            "zeta_open": metric(open_v, "estimated_damping_ratio"), "decay_law_s": d_law,
            "zeta_law": metric(law_v, "estimated_damping_ratio"),
            "zeta_law_predicted": None if law_v is None else law_v.get("predicted_zeta1"),
            "decay_ratio": d_law / d_open if d_open and d_law is not None else None,
            "ratio_note": "; ".join(notes), "peak_joint_deg": None if q is None else DEG * q,
            "peak_voltage_v": metric(law_v, "peak_voltage_v"),
            "plant_modes": next((int(v["plant_modes"]) for v in (law_v, open_v) if v and v.get("plant_modes")), None),
            "status_open": None if open_v is None else open_v["status"],
            "status_law": None if law_v is None else law_v["status"],
            "verdict": worst([run_verdict(open_v, "open-loop run"), run_verdict(law_v, "closed-loop run")]),
            "decay_law": ((law_v or {}).get("metrics") or {}).get("decay")}


def _loop_findings(p: dict[str, Any], loops: dict[str, Any]) -> list[Finding]:
    """One finding per rig: the realised damping of the law against its target (and the runs' statuses)."""
    out = []
    tz = p["target_zeta"]
    for lab, lp in loops.items():
        if lp is None:
            continue
        ratio = num(lp["decay_ratio"]) if lp["decay_ratio"] is not None else f"– ({lp['ratio_note']})"
        text = (f"{lab}, realistic loop after the doublet: open loop decays to 2 % in {num(lp['decay_open_s'], 's')} "
                f"(ζ {num(lp['zeta_open'])}; paper ≈ {p['paper_decay_s']:g} s); the {tz:g} law in "
                f"{num(lp['decay_law_s'], 's')} (ζ {num(lp['zeta_law'])}), decay time ratio {ratio} "
                f"(paper: about {p['paper_decay_ratio']:g}); peak joint angle {num(lp['peak_joint_deg'], 'deg')}, "
                f"peak voltage {num(lp['peak_voltage_v'], 'V')}.")
        # the promise is the exact sampled-loop prediction of this loop where there is one, else the target
        promised = lp.get("zeta_law_predicted") or tz
        out.append(finding(text, [lp["verdict"], realised_verdict(lp["zeta_law"], promised, f"{lab}, {tz:g} law",
                                                                    decay=lp["decay_law"])]))
    return out


def _envelope(v: dict[str, Any], t: np.ndarray, scale: float) -> tuple[np.ndarray, float] | None:
    """``±A e^{−σ(t − t_0)}`` of the identified decay from the end of the excitation (NaN before it)."""
    dec = v["metrics"].get("decay", {}) if v["metrics"] else {}
    sigma, wd = dec.get("sigma_1_s"), dec.get("omega_d_rad_s")
    if sigma is None or wd is None:
        return None
    t0 = v["excitation_end_s"]
    w = scale * v["traces"]["tip_deflection"]
    amp = float(np.max(np.abs(w[t >= t0]))) if np.any(t >= t0) else 0.0
    zeta = sigma / np.hypot(sigma, wd)
    env = decay_envelope(t - t0, amp, zeta, float(np.hypot(sigma, wd)))
    return np.where(t >= t0, env, np.nan), float(zeta)


def _voltage_traces(name: str, i: int, v: dict[str, Any]) -> list[Trace]:
    """The motor voltage of run ``i``: as the amplifier applied it (faint) and its zero-phase filtered version."""
    tr = v["traces"]
    return [Trace(name, tr["t"], tr["voltage"], color=f"C{i}", width=0.5, alpha=0.4, style="-"),
            Trace(f"{name}: voltage low-passed (zero phase)", tr["t"], tr["voltage_filtered"], color=f"C{i}",
                  width=1.3, style="-")]


def _inset(omega: float, zeta: float, start: float, decay_s: float | None) -> tuple[float, float] | None:
    """The first :data:`INSET_PERIODS` periods of mode 1 from ``start`` where the decay lasts longer than
    :data:`LONG_DECAY_PERIODS` periods (``None``: the decay is short or was not measured)."""
    window = oscillation_window(omega, zeta, INSET_PERIODS, start)
    period = (window[1] - window[0]) / INSET_PERIODS
    return window if decay_s is not None and decay_s > LONG_DECAY_PERIODS * period else None


def _loop_figure(p: dict[str, Any], lab: str, open_v: dict[str, Any] | None, law_v: dict[str, Any] | None) -> FigureOut:
    runs = {name: v for name, v in (("open loop (servo only)", open_v), (f"{p['target_zeta']:g} law", law_v))
            if v is not None}
    strain, q, volt, amps, tips = [], [], [], [], []
    for i, (name, v) in enumerate(runs.items()):
        tr = v["traces"]
        t = tr["t"]
        strain.append(Trace(name, t, tr["adc_strain_1"]))
        q.append(Trace(name, t, DEG * tr["q_r"]))
        volt += _voltage_traces(name, i, v)
        amps.append(Trace(name, t, tr["current"]))
        env = _envelope(v, t, 1e3)
        tip = Trace(name, t, 1e3 * tr["tip_deflection"], envelope=None if env is None else env[0],
                    envelope_label="" if env is None else f"± e^(−ζω(t − t_0)), ζ = {env[1]:.3g} (identified)")
        # empty traces (nothing drawn) keep each run's colour the same in every panel
        window = _inset(v["omega1_rad_s"], 0.0, v["excitation_end_s"], v.get("decay_s"))
        tips.append(Panel("tip w(L_f)", "mm", [Trace("", t, None)] * i + [tip], inset=window,
                          inset_label=f"first {INSET_PERIODS} periods of mode 1"))
    panels = [Panel(f"gauge at {GAUGE_FRACTIONS[0]:g} L_f (ADC)", "V", strain), *tips,
              Panel("joint angle q_r", "deg", q), Panel("motor voltage V", "V", volt),
              Panel("armature current i_a", "A", amps)]
    ts = next(iter(runs.values()))["sample_time_s"]
    fig = time_response_figure(
        panels, height_per_panel=1.6,
        title=f"{lab}: doublet of {p['doublet_rad']:g} rad, Ts = {1e3 * ts:g} ms (cf. Figs. 4–7)")
    corner = next(iter(runs.values()))["voltage_filter_rad_s"]
    zoomed = [name for (name, _v), panel in zip(runs.items(), tips, strict=True) if panel.inset is not None]
    inset = (f" The tip panels of the {' and the '.join(zoomed)} zoom, inset, on the first {INSET_PERIODS} periods "
             "of the locked first mode after the doublet (the decay lasts longer than "
             f"{LONG_DECAY_PERIODS:g} periods)." if zoomed else "")
    return FigureOut(
        "closed_loop", f"closed_loop_{''.join(c if c.isalnum() or c in '-_' else '_' for c in lab)}",
        f"{lab}, realistic loop: response to a joint-reference doublet of {p['doublet_rad']:g} rad "
        f"({p['doublet_width_s']:g} s per half), open loop (the servo holds the joint, cf. Figs. 4–5) and with the "
        f"paper's law for ζ = {p['target_zeta']:g} (Eq. 28 with joint regulation, cf. Figs. 6–7): the strain-gauge "
        "signal as read by the AD converter, the tip deflection (open loop, then the law) with the envelope of the "
        "identified damping, the joint angle, the motor voltage the amplifier applies (faint: as held each sample; "
        f"solid: low-passed forward and backward by a second-order Butterworth filter with its corner at "
        f"{num(corner, 'rad/s')}, no lag) and the armature current." + inset, fig)
