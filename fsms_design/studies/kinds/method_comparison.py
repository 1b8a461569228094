"""Study kind ``method-comparison``: IMSC, pole placement, LQR and LMI for n = 1..max_modes, with spillover.

Every method of :func:`fsms_design.design.tune` designs for the same damping target on the
design model with ``n`` assumed modes; the report shows the *realised* closed-loop poles
(recomputed from ``K``, docs/model.rst item 5), margins and the joint motion per millimetre of pluck.

Spillover: a design with ``n`` modes sees only ``q_f1..q_fn``.  Its gain row is evaluated on
the design model with ``N = eval_modes > n`` assumed modes (the assumed-mode bases are nested,
so the first ``n`` coordinates mean the same in both) by padding ``K`` with zeros for the
extra coordinates, ``K_N = [K_qr, K_qf, 0, K_dqr, K_dqf, 0]``; the eigenvalues of
``A_N − B_N K_N`` show how the unmodelled modes fare (their damping, and whether the loop
stays stable).  The controller then reads the first ``n`` coefficients of the larger
expansion; the assumed-mode functions of Eq. 2 are not orthogonal, so these are not the
coefficients of the best ``n``-term fit, and the modelled modes move too (mode 1 of an
``n = 3`` placement lands at ζ ≈ 0.043 instead of 0.05 on the default rig).  Two kinds of
spillover appear: IMSC's Eq. 28 realises only the part of its
modal law along ``M_fr`` (so even its modelled modes 2..n keep about their open-loop
damping), and every design moves the modes it does not model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...checks import MODE_COUNT, ZETA, Check, check_value
from ...config import MAX_MODES, Rig
from ...design import METHODS, DesignOptions, tune
from ...design.analysis import prepare, split_modes
from ...model import FsmsModel
from ...plots import line_figure, pole_chart
from ...status import Status, Verdict
from ..core import Case, FigureOut, Finding, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import check_params, design_plain, design_verdict, distinct, finding, finite, num, slug


def pad_gain(K: np.ndarray, n: int, big: int) -> np.ndarray:
    """A gain row of ``n`` modes as a row of ``big >= n`` modes: zeros on the extra modal coordinates."""
    K = np.asarray(K, float).ravel()
    z = np.zeros(big - n)
    return np.r_[K[0], K[1 : n + 1], z, K[n + 1], K[n + 2 :], z]


def method_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One design (method, n) and its gains evaluated on the ``eval_modes`` model (spillover)."""
    rig: Rig = params["rig"]
    n, big = int(params["n"]), int(params["eval_modes"])
    design = tune(FsmsModel(rig, n), params["method"], float(params["zeta"]))
    dm = prepare(FsmsModel(rig, big), 0.0, DesignOptions())
    k_big = pad_gain(design.K, n, big)
    split = split_modes(dm, k_big)
    eig = np.linalg.eigvals(dm.A - dm.B @ k_big[None, :])
    return {"design": design_plain(design), "eval_modes": big, "omega_open": np.array(dm.omega),
            "zeta_open": np.array(dm.zeta0), "eval_eigenvalues": eig, "eval_zeta": np.array(split.damping_ratios),
            "eval_omega": np.array(split.frequencies_rad_s), "eval_max_real": float(np.max(eig.real)),
            "eval_overdamped": list(split.overdamped)}


def _check(study: Study) -> dict[str, Any]:
    p = check_params(study.params, {"max_modes": MODE_COUNT, "target_zeta": ZETA, "methods": distinct(METHODS)})
    more = Check(low=p["max_modes"], high=MAX_MODES, low_open=True, integer=True)  # more modes than designed
    p["eval_modes"] = check_value("study.eval_modes", p["eval_modes"], more)
    return p


