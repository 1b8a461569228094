"""Study kind ``modal-convergence``: assumed modes (Eq. 2) against the exact cantilever with tip mass.

For each rig and joint condition (locked: tip mass ``m_r + m_m``; free: the reduced tip
mass of :meth:`~fsms_design.model.FsmsModel.free_joint_tip_mass`) and each number of
assumed modes ``n = 1..max_modes``, the undamped natural frequencies and mode shapes of
the model are compared with the exact solution of the clamped beam with a tip point
mass (docs/model.rst item 6): the relative frequency error (Rayleigh–Ritz: it converges from
above), the modal assurance criterion ``MAC = (a·e)²/((a·a)(e·e))`` and the largest
difference of the unit-peak shapes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...checks import MODE_COUNT, Check, Choice, Items, check_value
from ...config import Rig
from ...modal import modal_analysis, shape_sign_fixed
from ...model import FsmsModel
from ...modes import cantilever_tip_mass_eigenvalues, cantilever_tip_mass_shape
from ...plots import convergence_figure, mode_shapes_figure
from ..core import Case, FigureOut, Outcomes, Plan, StudyResult, Table, study_kind
from ..spec import Study
from ._common import check_params

JOINTS = ("locked", "free")
STATIONS = 101


def exact_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Exact frequencies [rad/s], eigenvalues λ and unit-peak shapes of the cantilever with tip mass."""
    rig: Rig = params["rig"]
    count = int(params["count"])
    beam = rig.beam
    tip = rig.tip_mass if params["joint"] == "locked" else FsmsModel(rig, 1).free_joint_tip_mass(0.0)
    mu = tip / (beam.mass_per_length * beam.length)
    lam = cantilever_tip_mass_eigenvalues(count, mu)
    xi = np.linspace(0.0, 1.0, STATIONS)
    shapes = shape_sign_fixed(np.column_stack([cantilever_tip_mass_shape(v, mu, xi) for v in lam]))
    omega = lam**2 * np.sqrt(beam.EI / (beam.mass_per_length * beam.length**4))
    return {"omega_rad_s": omega, "lambda": lam, "mu": mu, "tip_mass_kg": tip,
            "x_m": xi * beam.length, "shapes": shapes}


