"""Study kind ``robustness``: Monte Carlo of every design over payload, stiffness, damping and motor parameters.

Each design method is tuned once on the nominal rig; its gains are then evaluated on
``samples`` rigs whose values are drawn uniformly within the relative ``spreads`` of the
nominal ones (:func:`fsms_design.robustness.monte_carlo`): the realised damping ratio in
the ideal-servo design model, in the continuous servo-loop model (DC motor and PID servo
designed on the nominal rig, so motor errors matter) and in the exact linear prediction of
the whole sampled loop on the sample's truth plant (``P`` beam modes, the rig's sensors and
the ``estimator`` designed on the nominal rig), and the peak joint angle after the rig's
pluck.  ``checks`` samples, spread evenly over the batches and drawn at random within each, are
simulated in the realistic nonlinear loop on their truth plant, started in the least-damped plant mode the prediction
names (:func:`~fsms_design.studies.kinds._mode_response.mode_response`), so the realised
rate checks the prediction.  The samples run in batches of ``batch`` as independent cases,
each with its own seeded generator, so the Monte Carlo is reproducible batch by batch and
moves to a cluster (``--scheduler``) unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...checks import MODE_COUNT, POSITIVE, ZETA, Check, Choice
from ...config import Rig
from ...controller import LinearLaw, design_servo
from ...design import METHODS, tune
from ...errors import ConfigError, InputError
from ...estimator import ESTIMATORS
from ...model import FsmsModel
from ...plots import distribution_figure
from ...robustness import (
    DEFAULT_SPREADS,
    LoopPredictor,
    check_spreads,
    evaluate,
    loop_metrics,
    monte_carlo,
    perturbed_rig,
)
from ...sim import servo_rate
from ...status import Status, Verdict, worst
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import DEG, REALISED_SHARE, check_params, distinct, finding, finite, num, slug
from ._mode_response import mode_response

LOOP_KEYS = {"ideal servo": "zeta_ideal", "servo loop": "zeta_servo", "sampled loop": "zeta_loop",
             "sampled loop, modelled modes": "zeta_loop_modelled"}
STABLE_KEYS = {"zeta_ideal": "stable_ideal", "zeta_servo": "stable_servo", "zeta_loop": "stable_loop",
               "zeta_loop_modelled": "stable_loop"}


def _designs(rig: Rig, n: int, methods: tuple[str, ...], zeta: float) -> dict[str, np.ndarray]:
    model = FsmsModel(rig, n)
    return {m: np.array(tune(model, m, zeta).K) for m in methods}


def batch_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One batch of the Monte Carlo: the nominal designs' gains on ``count`` sampled rigs, and the
    realistic-loop checks of ``checks`` of them."""
    rig: Rig = params["rig"]
    n = int(params["n"])
    designs = _designs(rig, n, tuple(params["methods"]), float(params["zeta"]))
    res = monte_carlo(rig, n, designs, int(params["count"]), rng, spreads=params["spreads"],
                      pluck=float(params["pluck_m"]), duration=float(params["duration_s"]),
                      estimator=params["estimator"])
    out = res.to_plain()
    picks = rng.choice(int(params["count"]), size=min(int(params["checks"]), int(params["count"])), replace=False)
    out["checks"] = [_check_sample(params, res, designs, int(i), rng) for i in np.sort(picks)]
    return out


def _check_sample(params: Mapping[str, Any], res: Any, designs: Mapping[str, np.ndarray], i: int,
                  rng: np.random.Generator) -> dict[str, Any]:
    """Sample ``i`` of a batch in the realistic nonlinear loop, per design: its least-damped plant mode's
    realised rate beside the loop prediction's."""
    rig: Rig = params["rig"]
    model = FsmsModel(rig, int(params["n"]))
    sampled = perturbed_rig(rig, res.keys, res.factors[i])
    predictor = LoopPredictor(model, params["estimator"])
    x_ref = np.zeros(2 * model.n + 2)
    per_design = {}
    for d, k in designs.items():
        pred = predictor(sampled, k)
        plain = {"plant_modes": pred.plant_modes, "mode": np.array([m.index for m in pred.modes]),
                 "omega": np.array([m.frequency_rad_s for m in pred.modes]),
                 "zeta": np.array([m.damping_ratio for m in pred.modes]),
                 "designed": np.array([m.designed for m in pred.modes])}
        mode = int(plain["mode"][int(np.argmin(plain["zeta"]))])
        seeds = tuple(int(x) for x in rng.integers(2**31, size=int(params["check_seeds"])))
        r = mode_response(model, LinearLaw(k, x_ref), params["estimator"], plain, mode,
                          duration=float(params["check_s"]), gauge_fraction=float(params["gauge_fraction"]),
                          seeds=seeds, plant_rig=sampled)
        per_design[d] = {key: v for key, v in r.items() if key not in ("t", "eta")}
    return {"index": i, "factors": np.array(res.factors[i]), "designs": per_design}


