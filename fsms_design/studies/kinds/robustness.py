"""Study kind ``robustness``: Monte Carlo of every design over payload, stiffness, damping and motor parameters.

Each design method is tuned once on the nominal rig; its gains are then evaluated on
``samples`` rigs whose values are drawn uniformly within the relative ``spreads`` of the
nominal ones (:func:`fsms_design.robustness.monte_carlo`): the realised damping ratio in
the ideal-servo design model and in the continuous servo-loop model (DC motor and PID
servo designed on the nominal rig, so motor errors matter), and the peak joint angle after
the rig's pluck.  The samples run in batches of ``batch`` as independent cases, each with
its own seeded generator, so the Monte Carlo is reproducible batch by batch and moves to a
cluster (``--scheduler``) unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...checks import MODE_COUNT, POSITIVE, ZETA, Check
from ...config import Rig
from ...controller import design_servo
from ...design import METHODS, tune
from ...errors import ConfigError, InputError
from ...model import FsmsModel
from ...plots import distribution_figure
from ...robustness import DEFAULT_SPREADS, check_spreads, evaluate, monte_carlo
from ...sim import servo_rate
from ...status import Status, Verdict, worst
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import DEG, REALISED_SHARE, check_params, distinct, finding, finite, num, slug

LOOP_KEYS = {"ideal servo": "zeta_ideal", "servo loop": "zeta_servo"}


def _designs(rig: Rig, n: int, methods: tuple[str, ...], zeta: float) -> dict[str, np.ndarray]:
    model = FsmsModel(rig, n)
    return {m: np.array(tune(model, m, zeta).K) for m in methods}


def batch_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One batch of the Monte Carlo: the nominal designs' gains on ``count`` sampled rigs."""
    rig: Rig = params["rig"]
    n = int(params["n"])
    designs = _designs(rig, n, tuple(params["methods"]), float(params["zeta"]))
    res = monte_carlo(rig, n, designs, int(params["count"]), rng, spreads=params["spreads"],
                      pluck=float(params["pluck_m"]), duration=float(params["duration_s"]))
    return res.to_plain()


