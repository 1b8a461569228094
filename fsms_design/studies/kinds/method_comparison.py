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

import math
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
from ...plant import DisturbanceSpec
from ...plots import Panel, Trace, pole_chart, time_response_figure
from ...prediction import LoopPrediction, predict_loop
from ...sensors import SensorSuite
from ...sim import SimulationSpec, simulate
from ...status import Status, Verdict
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import (
    check_params,
    decimate,
    design_plain,
    design_verdict,
    distinct,
    finding,
    finite,
    num,
    panel_lines_figure,
    slug,
)

#: The fit of a response starts after the estimator's start-up transient and ends when the mode's
#: envelope has fallen to this fraction of its start (below it the sensor noise and the quantisation
#: floor take over) or grown ``GROWTH_END`` times (further on, the joint's motion leaves the linear range).
START_S, DECAY_END, GROWTH_END = 0.02, 0.3, 10.0
#: Fewest samples a fit takes, and how far a fast decay is followed to get them.
MIN_FIT, DEEP_DECAY_END = 20, 0.03
#: Periods of the mode the demodulating average spans: it rejects the other modes (the nearest on
#: the default rig is a third of the mode's frequency away, attenuated below 1/20).
DEMOD_PERIODS = 8
#: Realised rate within this relative distance of the predicted one, or within ``SE_BOUND``
#: standard errors of the mean over the noise seeds, the response agrees.  With the noise and the
#: converters' rounding in the loop, one run of a mode damped at ζ ≈ 0.003 on ``unitau`` misses
#: its rate by 7 % rms over noise seeds (measured, 10 seeds on each of four designs, up to 19 %):
#: the rounding is not cancelled by subtracting the same-noise run from rest, and drives the
#: lightly damped mode.  The mean over the seeds and its standard error say how far off it is.
RATE_TOLERANCE, SE_BOUND = 0.05, 3.0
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


def demodulated_envelope(t: np.ndarray, eta: np.ndarray, omega: float,
                         periods: int = DEMOD_PERIODS) -> tuple[np.ndarray, np.ndarray]:
    """Envelope of the component of ``eta`` at ``omega``: ``2 |mean(η e^{−iωt})|`` over ``periods`` periods.

    A complex demodulation (a moving average of ``η e^{−iωt}``): a lightly damped mode
    ``A e^{σt} cos(ωt + φ)`` gives ``A e^{σt}`` (to ``O(σ T)`` of the window ``T``), components at
    other frequencies ``ω'`` fall as ``1 / (|ω − ω'| T / 2)``.  Returns the window centres and the
    envelope.
    """
    dt = float(t[1] - t[0])
    width = max(1, round(periods * 2.0 * np.pi / omega / dt))
    if width >= t.size:
        return t[:0], eta[:0]
    box = np.full(width, 1.0 / width)
    env = 2.0 * np.abs(np.convolve(eta * np.exp(-1j * omega * t), box, mode="valid"))
    return np.convolve(t, box, mode="valid"), env


def modal_rate(t: np.ndarray, env: np.ndarray, end: int) -> tuple[float | None, int]:
    """Log-linear slope [1/s] of ``env`` from :data:`START_S` to the first of ``end``, decay to
    :data:`DECAY_END` or growth to :data:`GROWTH_END` of its start, and the samples fitted.

    A fast-decaying mode that gives fewer than :data:`MIN_FIT` samples so is fitted on to
    :data:`DEEP_DECAY_END` (a few samples per e-fold at the controller's rate)."""
    if env.size == 0 or env[0] <= 0.0:
        return None, 0
    keep = np.zeros(0, int)
    for decay_end in (DECAY_END, DEEP_DECAY_END):
        stop = np.flatnonzero((env < decay_end * env[0]) | (env > GROWTH_END * env[0]))
        last = min(end, int(stop[0]) if stop.size else env.size)
        keep = np.flatnonzero(t[:last] > START_S)
        if keep.size >= MIN_FIT:
            return float(np.polyfit(t[keep], np.log(env[keep]), 1)[0]), int(keep.size)
    return None, int(keep.size)


def start_amplitude(plant: FsmsModel, mode: int, gauge_fraction: float, growing: bool) -> float:
    """Coefficient of the locked shape of ``mode`` whose largest gauge reading is ``gauge_fraction`` of
    the AD converter's range (a third of that for a mode predicted to grow: it is fitted until it has
    grown :data:`GROWTH_END` times, still well inside the converter's range and the joint's linear
    range; a smaller start would begin in the converters' rounding)."""
    suite = SensorSuite(plant)
    shape = plant.locked_modes[1][:, mode - 1]
    volts = float(np.max(np.abs(suite.gains[2] * suite.strain_matrix @ shape)))
    return gauge_fraction * plant.rig.sensors.adc_range / volts * (0.3 if growing else 1.0)


def _limit_index(r: Any, rig: Rig) -> int | None:
    """First sample at a limit (acceleration demand or amplifier voltage), ``None`` if none."""
    at_limit = np.abs(r.u) >= rig.servo.acceleration_limit
    if r.has("voltage"):
        at_limit |= np.abs(r.column("voltage")) >= 0.999 * rig.motor.voltage_limit
    hit = np.flatnonzero(at_limit)
    return int(hit[0]) if hit.size else None


def response_duration(omega: float, sigma: float, cap: float) -> float:
    """Length [s] of a run that covers the fit: :data:`START_S`, the demodulating window and 1.5 times
    the time to decay to :data:`DEEP_DECAY_END` (or grow :data:`GROWTH_END` times) at rate ``sigma``; at
    most ``cap``."""
    span = math.log(GROWTH_END if sigma > 0 else 1.0 / DEEP_DECAY_END) / max(abs(sigma), 1e-12)
    return min(cap, START_S + DEMOD_PERIODS * 2.0 * math.pi / omega + 1.5 * span)