def nominal_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Every design on the nominal rig (the reference of the distributions)."""
    rig: Rig = params["rig"]
    n = int(params["n"])
    model = FsmsModel(rig, n)
    servo = design_servo(model, servo_rate(model, rig.control.sample_time)[0])
    predictor = LoopPredictor(model, params["estimator"])
    out = {}
    for m, k in _designs(rig, n, tuple(params["methods"]), float(params["zeta"])).items():
        out[m] = evaluate(model, k, servo, pluck=float(params["pluck_m"]), duration=float(params["duration_s"]))
        out[m].update(loop_metrics(predictor(rig, k)))
    out["plant_modes"] = predictor.plant_modes
    return out


def check_share(total: int, batches: int, b: int) -> int:
    """Realistic-loop checks of batch ``b``: ``total`` spread as evenly as integers allow over ``batches``."""
    return (b + 1) * total // batches - b * total // batches


def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {
        "modes": MODE_COUNT, "target_zeta": ZETA, "methods": distinct(METHODS), "pluck_mm": POSITIVE,
        "duration_s": POSITIVE, "samples": Check(low=1, integer=True),
        "batch": Check(low=1, high=10_000, integer=True), "estimator": Choice(tuple(ESTIMATORS)),
        "checks": Check(low=0, high=10_000, integer=True), "check_s": POSITIVE,
        "check_seeds": Check(low=1, high=100, integer=True), "gauge_fraction": Check(low=0.0, high=0.5, low_open=True)})
    for _label, rig in study.rigs:
        try:
            p["spreads"] = check_spreads(rig, p["spreads"])
        except InputError as exc:
            raise ConfigError("study.spreads", dict(p["spreads"]), f"rig keys with half-widths in [0, 1) ({exc})") \
                from None
    return p


@study_kind(
    "robustness",
    params={"modes": 2, "target_zeta": 0.05, "methods": list(METHODS), "samples": 1000, "batch": 25,
            "spreads": dict(DEFAULT_SPREADS), "pluck_mm": 20.0, "duration_s": 10.0, "estimator": "kalman",
            "checks": 8, "check_s": 4.0, "check_seeds": 2, "gauge_fraction": 0.1},
    figures=("zeta_distribution", "joint_distribution"),
    tables=("distribution", "joint", "sensitivity", "checks", "spreads"),
)
def robustness(study: Study) -> Plan:
    """Monte Carlo over payload, stiffness, damping and motor: distributions of realised ζ and peak joint angle."""
    p = _check(study)
    common = {"n": p["modes"], "zeta": p["target_zeta"], "methods": list(p["methods"]), "spreads": p["spreads"],
              "pluck_m": 1e-3 * p["pluck_mm"], "duration_s": p["duration_s"], "estimator": p["estimator"],
              "checks": p["checks"], "check_s": p["check_s"], "check_seeds": p["check_seeds"],
              "gauge_fraction": p["gauge_fraction"]}
    cases = []
    for label, rig in study.rigs:
        cases.append(Case(f"{label}/nominal", nominal_case, {"rig": rig, **common}))
        batches = -(-p["samples"] // p["batch"])
        for b, start in enumerate(range(0, p["samples"], p["batch"])):
            count = min(p["batch"], p["samples"] - start)
            checks = min(count, check_share(p["checks"], batches, b))
            cases.append(Case(f"{label}/batch={b:04d}", batch_case,
                              {"rig": rig, **common, "count": count, "checks": checks}))
    return Plan(tuple(cases), _assemble)


def _gather(label: str, p: Mapping[str, Any], out: Outcomes) -> dict[str, Any] | None:
    parts = [out.value(f"{label}/batch={b:04d}") for b in range(-(-p["samples"] // p["batch"]))]
    parts = [v for v in parts if v is not None]
    if not parts:
        return None
    metrics = {d: {k: np.concatenate([v["metrics"][d][k] for v in parts]) for k in parts[0]["metrics"][d]}
               for d in parts[0]["designs"]}
    return {"keys": parts[0]["keys"], "factors": np.vstack([v["factors"] for v in parts]), "metrics": metrics,
            "batches": len(parts), "checks": [(b, c) for b, v in enumerate(parts) for c in v.get("checks", [])]}


def _pct(v: np.ndarray, q: float) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if v.size else None


def sensitivity(factors: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slopes ``b`` of ``y ≈ b_0 + Σ_j b_j (f_j − 1)`` (finite ``y`` only); ``nan`` if underdetermined."""
    ok = np.isfinite(y)
    x = np.column_stack([np.ones(int(ok.sum())), factors[ok] - 1.0])
    if x.shape[0] <= x.shape[1]:
        return np.full(factors.shape[1], np.nan)
    coef, *_ = np.linalg.lstsq(x, y[ok], rcond=None)
    return coef[1:]


