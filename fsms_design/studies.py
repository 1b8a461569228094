"""Studies declared as data (``studies/*.toml``) and the runner that executes them.

A study file has a ``[study]`` table with ``name``, ``title``, ``kind`` and the kind's own
keys; ``[quick]`` overrides keys for ``--quick`` runs.  Each kind is a function taking the
study table and returning a :class:`StudyResult` (tables, figures, findings); the report
module turns that into files under ``reports/<name>/``.
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import check_modes, load_rig
from .errors import ConfigError
from .modal import modal_analysis
from .model import FsmsModel

STUDY_DIR = Path("studies")


@dataclass(frozen=True)
class Table:
    """A named table: column names (with units) and rows."""

    name: str
    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]


@dataclass(frozen=True)
class StudyResult:
    """What a study computed: tables, figures (matplotlib), a one-line summary and data."""

    name: str
    title: str
    summary: str
    tables: tuple[Table, ...]
    figures: Mapping[str, Any]
    data: Mapping[str, Any]
    rigs: tuple[str, ...]
    runtime_s: float = 0.0
    notes: tuple[str, ...] = field(default_factory=tuple)


def find_study(spec: str) -> Path:
    """Path of a study given by name (``studies/NAME.toml``) or by file."""
    path = Path(spec)
    if path.suffix == ".toml" and path.is_file():
        return path
    cand = STUDY_DIR / f"{spec}.toml"
    if cand.is_file():
        return cand
    raise ConfigError("study", spec, f"a study name in {sorted(list_studies())} or a study TOML file")


def list_studies() -> dict[str, str]:
    """Study name -> title for every ``studies/*.toml``."""
    out = {}
    for p in sorted(STUDY_DIR.glob("*.toml")):
        try:
            s = tomllib.loads(p.read_text("utf-8"))["study"]
            out[p.stem] = str(s.get("title", p.stem))
        except (tomllib.TOMLDecodeError, KeyError):
            out[p.stem] = "(unreadable study file)"
    return out


def load_study(path: Path, quick: bool = False) -> dict[str, Any]:
    """Read a study file; with ``quick`` the ``[quick]`` table overrides ``[study]`` keys."""
    try:
        doc = tomllib.loads(path.read_text("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("study", str(path), f"valid TOML ({exc})") from None
    if "study" not in doc:
        raise ConfigError(f"{path}: study", None, "a [study] table")
    study = dict(doc["study"])
    if quick:
        study.update(doc.get("quick", {}))
    for key in ("name", "kind"):
        if key not in study:
            raise ConfigError(f"study.{key}", None, "a value")
    if study["kind"] not in KINDS:
        raise ConfigError("study.kind", study["kind"], f"one of {sorted(KINDS)}")
    return study


def run_study(study: Mapping[str, Any]) -> StudyResult:
    """Execute one study table and time it."""
    t0 = time.perf_counter()
    res = KINDS[study["kind"]](study)
    return StudyResult(**{**res.__dict__, "runtime_s": time.perf_counter() - t0})


# --------------------------------------------------------------------------- kinds
def modal_convergence(study: Mapping[str, Any]) -> StudyResult:
    """Assumed modes vs the exact cantilever with tip mass, n = 1..N, joint locked and free."""
    from .plots import convergence_figure, mode_shape_figure

    rigs = list(study.get("rigs", ["unitau"]))
    n_max = check_modes(study.get("max_modes", 12), "study.max_modes")
    joints = list(study.get("joints", ["locked", "free"]))
    track = int(study.get("track_modes", 3))
    rows = []
    conv: dict[str, dict[str, Any]] = {}
    shapes: dict[str, Any] = {}
    for rig_name in rigs:
        rig = load_rig(rig_name)
        for joint in joints:
            exact = exact_of(rig, joint, track)
            errs = np.full((n_max, track), np.nan)
            for n in range(1, n_max + 1):
                res = modal_analysis(FsmsModel(rig, n), joint, 0.0)
                k = min(n, track)
                errs[n - 1, :k] = res.undamped_rad_s[:k] / exact[:k] - 1.0
                omegas = [float(v) for v in res.undamped_rad_s[:k]] + [None] * (track - k)
                errors = [None if np.isnan(e) else float(e) for e in errs[n - 1]]
                rows.append((rig_name, joint, n, *omegas, *errors))
            shapes[f"{rig_name}/{joint}"] = res
            conv[f"{rig_name}/{joint}"] = {"errors": errs, "exact": exact}
    cols = ("rig", "joint", "modes", *[f"omega_{k}_rad_s" for k in range(1, track + 1)],
            *[f"error_{k}_rel" for k in range(1, track + 1)])
    table = Table("convergence", "Assumed-mode frequencies and relative error against the exact "
                  "cantilever with tip mass (q_r0 = 0)", cols, tuple(rows))
    exact_rows = tuple((k.split("/")[0], k.split("/")[1], *[float(w) for w in v["exact"]])
                       for k, v in conv.items())
    exact_table = Table("exact", "Exact frequencies [rad/s] (cantilever with the effective tip mass)",
                        ("rig", "joint", *[f"exact_{k}_rad_s" for k in range(1, track + 1)]), exact_rows)
    figs = {"convergence": convergence_figure(conv)}
    for key, res in shapes.items():
        figs[f"mode_shapes_{key.replace('/', '_')}"] = mode_shape_figure(res, title=key)
    worst8 = {k: (float(v["errors"][7, 0]), float(v["errors"][7, 1]))
              for k, v in conv.items() if n_max >= 8}
    summary = "; ".join(f"{k}: n=8 errors {100 * a:.3f} % / {100 * b:.3f} %" for k, (a, b) in worst8.items())
    return StudyResult(
        name=str(study["name"]), title=str(study.get("title", study["name"])),
        summary=summary or f"n = 1..{n_max}", tables=(table, exact_table), figures=figs,
        data={"convergence": {k: {"errors": v["errors"], "exact_rad_s": v["exact"]}
                              for k, v in conv.items()}},
        rigs=tuple(rigs),
    )


def exact_of(rig: Any, joint: str, count: int) -> np.ndarray:
    """Exact frequencies for the locked or free joint at q_r0 = 0."""
    from .modes import cantilever_tip_mass_frequencies

    mass = rig.tip_mass if joint == "locked" else FsmsModel(rig, 1).free_joint_tip_mass(0.0)
    return cantilever_tip_mass_frequencies(rig.beam, mass, count)


KINDS: dict[str, Callable[[Mapping[str, Any]], StudyResult]] = {
    "modal-convergence": modal_convergence,
}
