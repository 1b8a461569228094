"""Case cache keys follow the sources a case runs (``studies/cache.py``), not the whole package.

Each test edits a copy of the package (the real tree is never touched) and points the cache's
source root at it: the keys of exactly the cases whose code changed must change.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from fsms_design.studies import cache as cache_mod
from fsms_design.studies import case_seed, load_study, plan_study, study_files

PACKAGE = Path(cache_mod.__file__).resolve().parents[1]
#: The kinds whose cases run the realistic (simulated) loop, or share a module with such cases.
REALISTIC = ("damping-sweep", "sampling-servo", "paper-reproduction", "eq28-drift", "mpc-vs-linear",
             "method-comparison")


@pytest.fixture(scope="module")
def cases() -> list[tuple[str, object, int]]:
    """(study/case name, case, seed) of every case of every built-in study (quick size)."""
    out = []
    for path in study_files():
        study = load_study(path, quick=True)
        out += [(f"{study.kind}/{c.key}", c, case_seed(study.seed, c.key)) for c in plan_study(study).cases]
    assert {name.split("/")[0] for name, _, _ in out} >= set(REALISTIC) | {"modal-convergence"}
    return out


def _copy(tmp_path: Path, edit: str | None = None) -> Path:
    root = tmp_path / "fsms_design"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__"))
    if edit is not None:
        target = root / edit
        target.write_text(target.read_text("utf-8") + "\n# an edit that changes the file\n", "utf-8")
    return root


def _keys(monkeypatch: pytest.MonkeyPatch, root: Path, cases: list) -> dict[str, str]:
    monkeypatch.setattr(cache_mod, "_PACKAGE", root)
    return {name: cache_mod.case_key(case, seed) for name, case, seed in cases}


def _changed(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, cases: list, edit: str) -> set[str]:
    base = _keys(monkeypatch, _copy(tmp_path / "base"), cases)
    new = _keys(monkeypatch, _copy(tmp_path / "edited", edit), cases)
    return {name for name in base if base[name] != new[name]}


def test_keys_do_not_depend_on_where_the_package_lives(monkeypatch, tmp_path, cases) -> None:
    real = {name: cache_mod.case_key(case, seed) for name, case, seed in cases}
    assert _keys(monkeypatch, _copy(tmp_path), cases) == real


@pytest.mark.parametrize("edit", ["report/templates.py", "bench/timing.py", "commands/tune.py"])
def test_editing_what_no_case_imports_reruns_nothing(monkeypatch, tmp_path, cases, edit: str) -> None:
    assert _changed(monkeypatch, tmp_path, cases, edit) == set()


def test_editing_the_plant_reruns_every_realistic_loop_case(monkeypatch, tmp_path, cases) -> None:
    changed = _changed(monkeypatch, tmp_path, cases, "plant.py")
    kinds = {name.split("/")[0] for name in changed}
    realistic = {name for name, _, _ in cases if name.split("/")[0] in REALISTIC}
    assert realistic and realistic <= changed
    # the modal kind never imports the plant: its cases stay cached
    assert "modal-convergence" not in kinds


def test_editing_a_kind_reruns_that_kind_only(monkeypatch, tmp_path, cases) -> None:
    changed = _changed(monkeypatch, tmp_path, cases, "studies/kinds/modal_convergence.py")
    assert changed == {name for name, _, _ in cases if name.startswith("modal-convergence/")}


def test_editing_a_preset_reruns_the_cases_that_read_rigs(monkeypatch, tmp_path, cases) -> None:
    """``config`` reads the presets through importlib.resources (no import to scan): they are its data."""
    assert _changed(monkeypatch, tmp_path, cases, "presets/unitau.toml") == {name for name, _, _ in cases}


def test_closure_follows_function_level_and_relative_imports() -> None:
    """``analysis`` imports ``linearize`` and ``modal`` only inside a function (and, through them, the
    model); a ``from . import kinds`` brings the submodule, not its package's ``__init__``."""
    analysis = cache_mod.module_closure("fsms_design.analysis", PACKAGE)
    assert {"fsms_design.linearize", "fsms_design.modal", "fsms_design.model"} <= set(analysis)
    core = cache_mod.module_closure("fsms_design.studies.core", PACKAGE)
    assert "fsms_design.studies.kinds" in core and "fsms_design.studies" not in core
    assert "fsms_design.report.templates" not in cache_mod.module_closure("fsms_design.studies.kinds.damping_sweep",
                                                                          PACKAGE)