def claimed_modes(nominal: Mapping[str, Any] | None, target: float) -> tuple[int, ...]:
    """The beam modes (0-based, ascending frequency) a design claims to damp: those its nominal design-model
    loop brings near the target (at least :data:`~._common.REALISED_SHARE` of it; the one-actuator IMSC of
    unitau realises 0.985 of it on mode 1 through the joint coupling and leaves mode 2 near its open-loop
    0.007).  So IMSC claims mode 1 only and its other modes' open-loop damping is not held against it."""
    z = np.asarray((nominal or {}).get("zeta_ideal_modes", ()), float)
    return tuple(int(k) for k in np.flatnonzero(z >= REALISED_SHARE * target))


def claimed_zeta(m: Mapping[str, Any], key: str, modes: tuple[int, ...]) -> np.ndarray:
    """Per sample the least damping ratio over the claimed ``modes`` of ``key`` (``zeta_servo``, ``zeta_ideal``).

    The sampled loop on the truth plant (``zeta_loop``, ``zeta_loop_modelled``) has no per-mode record: its
    value is already the least over every plant mode (or every modelled one), which is what it claims.
    """
    if f"{key}_modes" not in m:
        return np.atleast_1d(np.asarray(m[key], float))
    zm = np.atleast_2d(np.asarray(m[f"{key}_modes"], float))
    if not modes:
        return np.full(zm.shape[0], np.nan)
    return np.min(zm[:, list(modes)], axis=1)


def _mode_text(modes: tuple[int, ...]) -> str:
    return ", ".join(str(k + 1) for k in modes) if modes else "none"


def robust_verdict(label: str, d: str, zc: np.ndarray, stable: np.ndarray, modes: tuple[int, ...],
                   target: float) -> Verdict:
    """The claim "keeps its damping over the sampled rigs" of one design, servo loop.

    ``target-missed`` if the nominal design claims no mode (:func:`claimed_modes`) or the 5th percentile of
    the claimed modes' least ζ is below :data:`~._common.REALISED_SHARE` of the target; ``unstable`` if a
    sampled loop is.
    """
    what = f"{label}, {d}"
    out = [Verdict(Status.OK)]
    if not modes:
        out.append(Verdict(Status.TARGET_MISSED, f"{what}: the nominal design reaches ζ = {target:g} on no mode"))
    p5 = _pct(zc, 5)
    if modes and (p5 is None or p5 < REALISED_SHARE * target):
        out.append(Verdict(Status.TARGET_MISSED, f"{what}: P5 of the claimed modes' ζ {num(p5)} is below "
                                                 f"{REALISED_SHARE:.0%} of the target {target:g}"))
    if np.mean(stable) < 1.0:
        out.append(Verdict(Status.UNSTABLE, f"{what}: {num(100 * (1 - float(np.mean(stable))))} % of the sampled "
                                            "servo loops are unstable"))
    return worst(out)