def _initial_response(model: FsmsModel, law: Any, estimator: str, plant: FsmsModel, x0: np.ndarray,
                      duration: float, seed: int) -> tuple[Any, np.ndarray]:
    """The realistic run from ``x0`` and its state minus that of the same run (same noise) from rest.

    The difference is the loop's response to the initial state alone: exact for the linear loop, so
    the fit does not see the noise-driven motion of a lightly damped mode (the converters' rounding
    is the remaining nonlinearity)."""
    runs = [simulate(SimulationSpec(model, law, estimator=estimator, duration=duration, plant_modes=plant.n,
                                    disturbance=DisturbanceSpec("none"), initial_state=x, seed=seed,
                                    plant_rig=None if plant.rig == model.rig else plant.rig))
            for x in (x0, np.zeros_like(x0))]
    return runs[0], runs[0].x - runs[1].x


def _fit_run(model: FsmsModel, law: Any, estimator: str, plant: FsmsModel, x0: np.ndarray, mode: int,
             omega: float, duration: float, seed: int) -> tuple[float | None, int, Any, np.ndarray, int | None]:
    """One seed: the realised rate, samples fitted, the run, ``η`` of the response and the first limit."""
    r, dx = _initial_response(model, law, estimator, plant, x0, duration, seed)
    p = plant.n
    proj = (plant.locked_modes[1].T @ plant.M_ff_locked)[mode - 1]
    eta = dx[:, 1 : p + 1] @ proj
    tc, env = demodulated_envelope(r.t, eta, omega)
    hit = _limit_index(r, model.rig)
    rate, fitted = modal_rate(tc, env, env.size if hit is None else int(np.searchsorted(tc, r.t[hit])))
    return rate, fitted, r, eta, hit


def mode_response(model: FsmsModel, law: Any, estimator: str, pred: Mapping[str, Any], mode: int, *,
                  duration: float, gauge_fraction: float, seeds: tuple[int, ...], plant_rig: Rig | None = None,
                  max_points: int = 1500) -> dict[str, Any]:
    """The realistic nonlinear loop started at rest in plant mode ``mode``'s locked shape; its realised rate.

    For each noise seed the modal coordinate ``η = φ_kᵀ M q_f`` of the response to the initial
    state (:func:`_initial_response`) is demodulated at the predicted frequency
    (:func:`demodulated_envelope`); the log-linear slope of its envelope (:func:`modal_rate`,
    up to the first sample at a limit) is that run's rate.  Their mean and standard error are
    set beside the predicted ``σ = −ζ ω``; the first seed's ``η`` is kept for the figure.  ``pred``
    holds the loop prediction's ``plant_modes`` and per-mode ``mode``, ``omega``, ``zeta`` and
    ``designed``; ``plant_rig`` is the truth plant's rig (default the design's); the run lasts
    :func:`response_duration` with ``duration`` as the cap.
    """
    p = int(pred["plant_modes"])
    plant = FsmsModel(model.rig if plant_rig is None else plant_rig, p)
    j = list(pred["mode"]).index(mode)
    omega, zeta = float(pred["omega"][j]), float(pred["zeta"][j])
    sigma = -zeta * omega
    x0 = np.zeros(2 * p + 2)
    x0[1 : p + 1] = start_amplitude(plant, mode, gauge_fraction, sigma >= 0) * plant.locked_modes[1][:, mode - 1]
    duration = response_duration(omega, sigma, duration)
    fits = [_fit_run(model, law, estimator, plant, x0, mode, omega, duration, s) for s in seeds]
    rates = np.array([f[0] for f in fits if f[0] is not None])
    rate = float(np.mean(rates)) if rates.size == len(fits) else None
    se = float(np.std(rates, ddof=1) / np.sqrt(rates.size)) if rate is not None and rates.size > 1 else None
    bad = next((f[2] for f in fits if f[2].status is not Status.OK), fits[0][2])
    status, reason = _rate_status(rate, se, sigma, min(f[1] for f in fits), bad)
    r, eta = fits[0][2], fits[0][3]
    sl = decimate(r.t, max_points)
    return {"estimator": estimator, "mode": mode, "designed": bool(pred["designed"][j]), "omega": omega,
            "zeta_predicted": zeta, "sigma_predicted": sigma, "sigma_realised": rate, "sigma_se": se,
            "seeds": len(seeds), "zeta_realised": None if rate is None else -rate / omega,
            "samples_fitted": min(f[1] for f in fits), "start_tip_m": float(abs(plant.tip @ x0[1 : p + 1])),
            "limited": any(f[4] is not None for f in fits), "sim_status": bad.status.value,
            "status": status.value, "reason": reason, "plant_modes": int(r.info["plant_modes"]),
            "t": np.array(r.t[sl]), "eta": np.array(eta[sl] / eta[0])}


def _rate_status(rate: float | None, se: float | None, sigma: float, fitted: int, r: Any) -> tuple[Status, str]:
    """``ok`` within :data:`RATE_TOLERANCE` or :data:`SE_BOUND` standard errors, ``warning`` outside,
    ``fit-poor`` without a fit; a run that did not end ``ok`` gives its own status."""
    if r.status is not Status.OK:
        return r.status, r.message
    if rate is None:
        return Status.FIT_POOR, f"only {fitted} samples in the fit window"
    if abs(rate - sigma) <= max(RATE_TOLERANCE * abs(sigma), SE_BOUND * (se or 0.0)):
        return Status.OK, ""
    spread = "" if se is None else f" ± {se:.2g} (standard error)"
    return Status.WARNING, f"realised rate {rate:.4g}{spread} 1/s vs predicted {sigma:.4g} 1/s"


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