def nominal_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Every design on the nominal rig (the reference of the distributions)."""
    rig: Rig = params["rig"]
    n = int(params["n"])
    model = FsmsModel(rig, n)
    servo = design_servo(model, servo_rate(model, rig.control.sample_time)[0])
    out = {}
    for m, k in _designs(rig, n, tuple(params["methods"]), float(params["zeta"])).items():
        out[m] = evaluate(model, k, servo, pluck=float(params["pluck_m"]), duration=float(params["duration_s"]))
    return out


def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {
        "modes": MODE_COUNT, "target_zeta": ZETA, "methods": distinct(METHODS), "pluck_mm": POSITIVE,
        "duration_s": POSITIVE, "samples": Check(low=1, integer=True),
        "batch": Check(low=1, high=10_000, integer=True)})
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
            "spreads": dict(DEFAULT_SPREADS), "pluck_mm": 20.0, "duration_s": 10.0},
    figures=("zeta_distribution", "joint_distribution"),
    tables=("distribution", "joint", "sensitivity", "spreads"),
)
def robustness(study: Study) -> Plan:
    """Monte Carlo over payload, stiffness, damping and motor: distributions of realised ζ and peak joint angle."""
    p = _check(study)
    common = {"n": p["modes"], "zeta": p["target_zeta"], "methods": list(p["methods"]), "spreads": p["spreads"],
              "pluck_m": 1e-3 * p["pluck_mm"], "duration_s": p["duration_s"]}
    cases = []
    for label, rig in study.rigs:
        cases.append(Case(f"{label}/nominal", nominal_case, {"rig": rig, **common}))
        for b, start in enumerate(range(0, p["samples"], p["batch"])):
            count = min(p["batch"], p["samples"] - start)
            cases.append(Case(f"{label}/batch={b:04d}", batch_case, {"rig": rig, "count": count, **common}))
    return Plan(tuple(cases), _assemble)


def _gather(label: str, p: Mapping[str, Any], out: Outcomes) -> dict[str, Any] | None:
    parts = [out.value(f"{label}/batch={b:04d}") for b in range(-(-p["samples"] // p["batch"]))]
    parts = [v for v in parts if v is not None]
    if not parts:
        return None
    metrics = {d: {k: np.concatenate([v["metrics"][d][k] for v in parts]) for k in parts[0]["metrics"][d]}
               for d in parts[0]["designs"]}
    return {"keys": parts[0]["keys"], "factors": np.vstack([v["factors"] for v in parts]), "metrics": metrics,
            "batches": len(parts)}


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
    """Per sample the least damping ratio over the claimed ``modes`` of ``key`` (``zeta_servo``, ``zeta_ideal``)."""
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


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    z_t = p["target_zeta"]
    dist_rows, joint_rows, sens_rows, figures, findings = [], [], [], [], []
    data: dict[str, Any] = {}
    for label, _rig in study.rigs:
        mc = _gather(label, p, out)
        nom = out.value(f"{label}/nominal") or {}
        if mc is None:
            continue
        n_s = mc["factors"].shape[0]
        mc["claimed"] = {d: claimed_modes(nom.get(d), z_t) for d in mc["metrics"]}
        for d, m in mc["metrics"].items():
            nd = nom.get(d, {})
            modes = mc["claimed"][d]
            for loop, key in LOOP_KEYS.items():
                z = claimed_zeta(m, key, modes)
                nz = claimed_zeta(nd, key, modes)[0] if nd else None
                stable = m["stable_ideal" if key == "zeta_ideal" else "stable_servo"]
                dist_rows.append((label, d, loop, _mode_text(modes), n_s, finite(nz), _pct(z, 5), _pct(z, 50),
                                  _pct(z, 95), finite(np.nanmin(z)) if np.isfinite(z).any() else None,
                                  float(np.mean(z >= z_t * (1 - 1e-9))), float(np.mean(stable))))
            q = DEG * m["peak_joint_rad"]
            nq = nd.get("peak_joint_rad")
            joint_rows.append((label, d, n_s, None if nq is None else finite(DEG * nq), _pct(q, 50), _pct(q, 95),
                               finite(np.nanmax(q[np.isfinite(q)])) if np.isfinite(q).any() else None))
            slopes = sensitivity(mc["factors"], claimed_zeta(m, "zeta_servo", modes))
            for key, b in zip(mc["keys"], slopes, strict=True):
                sens_rows.append((label, d, key, p["spreads"][key], finite(b), finite(b * p["spreads"][key])))
            data[f"{label}/{d}"] = {"claimed_modes": [k + 1 for k in modes],
                                    "zeta_servo_p5": _pct(claimed_zeta(m, "zeta_servo", modes), 5),
                                    "zeta_ideal_p5": _pct(claimed_zeta(m, "zeta_ideal", modes), 5),
                                    "peak_joint_deg_p95": _pct(q, 95), "samples": n_s}
        findings += _findings(label, p, mc, nom)
        figures += _figures(study, p, label, mc)
    tables = _tables(study, p, dist_rows, joint_rows, sens_rows)
    summary = _summary(study, p, out)
    return StudyResult(summary=summary, findings=tuple(findings), tables=tuple(tables), figures=tuple(figures),
                       data=data)


def _tables(study: Study, p: Mapping[str, Any], dist_rows: list[tuple], joint_rows: list[tuple],
            sens_rows: list[tuple]) -> list[Table]:
    z_t = p["target_zeta"]
    tables = []
    if study.wants_table("distribution"):
        tables.append(Table(
            "distribution", f"Realised damping ratio over the sampled rigs (target ζ = {z_t:g}), the least over the "
            "modes each design claims (those its nominal design brings to the target): nominal value, percentiles, "
            "minimum, the fraction that keeps the target and the stable fraction",
            ("rig", "design", "loop", "claimed modes", "samples", "nominal ζ", "P5", "P50", "P95", "min",
             "fraction ≥ target", "fraction stable"), ("", "", "", "", "1", "1", "1", "1", "1", "1", "1", "1"),
            tuple(dist_rows)))
    if study.wants_table("joint"):
        tables.append(Table(
            "joint", f"Peak joint angle after a {p['pluck_mm']:g} mm pluck, servo loop",
            ("rig", "design", "samples", "nominal", "P50", "P95", "max"), ("", "", "1", "deg", "deg", "deg", "deg"),
            tuple(joint_rows)))
    if study.wants_table("sensitivity"):
        tables.append(Table(
            "sensitivity", "Which parameter moves the realised damping (servo loop): least-squares slope of ζ against "
            "the relative change of each parameter, and the change over its half-range",
            ("rig", "design", "parameter", "spread ±", "dζ per 100 %", "Δζ over the spread"),
            ("", "", "", "1", "1", "1"), tuple(sens_rows)))
    if study.wants_table("spreads"):
        tables.append(Table("spreads", "Sampled parameters: uniform within ± the relative half-width of the nominal "
                            "value (the back-emf constant follows the torque constant)",
                            ("parameter", "half-width"), ("", "1"), tuple((k, v) for k, v in p["spreads"].items())))
    return tables


def _figures(study: Study, p: Mapping[str, Any], label: str, mc: Mapping[str, Any]) -> list[FigureOut]:
    figs = []
    s = slug(label)
    n_s = mc["factors"].shape[0]
    if study.wants_figure("zeta_distribution"):
        for loop, key in LOOP_KEYS.items():
            samples = {f"{d} (mode {_mode_text(mc['claimed'][d])})": claimed_zeta(m, key, mc["claimed"][d])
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
    """Per design: the claimed modes' servo-loop ζ percentiles with the robustness claim's status."""
    out = []
    for d, m in mc["metrics"].items():
        modes = mc["claimed"][d]
        zc = claimed_zeta(m, "zeta_servo", modes)
        slopes = sensitivity(mc["factors"], zc)
        spread = np.array([p["spreads"][k] for k in mc["keys"]])
        j = int(np.nanargmax(np.abs(slopes * spread))) if np.isfinite(slopes).any() else 0
        nz = claimed_zeta(nom[d], "zeta_servo", modes)[0] if nom.get(d) else None
        text = (f"{label}, {d} (claims mode {_mode_text(modes)}): servo-loop ζ P5/P50/P95 = {num(_pct(zc, 5))}/"
                f"{num(_pct(zc, 50))}/{num(_pct(zc, 95))} (nominal ζ {num(finite(nz))}); "
                f"{num(100 * float(np.mean(zc >= p['target_zeta'] * (1 - 1e-9))))} % ≥ target; most sensitive to "
                f"{mc['keys'][j]} (Δζ {num(finite(slopes[j] * spread[j]))} over ±{spread[j]:g}); peak joint angle "
                f"P95 {num(_pct(DEG * m['peak_joint_rad'], 95), 'deg')}.")
        out.append(finding(text, [robust_verdict(label, d, zc, m["stable_servo"], modes, p["target_zeta"])]))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    mc = _gather(label, p, out)
    if mc is None:
        return "no batch completed"
    nom = out.value(f"{label}/nominal") or {}
    n_s = mc["factors"].shape[0]
    parts = []
    for d, m in mc["metrics"].items():
        modes = claimed_modes(nom.get(d), p["target_zeta"])
        zc = claimed_zeta(m, "zeta_servo", modes)
        parts.append(f"{d} (mode {_mode_text(modes)}) {num(_pct(zc, 5))} "
                     f"({num(100 * float(np.mean(zc >= p['target_zeta'] * (1 - 1e-9))))} % ≥ target)")
    return (f"{label}, {n_s} samples, target ζ = {p['target_zeta']:g}: P5 of the servo-loop ζ on the claimed modes "
            + ", ".join(parts))