def _loop_verdict(label: str, d: str, m: Mapping[str, Any], order: int | None) -> Verdict:
    """The claim "stays stable on the truth plant" of one design: ``spillover-unstable`` if the sampled loop on
    some sampled rig's truth plant is unstable (a mode the design did not model, or one it did)."""
    if "stable_loop" not in m or np.mean(m["stable_loop"]) >= 1.0:
        return Verdict(Status.OK)
    return Verdict(Status.SPILLOVER_UNSTABLE, f"{label}, {d}: the sampled loop on the {order}-mode truth plant is "
                                              f"unstable on {num(100 * (1 - float(np.mean(m['stable_loop']))))} % "
                                              "of the sampled rigs")


def _design_rows(label: str, d: str, m: Mapping[str, np.ndarray], nd: Mapping[str, Any], p: Mapping[str, Any],
                 mc: Mapping[str, Any], orders: Mapping[str, int]) -> tuple[list, tuple, list]:
    """The ``distribution`` rows (one per loop), the ``joint`` row and the ``sensitivity`` rows of design ``d``."""
    z_t = p["target_zeta"]
    n_s = mc["factors"].shape[0]
    modes = mc["claimed"][d]
    dist_rows = []
    for loop, key in LOOP_KEYS.items():
        if key not in m:
            continue
        z = claimed_zeta(m, key, modes)
        nz = None if not nd or nd.get(key) is None else claimed_zeta(nd, key, modes)[0]
        claimed = _mode_text(modes) if f"{key}_modes" in m else "all"
        dist_rows.append((label, d, loop, orders[key], claimed, n_s, finite(nz), _pct(z, 5), _pct(z, 50),
                          _pct(z, 95), finite(np.nanmin(z)) if np.isfinite(z).any() else None,
                          float(np.mean(z >= z_t * (1 - 1e-9))), float(np.mean(m[STABLE_KEYS[key]]))))
    q = DEG * m["peak_joint_rad"]
    nq = nd.get("peak_joint_rad")
    joint_row = (label, d, n_s, None if nq is None else finite(DEG * nq), _pct(q, 50), _pct(q, 95),
                 finite(np.nanmax(q[np.isfinite(q)])) if np.isfinite(q).any() else None)
    slopes = sensitivity(mc["factors"], claimed_zeta(m, "zeta_servo", modes))
    sens_rows = [(label, d, key, p["spreads"][key], finite(b), finite(b * p["spreads"][key]))
                 for key, b in zip(mc["keys"], slopes, strict=True)]
    return dist_rows, joint_row, sens_rows


def _check_rows(label: str, mc: Mapping[str, Any], p: Mapping[str, Any]) -> list[tuple]:
    """One ``checks`` row per realistic-loop check and design."""
    rows = []
    for b, c in mc["checks"]:
        for d, r in c["designs"].items():
            rel = None if r["sigma_realised"] is None else r["sigma_realised"] / r["sigma_predicted"] - 1.0
            rows.append((label, d, b * p["batch"] + c["index"], r["plant_modes"], r["mode"],
                         "yes" if r["designed"] else "no", r["omega"], r["zeta_predicted"], r["zeta_realised"],
                         r["sigma_predicted"], r["sigma_realised"], r["sigma_se"], rel, r["status"], r["reason"]))
    return rows


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    rows: dict[str, list] = {k: [] for k in ("distribution", "joint", "sensitivity", "checks")}
    figures, findings, data = [], [], {}
    for label, _rig in study.rigs:
        mc = _gather(label, p, out)
        nom = out.value(f"{label}/nominal") or {}
        if mc is None:
            continue
        orders = {"zeta_ideal": p["modes"], "zeta_servo": p["modes"], "zeta_loop": nom.get("plant_modes"),
                  "zeta_loop_modelled": nom.get("plant_modes")}
        mc["claimed"] = {d: claimed_modes(nom.get(d), p["target_zeta"]) for d in mc["metrics"]}
        for d, m in mc["metrics"].items():
            dist_rows, joint_row, sens_rows = _design_rows(label, d, m, nom.get(d, {}), p, mc, orders)
            rows["distribution"] += dist_rows
            rows["joint"].append(joint_row)
            rows["sensitivity"] += sens_rows
            modes = mc["claimed"][d]
            data[f"{label}/{d}"] = {"claimed_modes": [k + 1 for k in modes],
                                    "zeta_servo_p5": _pct(claimed_zeta(m, "zeta_servo", modes), 5),
                                    "zeta_ideal_p5": _pct(claimed_zeta(m, "zeta_ideal", modes), 5),
                                    "zeta_loop_p5": _pct(m["zeta_loop"], 5) if "zeta_loop" in m else None,
                                    "peak_joint_deg_p95": _pct(DEG * m["peak_joint_rad"], 95),
                                    "samples": mc["factors"].shape[0], "plant_modes": nom.get("plant_modes")}
        rows["checks"] += _check_rows(label, mc, p)
        findings += _findings(label, p, mc, nom)
        figures += _figures(study, p, label, mc)
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings), tables=_tables(study, p, rows),
                       figures=tuple(figures), data=data)


