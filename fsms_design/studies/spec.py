"""Study files: ``studies/*.toml`` loaded into a validated, frozen :class:`Study`.

A study file has a ``[study]`` table::

    [study]
    name = "modal-convergence"        # also the report folder: reports/<name>/
    title = "Modal convergence ..."
    kind = "modal-convergence"        # a registered kind (fsms_design.studies.kinds)
    rigs = ["unitau", "paper-table1"] # presets, TOML files (relative to the study file) or [rigs.X]
    seed = 0                          # seeds every case's generator
    description = "..."               # a paragraph for the report
    question = "..."                  # what the study asks: the report's executive block
    figures = ["convergence"]         # optional: a subset of the kind's figures (default all)
    tables = ["convergence"]          # optional: a subset of the kind's tables (default all)
    max_modes = 12                    # the kind's own keys (typed by the kind's defaults)

    [quick]                           # overrides for --quick (CI size)
    max_modes = 8

    [rigs.heavy]                      # optional inline rigs: a base and section overrides
    base = "unitau"
    link = { mass = 1.2 }

Every key is checked: unknown keys, wrong types and unknown figure/table names are
:class:`~fsms_design.errors.ConfigError` naming the key, the value and what is valid.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..checks import SEED, check_value, read_toml
from ..config import PRESETS, Rig, load_rig
from ..errors import ConfigError
from ..frozen import FrozenMap
from .core import StudyKind, kind_of

#: Keys every study understands (besides its kind's own).
GENERIC_KEYS: dict[str, Any] = {
    "name": "", "title": "", "kind": "", "rigs": ["unitau"], "seed": 0, "description": "", "question": "",
    "figures": [], "tables": [],
}
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]*$")
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True, eq=False)
class Study:
    """A loaded study: what to compute and what to show.

    Attributes
    ----------
    name, title, kind, description
        From the file (``title`` defaults to ``name``).
    question
        What the study asks, one sentence (the report's executive block; ``""``: one made of the title).
    rigs
        ``(label, rig)`` pairs in file order; the label names the rig in tables and files.
    seed
        Root seed; case ``k`` is seeded from ``(seed, key)`` (see :func:`case_seed`).
    params
        The kind's own keys, defaults filled in.
    figures, tables
        Selected figure families and tables (all of the kind's by default).
    quick
        Whether the ``[quick]`` overrides are applied.
    source
        The study file.
    table
        The merged ``[study]`` table as read (hashed into the cache key).
    """

    name: str
    title: str
    kind: str
    description: str
    rigs: tuple[tuple[str, Rig], ...]
    seed: int
    params: Mapping[str, Any]
    figures: tuple[str, ...]
    tables: tuple[str, ...]
    quick: bool
    source: str
    table: Mapping[str, Any]
    question: str = ""

    def rig(self, label: str) -> Rig:
        """The rig called ``label``."""
        for lab, rig in self.rigs:
            if lab == label:
                return rig
        raise KeyError(label)

    def wants_figure(self, family: str) -> bool:
        """Whether the figure family ``family`` is selected."""
        return family in self.figures

    def wants_table(self, name: str) -> bool:
        """Whether the table ``name`` is selected."""
        return name in self.tables


# --------------------------------------------------------------------------- discovery
#: Where a wheel carries the study definitions (copied from the top-level ``studies/`` by setup.py).
PACKAGED_STUDIES = Path(__file__).resolve().parent / "definitions"


def study_dir() -> Path:
    """The study folder: ``./studies`` if it exists, else the definitions the installed package
    carries (:data:`PACKAGED_STUDIES`, a wheel), else the ``studies/`` folder of the source tree
    (a checkout or an editable install)."""
    here = Path("studies")
    if here.is_dir():
        return here
    return PACKAGED_STUDIES if PACKAGED_STUDIES.is_dir() else _PACKAGE_ROOT / "studies"


def list_studies(directory: str | Path | None = None) -> dict[str, str]:
    """Study name -> title for every ``*.toml`` of the study folder (sorted by file name)."""
    out: dict[str, str] = {}
    for p in sorted(Path(directory or study_dir()).glob("*.toml")):
        try:
            s = read_toml(p.read_text("utf-8"), str(p), "study").get("study", {})
            out[str(s.get("name", p.stem))] = str(s.get("title", p.stem))
        except (ConfigError, OSError, UnicodeDecodeError, AttributeError):
            out[p.stem] = "(unreadable study file)"
    return out


def study_files(directory: str | Path | None = None) -> list[Path]:
    """Every study file of the study folder, sorted by file name."""
    return sorted(Path(directory or study_dir()).glob("*.toml"))


def find_study(spec: str, directory: str | Path | None = None) -> Path:
    """Path of a study given by name (``studies/NAME.toml``, or its ``name`` key) or by file."""
    path = Path(spec)
    if path.suffix == ".toml" and path.is_file():
        return path
    folder = Path(directory or study_dir())
    cand = folder / f"{spec}.toml"
    if cand.is_file():
        return cand
    for p in study_files(folder):
        try:
            if read_toml(p.read_text("utf-8"), str(p), "study").get("study", {}).get("name") == spec:
                return p
        except (ConfigError, OSError, UnicodeDecodeError, AttributeError):
            continue
    raise ConfigError("study", spec, f"a study name in {sorted(list_studies(folder))} or a study TOML file")


# --------------------------------------------------------------------------- loading
def load_study(path: str | Path, quick: bool = False, rig: Rig | None = None) -> Study:
    """Read and validate a study file.

    Parameters
    ----------
    path
        The study file.
    quick
        Apply the ``[quick]`` overrides.
    rig
        If given, run the study on this rig only (``fsms-design study --config``).

    Raises
    ------
    ConfigError
        On a malformed file, an unknown key, a wrong type or an unknown kind, rig, figure
        or table.
    """
    path = Path(path)
    try:
        doc = read_toml(path.read_text("utf-8"), str(path), "study")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("study", str(path), f"a readable UTF-8 TOML file ({exc})") from None
    for top in doc:
        if top not in ("study", "quick", "rigs"):
            raise ConfigError(top, doc[top], "only the tables [study], [quick] and [rigs.NAME]")
    if not isinstance(doc.get("study"), dict):
        raise ConfigError("study", None, f"a [study] table in {path}")
    table = dict(doc["study"])
    over = doc.get("quick", {})
    if not isinstance(over, dict):
        raise ConfigError("quick", over, "a [quick] table of overrides")
    for key in ("name", "kind"):
        if key in over:
            raise ConfigError(f"quick.{key}", over[key], "no override (only sizes and options change)")
    kind_name = table.get("kind")
    if not isinstance(kind_name, str):
        raise ConfigError("study.kind", kind_name, "the name of a study kind")
    kind = kind_of(kind_name)
    _check_keys("quick", over, kind)
    if quick:
        table.update(over)
    _check_keys("study", table, kind)
    name = table.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError("study.name", name, "a lower-case name of letters, digits, '-' and '_'")
    inline = _inline_rigs(doc.get("rigs", {}))
    rigs = ((("config", rig),) if rig is not None
            else tuple((str(s), _resolve_rig(s, path.parent, inline)) for s in table.get("rigs", ["unitau"])))
    if not rigs:
        raise ConfigError("study.rigs", table.get("rigs"), "at least one rig")
    seed = check_value("study.seed", table.get("seed", 0), SEED)
    params = {k: table.get(k, v) for k, v in kind.params.items()}
    return Study(
        name=name, title=str(table.get("title") or name), kind=kind.name,
        description=str(table.get("description", "")), rigs=rigs, seed=int(seed),
        params=FrozenMap(params),
        figures=_selection("figures", table, kind.figures), tables=_selection("tables", table, kind.tables),
        quick=quick, source=str(path), table=FrozenMap(table), question=str(table.get("question", "")),
    )


def _check_keys(section: str, table: Mapping[str, Any], kind: StudyKind) -> None:
    """Every key known, each of the type of its default."""
    known = {**GENERIC_KEYS, **kind.params}
    for key, value in table.items():
        if key not in known:
            raise ConfigError(f"{section}.{key}", value, f"one of the keys {sorted(known)} (unknown key)")
        _check_type(f"{section}.{key}", value, known[key])


def _check_type(key: str, value: Any, default: Any) -> None:
    if isinstance(default, bool):
        ok, want = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float):
        ok, want = isinstance(value, int | float) and not isinstance(value, bool), "a number"
    elif isinstance(default, str):
        ok, want = isinstance(value, str), "a string"
    elif isinstance(default, list):
        ok, want = isinstance(value, list), "a list"
        if ok and default:
            proto = default[0]
            for i, item in enumerate(value):
                _check_type(f"{key}[{i}]", item, proto)
    elif isinstance(default, dict):
        ok, want = isinstance(value, dict), "a table"
    else:  # pragma: no cover - kinds declare only TOML types
        ok, want = True, ""
    if not ok:
        raise ConfigError(key, value, want)


def _selection(key: str, table: Mapping[str, Any], available: tuple[str, ...]) -> tuple[str, ...]:
    chosen = table.get(key) or list(available)
    for item in chosen:
        if item not in available:
            raise ConfigError(f"study.{key}", item, f"one of {list(available)}")
    return tuple(chosen)


def _inline_rigs(inline: Any) -> Mapping[str, Any]:
    """The ``[rigs.NAME]`` tables: each a table of a ``base`` and section overrides."""
    if not isinstance(inline, dict):
        raise ConfigError("rigs", inline, "tables [rigs.NAME] with a base and section overrides")
    for label, over in inline.items():
        if not isinstance(over, dict):
            raise ConfigError(f"rigs.{label}", over, f"a table [rigs.{label}] with a base and section overrides")
    return inline


def _resolve_rig(spec: Any, folder: Path, inline: Mapping[str, Any]) -> Rig:
    """A rig named in ``rigs``: an inline ``[rigs.X]``, a preset, or a file (relative to the study)."""
    if not isinstance(spec, str):
        raise ConfigError("study.rigs", spec, "preset names, TOML files or [rigs.NAME] labels")
    if spec in inline:
        over = dict(inline[spec])
        base = over.pop("base", "unitau")
        base_rig = _resolve_rig(base, folder, {})
        try:
            return dataclasses.replace(base_rig.with_values(**over), name=spec)
        except ConfigError as exc:
            raise ConfigError(f"rigs.{spec}.{exc.key}", exc.value, exc.expected) from None
    if spec in PRESETS:
        return load_rig(spec)
    rel = folder / spec
    return load_rig(rel if rel.is_file() else spec)