@study_kind(
    "method-comparison",
    params={"max_modes": 3, "target_zeta": 0.05, "methods": list(METHODS), "eval_modes": 6},
    figures=("pole_map", "spillover"),
    tables=("designs", "modes", "spillover"),
)
def method_comparison(study: Study) -> Plan:
    """IMSC / place / LQR / LMI for n = 1..max_modes at one damping target, realised poles and spillover."""
    p = _check(study)
    cases = [Case(f"{label}/n={n}/{m}", method_case,
                  {"rig": rig, "n": n, "method": m, "zeta": p["target_zeta"], "eval_modes": p["eval_modes"]})
             for label, rig in study.rigs for n in range(1, p["max_modes"] + 1) for m in p["methods"]]
    return Plan(tuple(cases), _assemble)


def _open_poles(omega: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    return omega * (-zeta + 1j * np.sqrt(1 - zeta**2))


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    p = _check(study)
    design_rows, mode_rows, spill_rows, figures, findings = [], [], [], [], []
    data: dict[str, Any] = {}
    for label, _rig in study.rigs:
        for n in range(1, p["max_modes"] + 1):
            vals = {m: out.value(f"{label}/n={n}/{m}") for m in p["methods"]}
            vals = {m: v for m, v in vals.items() if v is not None}
            for m, v in vals.items():
                d = v["design"]
                design_rows.append((label, n, m, p["target_zeta"], d["achieved_min_damping"],
                                    float(d["frequencies_rad_s"][0]), float(np.linalg.norm(d["K"])),
                                    finite(d["gain_margin"]), finite(d["phase_margin_deg"]),
                                    finite(d["peak_accel_per_mm"]), finite(d["peak_angle_per_mm"]),
                                    d["design_time_s"], "; ".join(d["warnings"])))
                for k in range(n):
                    mode_rows.append((label, n, m, k + 1, float(d["frequencies_rad_s"][k]),
                                      float(d["damping_ratios"][k]), float(v["zeta_open"][k])))
                for k in range(v["eval_modes"]):
                    z_cl = float(v["eval_zeta"][k])
                    spill_rows.append((label, n, m, v["eval_modes"], k + 1, "yes" if k < n else "no",
                                       float(v["omega_open"][k]), float(v["zeta_open"][k]),
                                       float(v["eval_omega"][k]), z_cl, z_cl - float(v["zeta_open"][k])))
                data[f"{label}/n={n}/{m}"] = {"K": d["K"], "damping_ratios": d["damping_ratios"],
                                              "frequencies_rad_s": d["frequencies_rad_s"],
                                              "eval_zeta": v["eval_zeta"], "eval_omega": v["eval_omega"],
                                              "eval_max_real": v["eval_max_real"]}
            if not vals:
                continue
            findings += _findings(label, n, p, vals)
            figures += _figures(study, p, label, n, vals)
    tables = _tables(study, p, design_rows, mode_rows, spill_rows)
    return StudyResult(summary=_summary(study, p, out), findings=tuple(findings), tables=tuple(tables),
                       figures=tuple(figures), data=data)


def _figures(study: Study, p: Mapping[str, Any], label: str, n: int, vals: Mapping[str, Any]) -> list[FigureOut]:
    """The pole map and the spillover figure of the designs with ``n`` modes."""
    figures = []
    if study.wants_figure("pole_map"):
        first = next(iter(vals.values()))
        poles = {"open loop (joint locked)": _open_poles(first["omega_open"][:n], first["zeta_open"][:n])}
        poles.update({m: v["design"]["eigenvalues"] for m, v in vals.items()})
        figures.append(FigureOut(
            "pole_map", f"pole_map_{slug(label)}_n{n}",
            f"{label}, n = {n}: realised closed-loop poles of each method on the design model "
            f"(target ζ = {p['target_zeta']:g}; recomputed from K) with the open-loop beam poles: the damping ratio "
            "of each oscillatory pole against its natural frequency (log axis, so that every beam mode is readable; "
            "dashed: the target).",
            pole_chart(poles, target=p["target_zeta"],
                       title=f"{label}, n = {n}: closed-loop poles, target ζ = {p['target_zeta']:g}")))
    if study.wants_figure("spillover"):
        first = next(iter(vals.values()))
        big = first["eval_modes"]
        ks = np.arange(1, big + 1)
        curves = {"open loop": (ks, first["zeta_open"])}
        curves.update({m: (ks, v["eval_zeta"]) for m, v in vals.items()})
        curves[f"target ζ = {p['target_zeta']:g}"] = (ks, np.full(big, p["target_zeta"]))
        curves["ζ = 0 (below: unstable)"] = (ks, np.zeros(big))
        figures.append(FigureOut(
            "spillover", f"spillover_{slug(label)}_n{n}",
            f"{label}: gains designed with n = {n} modes evaluated on the {big}-mode model (zeros on the "
            f"extra coordinates). Damping ratio of each beam mode; modes 1..{n} are modelled, "
            f"{n + 1}..{big} are not; below ζ = 0 a mode is unstable.",
            line_figure(curves, xlabel="beam mode number k [1]", ylabel="damping ratio ζ_k [1]",
                        title=f"{label}: spillover of n = {n} designs on {big} modes")))
    return figures


def _tables(study: Study, p: Mapping[str, Any], design_rows: list[tuple], mode_rows: list[tuple],
            spill_rows: list[tuple]) -> list[Table]:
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
        tables.append(Table("modes", "Realised damping ratio and natural frequency of every modelled mode",
                            ("rig", "n", "method", "mode", "ω", "ζ", "open-loop ζ"),
                            ("", "1", "", "1", "rad/s", "1", "1"), tuple(mode_rows)))
    if study.wants_table("spillover"):
        tables.append(Table(
            "spillover", f"Gains of n modes on the {p['eval_modes']}-mode model: every beam mode's open- and "
            "closed-loop frequency and damping ratio",
            ("rig", "n", "method", "N", "mode", "modelled", "open-loop ω", "open-loop ζ", "closed-loop ω",
             "closed-loop ζ", "Δζ"), ("", "1", "", "1", "1", "", "rad/s", "1", "rad/s", "1", "1"),
            tuple(spill_rows)))
    return tables


def _findings(label: str, n: int, p: Mapping[str, Any], vals: Mapping[str, Any]) -> list[Finding]:
    """One claim per method: its design's verdict (stable, target on the n design modes) and stability on the
    larger evaluation model (``spillover-unstable`` when an unmodelled mode is destabilised)."""
    out = []
    for m, v in vals.items():
        d = v["design"]
        unmod = v["eval_zeta"][n:]
        what = f"{label}, n = {n}, {m}"
        spill = Verdict(Status.OK)
        if not v["eval_max_real"] < 0:
            spill = Verdict(Status.SPILLOVER_UNSTABLE, f"{what}: unstable on the {v['eval_modes']}-mode evaluation "
                                                       f"model (max Re λ = {num(v['eval_max_real'])} 1/s)")
        text = (f"{what} (target ζ = {p['target_zeta']:g}): least ζ {num(d['achieved_min_damping'])}"
                + (f", unmodelled modes ζ ≥ {num(float(np.min(unmod)))}" if unmod.size else "")
                + ("" if v["eval_max_real"] < 0 else f"; unstable on the {v['eval_modes']}-mode model") + ".")
        out.append(finding(text, [design_verdict(d, what), spill]))
    return out


def _summary(study: Study, p: Mapping[str, Any], out: Outcomes) -> str:
    label = study.rigs[0][0]
    n = p["max_modes"]
    parts = []
    for m in p["methods"]:
        v = out.value(f"{label}/n={n}/{m}")
        if v is not None:
            stable = "stable" if v["eval_max_real"] < 0 else "unstable"
            parts.append(f"{m} {num(v['design']['achieved_min_damping'])} ({stable} on {v['eval_modes']} modes)")
    return f"{label}, n = {n}, target ζ = {p['target_zeta']:g}: least realised ζ " + ", ".join(parts)