def _tables(study: Study, p: Mapping[str, Any], rows: Mapping[str, list]) -> tuple[Table, ...]:
    z_t = p["target_zeta"]
    tables = []
    if study.wants_table("distribution"):
        tables.append(Table(
            "distribution", f"Realised damping ratio over the sampled rigs (target ζ = {z_t:g}) in each loop, with "
            "the plant order it evaluates: in the design-model loops the least over the modes each design claims "
            "(those its nominal design brings to the target), in the sampled loop on the truth plant the least "
            f"over every beam mode ({p['estimator']} estimator; its modelled modes alone in the next row); nominal "
            "value, percentiles, minimum, the fraction that keeps the target and the stable fraction",
            ("rig", "design", "loop", "plant modes", "claimed modes", "samples", "nominal ζ", "P5", "P50", "P95",
             "min", "fraction ≥ target", "fraction stable"),
            ("", "", "", "1", "", "1", "1", "1", "1", "1", "1", "1", "1"), tuple(rows["distribution"])))
    if study.wants_table("joint"):
        tables.append(Table(
            "joint", f"Peak joint angle after a {p['pluck_mm']:g} mm pluck, servo loop",
            ("rig", "design", "samples", "nominal", "P50", "P95", "max"), ("", "", "1", "deg", "deg", "deg", "deg"),
            tuple(rows["joint"])))
    if study.wants_table("sensitivity"):
        tables.append(Table(
            "sensitivity", "Which parameter moves the realised damping (servo loop): least-squares slope of ζ against "
            "the relative change of each parameter, and the change over its half-range",
            ("rig", "design", "parameter", "spread ±", "dζ per 100 %", "Δζ over the spread"),
            ("", "", "", "1", "1", "1"), tuple(rows["sensitivity"])))
    if study.wants_table("checks"):
        tables.append(Table(
            "checks", f"{p['checks']} sample(s), spread over the batches and drawn at random within each, in the "
            "realistic nonlinear loop on their truth plant: the least-damped plant mode of the sampled-loop "
            "prediction, started in its shape; "
            f"predicted and realised rate σ (mean over {p['check_seeds']} noise seed(s), standard error)",
            ("rig", "design", "sample", "plant modes", "mode", "modelled", "ω", "ζ predicted", "ζ realised",
             "σ predicted", "σ realised", "σ standard error", "σ relative error", "status", "reason"),
            ("", "", "1", "1", "1", "", "rad/s", "1", "1", "1/s", "1/s", "1/s", "1", "", ""),
            tuple(rows["checks"]),
            note="Status ok within 5 % of the predicted rate or 3 standard errors (method-comparison study)."))
    if study.wants_table("spreads"):
        tables.append(Table("spreads", "Sampled parameters: uniform within ± the relative half-width of the nominal "
                            "value (the back-emf constant follows the torque constant)",
                            ("parameter", "half-width"), ("", "1"), tuple((k, v) for k, v in p["spreads"].items())))
    return tuple(tables)