def assumed_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Undamped frequencies [rad/s] and unit-peak shapes of the first ``track`` modes with ``n`` assumed modes."""
    res = modal_analysis(FsmsModel(params["rig"], int(params["n"])), params["joint"], 0.0, stations=STATIONS)
    k = min(res.n, int(params["track"]))
    return {"omega_rad_s": np.array(res.undamped_rad_s[:k]), "shapes": np.array(res.mode_shapes[:, :k]),
            "x_m": np.array(res.x_m), "tip_mass_kg": res.tip_mass_kg}


def _check(study: Study) -> tuple[int, tuple[str, ...], int]:
    p = check_params(study.params, {"max_modes": MODE_COUNT, "joints": Items(Choice(JOINTS))})
    track = check_value("study.track_modes", p["track_modes"], Check(low=1, high=p["max_modes"], integer=True))
    return p["max_modes"], p["joints"], track


@study_kind("modal-convergence", params={"max_modes": 12, "joints": ["locked", "free"], "track_modes": 3},
            figures=("frequency_convergence", "shape_convergence", "mode_shapes"),
            tables=("convergence", "exact", "shapes"))
def modal_convergence(study: Study) -> Plan:
    """Assumed modes vs the exact cantilever with tip mass, n = 1..max_modes, joint locked and free."""
    n_max, joints, track = _check(study)
    cases = []
    for label, rig in study.rigs:
        for joint in joints:
            cases.append(Case(f"{label}/{joint}/exact", exact_case, {"rig": rig, "joint": joint, "count": track}))
            cases += [Case(f"{label}/{joint}/n={n}", assumed_case,
                           {"rig": rig, "joint": joint, "n": n, "track": track}) for n in range(1, n_max + 1)]
    return Plan(tuple(cases), _assemble)


def mac(a: np.ndarray, e: np.ndarray) -> float:
    """Modal assurance criterion of two sampled shapes (1 = identical up to scale)."""
    return float((a @ e) ** 2 / ((a @ a) * (e @ e)))


@dataclass
class _Collected:
    """Rows, curves and data gathered over every (rig, joint) case of the study."""

    track: int
    conv_rows: list[tuple] = field(default_factory=list)
    shape_rows: list[tuple] = field(default_factory=list)
    exact_rows: list[tuple] = field(default_factory=list)
    freq_curves: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    shape_curves: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    shape_figures: list[FigureOut] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    worst: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.worst = np.zeros(self.track)


def _errors(label: str, joint: str, ex: dict[str, Any], n_max: int, col: _Collected, out: Outcomes) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, tuple[int, dict[str, Any]] | None]:
    """Frequency errors, 1 − MAC and the largest shape difference for n = 1..n_max against the exact case."""
    track = col.track
    err = np.full((n_max, track), np.nan)
    one_minus_mac = np.full((n_max, track), np.nan)
    max_diff = np.full((n_max, track), np.nan)
    case = f"{label}/{joint}"
    last = None
    for n in range(1, n_max + 1):
        v = out.value(f"{case}/n={n}")
        if v is None:
            continue
        k = v["omega_rad_s"].size
        err[n - 1, :k] = v["omega_rad_s"] / ex["omega_rad_s"][:k] - 1.0
        for j in range(k):
            one_minus_mac[n - 1, j] = 1.0 - mac(v["shapes"][:, j], ex["shapes"][:, j])
            max_diff[n - 1, j] = float(np.max(np.abs(v["shapes"][:, j] - ex["shapes"][:, j])))
        col.conv_rows.append((label, joint, n, *[float(w) for w in v["omega_rad_s"]], *[None] * (track - k),
                              *[None if np.isnan(e) else float(e) for e in err[n - 1]]))
        last = (n, v)
    return err, one_minus_mac, max_diff, last


def _collect_case(study: Study, label: str, joint: str, n_max: int, col: _Collected, out: Outcomes) -> None:
    """Gather one (rig, joint) case: its exact row, the convergence rows and curves, the shape rows and figure."""
    case = f"{label}/{joint}"
    ex = out.value(f"{case}/exact")
    if ex is None:
        return
    track = col.track
    col.exact_rows.append((label, joint, ex["tip_mass_kg"], ex["mu"], *ex["omega_rad_s"][:track]))
    err, one_minus_mac, max_diff, last = _errors(label, joint, ex, n_max, col, out)
    ns = np.arange(1, n_max + 1)
    for j in range(track):
        col.freq_curves[f"{case}, mode {j + 1}"] = (ns, err[:, j])
        col.shape_curves[f"{case}, mode {j + 1}"] = (ns, one_minus_mac[:, j])
    if last is not None:
        n, v = last
        k = v["omega_rad_s"].size
        if n == n_max:  # the summary speaks of n = max_modes only
            col.worst[:k] = np.maximum(col.worst[:k], np.abs(err[n - 1, :k]))
        for j in range(k):
            col.shape_rows.append((label, joint, n, j + 1, 1.0 - one_minus_mac[n - 1, j], float(max_diff[n - 1, j])))
        if study.wants_figure("mode_shapes"):
            col.shape_figures.append(FigureOut(
                "mode_shapes", f"mode_shapes_{_slug(label)}_{joint}",
                f"First {k} mode shapes of {label}, joint {joint}: {n} assumed modes (lines) and the "
                "exact cantilever with tip mass (circles), unit peak with the tip positive; "
                "bottom: their difference.",
                mode_shapes_figure(v["x_m"], v["shapes"], ex["shapes"][:, :k],
                                   labels=[f"mode {j + 1}: {w:.4g} rad/s" for j, w in enumerate(v["omega_rad_s"])],
                                   title=f"{label}, joint {joint}, n = {n}")))
    col.data[case] = {"frequency_error_rel": err, "one_minus_mac": one_minus_mac,
                      "max_shape_difference": max_diff, "exact_rad_s": ex["omega_rad_s"][:track],
                      "exact_lambda": ex["lambda"][:track], "mu": ex["mu"]}


def _convergence_figures(study: Study, col: _Collected) -> list[FigureOut]:
    """The frequency and shape convergence figures (log axes), those the study asks for."""
    figures = []
    if study.wants_figure("frequency_convergence"):
        figures.append(FigureOut(
            "frequency_convergence", "frequency_convergence",
            "Relative error of the assumed-mode natural frequencies against the exact cantilever with tip "
            "mass, against the number of assumed modes (log axes). The error is positive: Rayleigh–Ritz "
            "converges from above.",
            convergence_figure(col.freq_curves, xlabel="number of assumed modes n [1]",
                               ylabel="relative frequency error (ω_n − ω)/ω [1]",
                               title="Frequency convergence of the assumed modes (Eq. 2)")))
    if study.wants_figure("shape_convergence"):
        figures.append(FigureOut(
            "shape_convergence", "shape_convergence",
            "Mode-shape error 1 − MAC (modal assurance criterion against the exact shape) against the number "
            "of assumed modes (log axes).",
            convergence_figure(col.shape_curves, xlabel="number of assumed modes n [1]",
                               ylabel="shape error 1 − MAC [1]",
                               title="Mode-shape convergence of the assumed modes (Eq. 2)")))
    return figures


def _tables(study: Study, col: _Collected) -> list[Table]:
    """The convergence, exact-reference and shape tables, those the study asks for."""
    track = col.track
    tables = []
    if study.wants_table("convergence"):
        tables.append(Table(
            "convergence", "Assumed-mode natural frequencies and their relative error against the exact "
            "cantilever with tip mass (q_r0 = 0)", ("rig", "joint", "n", *[f"ω_{j}" for j in range(1, track + 1)],
                                                    *[f"error_{j}" for j in range(1, track + 1)]),
            ("", "", "1", *["rad/s"] * track, *["1"] * track), tuple(col.conv_rows)))
    if study.wants_table("exact"):
        tables.append(Table(
            "exact", "Exact reference: cantilever with a tip point mass (effective tip mass, mass ratio μ)",
            ("rig", "joint", "tip mass", "μ", *[f"ω_{j}" for j in range(1, track + 1)]),
            ("", "", "kg", "1", *["rad/s"] * track), tuple(col.exact_rows)))
    if study.wants_table("shapes"):
        tables.append(Table(
            "shapes", f"Mode shapes with the most assumed modes against the exact shapes ({STATIONS} stations)",
            ("rig", "joint", "n", "mode", "MAC", "max |Δφ|"), ("", "", "1", "1", "1", "1"), tuple(col.shape_rows)))
    return tables


def _assemble(study: Study, out: Outcomes) -> StudyResult:
    n_max, joints, track = _check(study)
    col = _Collected(track)
    for label, _rig in study.rigs:
        for joint in joints:
            _collect_case(study, label, joint, n_max, col, out)
    worst = col.worst
    findings = tuple(
        f"mode {j + 1}: largest frequency error with n = {n_max} modes {100 * worst[j]:.3g} % "
        f"over {len(study.rigs)} rig(s) x {len(joints)} joint condition(s)" for j in range(track))
    summary = (f"n = {n_max}: frequency errors ≤ " + " / ".join(f"{100 * w:.3g} %" for w in worst)
               + f" (modes 1..{track}); min MAC {min((r[4] for r in col.shape_rows), default=float('nan')):.6f}")
    figures = (*_convergence_figures(study, col), *col.shape_figures)
    return StudyResult(summary=summary, findings=findings, tables=tuple(_tables(study, col)), figures=figures,
                       data=col.data)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)