def _figures(study: Study, p: Mapping[str, Any], label: str, mc: Mapping[str, Any]) -> list[FigureOut]:
    figs = []
    s = slug(label)
    n_s = mc["factors"].shape[0]
    if study.wants_figure("zeta_distribution"):
        for loop, key in LOOP_KEYS.items():
            samples = {f"{d} (claimed modes: {_mode_text(mc['claimed'][d])})": claimed_zeta(m, key, mc["claimed"][d])
                       for d, m in mc["metrics"].items()}
            figs.append(FigureOut(
                "zeta_distribution", f"zeta_distribution_{s}_{key}",
                f"{label}: empirical distribution of the realised damping ratio (the least over the modes each design "
                f"claims) over {n_s} sampled rigs, {loop} (ticks: 5 %, 50 %, 95 %; dashed: the target).",
                distribution_figure(samples, xlabel="realised damping ratio ζ [1]", reference=p["target_zeta"],
                                    title=f"{label}: realised ζ, {loop}, {n_s} samples")))
    if study.wants_figure("joint_distribution"):
        samples = {d: DEG * m["peak_joint_rad"] for d, m in mc["metrics"].items()}
        figs.append(FigureOut(
            "joint_distribution", f"joint_distribution_{s}",
            f"{label}: empirical distribution of the peak joint angle after a {p['pluck_mm']:g} mm pluck (servo "
            f"loop) over {n_s} sampled rigs.",
            distribution_figure(samples, xlabel="peak joint angle |q_r| [deg]",
                                title=f"{label}: peak joint angle, {n_s} samples")))
    return figs


def _findings(label: str, p: Mapping[str, Any], mc: Mapping[str, Any], nom: Mapping[str, Any]) -> list[Finding]:
    """Per design: the claimed modes' servo-loop ζ percentiles and the sampled loop on the truth plant, with the
    robustness claims' status."""
    out = []
    for d, m in mc["metrics"].items():
        modes = mc["claimed"][d]
        zc = claimed_zeta(m, "zeta_servo", modes)
        slopes = sensitivity(mc["factors"], zc)
        spread = np.array([p["spreads"][k] for k in mc["keys"]])
        j = int(np.nanargmax(np.abs(slopes * spread))) if np.isfinite(slopes).any() else 0
        nz = claimed_zeta(nom[d], "zeta_servo", modes)[0] if nom.get(d) else None
        loop = ""
        if "zeta_loop" in m:
            zl = m["zeta_loop"]
            loop = (f"; on the {nom.get('plant_modes')}-mode truth plant (sampled-loop prediction): least ζ P5/P50 = "
                    f"{num(_pct(zl, 5))}/{num(_pct(zl, 50))} "
                    f"(the nominal rig's {num(finite(nom.get(d, {}).get('zeta_loop')))}"
                    f"), {num(100 * float(np.mean(m['stable_loop'])))} % stable")
        text = (f"{label}, {d} (claimed modes: {_mode_text(modes)}): servo-loop ζ P5/P50/P95 = {num(_pct(zc, 5))}/"
                f"{num(_pct(zc, 50))}/{num(_pct(zc, 95))} (nominal ζ {num(finite(nz))}); "
                f"{num(100 * float(np.mean(zc >= p['target_zeta'] * (1 - 1e-9))))} % ≥ target; most sensitive to "
                f"{mc['keys'][j]} (Δζ {num(finite(slopes[j] * spread[j]))} over ±{spread[j]:g}){loop}; peak joint "
                f"angle P95 {num(_pct(DEG * m['peak_joint_rad'], 95), 'deg')}.")
        out.append(finding(text, [robust_verdict(label, d, zc, m["stable_servo"], modes, p["target_zeta"]),
                                  _loop_verdict(label, d, m, nom.get("plant_modes"))]))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    mc = _gather(label, p, out)
    if mc is None:
        return "no batch completed"
    nom = out.value(f"{label}/nominal") or {}
    n_s = mc["factors"].shape[0]
    order = nom.get("plant_modes")
    parts = []
    for d, m in mc["metrics"].items():
        modes = claimed_modes(nom.get(d), p["target_zeta"])
        zc = claimed_zeta(m, "zeta_servo", modes)
        loop = (f"; sampled loop on the {order}-mode truth plant {num(_pct(m['zeta_loop'], 5))}, "
                f"{num(100 * float(np.mean(m['stable_loop'])))} % stable" if "zeta_loop" in m else "")
        parts.append(f"{d} (claimed modes: {_mode_text(modes)}) {num(_pct(zc, 5))} "
                     f"({num(100 * float(np.mean(zc >= p['target_zeta'] * (1 - 1e-9))))} % ≥ target{loop})")
    checks = [r["status"] for _, c in mc["checks"] for r in c["designs"].values()]
    agree = f"; realistic-loop checks: {checks.count('ok')} of {len(checks)} at the predicted rate" if checks else ""
    return (f"{label}, {n_s} samples, target ζ = {p['target_zeta']:g}: P5 of the servo-loop ζ on the claimed modes "
            + ", ".join(parts) + agree)
