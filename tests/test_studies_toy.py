"""A small study kind for testing the runner and the reports, and the runner tests that use it.

The ``toy`` kind draws numbers from its case generator (so seeding is visible), fails on
purpose for the case keys listed in ``fail`` and produces two figures (a time response
with an envelope and a pole map) and a table.  It lives in an importable module so that
worker processes (local pool, Dask) can unpickle its case function by reference.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest

from fsms_design.plots import Panel, Trace, decay_envelope, pole_map, time_response_figure
from fsms_design.studies import (
    Case,
    CaseCache,
    Executors,
    FigureOut,
    Outcomes,
    Plan,
    Study,
    StudyResult,
    Table,
    load_study,
    run_study,
)
from fsms_design.studies.core import Finding, study_kind


def toy_case(params: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Five normal draws scaled by ``scale``; raises for the keys in ``fail``."""
    if params["key"] in params["fail"]:
        raise ValueError(f"deliberate failure of {params['key']}")
    if params["key"] in params.get("crash", ()):
        os._exit(3)  # a worker that dies (segfault, out of memory, ...)
    if params["key"] in params.get("unpicklable", ()):
        return {"view": MappingProxyType({"a": 1})}
    return {"x": params["scale"] * rng.normal(size=5), "pid": os.getpid(),
            "mass": params["rig"].link.mass}


@study_kind("toy", params={"count": 3, "fail": ["none"], "crash": ["none"], "unpicklable": ["none"], "scale": 1.0,
                          "claim": "none", "wide_columns": 0},
            figures=("trace", "poles"), tables=("values", "wide"))
def toy(study: Study) -> Plan:
    """A toy kind: random draws per case, deliberate failures."""
    p = study.params
    cases = [Case(f"{lab}/c{i}", toy_case, {"key": f"c{i}", "fail": list(p["fail"]), "crash": list(p["crash"]),
                                            "unpicklable": list(p["unpicklable"]), "scale": p["scale"], "rig": rig})
             for lab, rig in study.rigs for i in range(p["count"])]
    return Plan(tuple(cases), assemble_toy)


def assemble_toy(study: Study, out: Outcomes) -> StudyResult:
    rows = tuple((k, float(np.mean(o.value["x"])), float(o.value["mass"])) for k, o in out.items() if o.ok)
    t = np.linspace(0.0, 10.0, 501)
    env = decay_envelope(t, 1.0, 0.05, 6.0)
    figs = (
        FigureOut("trace", "trace", "A damped oscillation and its envelope.",
                  time_response_figure([Panel("deflection", "mm", [Trace("y", t, env * np.cos(6 * t), env)])])),
        FigureOut("poles", "poles", "Two pole pairs.",
                  pole_map({"a": [-0.3 + 6j, -0.3 - 6j], "b": [-1 + 20j, -1 - 20j]})),
    )
    return StudyResult(summary=f"{len(rows)} of {len(out)} cases: mean draw {np.mean([r[1] for r in rows]):.4f}",
                       findings=("a toy finding", *_toy_claim(study.params["claim"], rows)),
                       tables=(Table("values", "Mean of each case's draws", ("case", "mean", "link mass"),
                                     ("", "1", "kg"), rows), *_wide(int(study.params["wide_columns"]), rows)),
                       figures=figs, data={"means": [r[1] for r in rows]})


def _wide(columns: int, rows: tuple[tuple[Any, ...], ...]) -> tuple[Table, ...]:
    """``wide_columns = N``: a table of N numeric columns (the case means scaled), for the page layout."""
    if not columns:
        return ()
    return (Table("wide", "Many columns", ("case", *(f"scaled mean number {j}" for j in range(columns))),
                  ("", *("ms",) * columns), tuple((r[0], *(1234.5678 * (j + 1) * r[1] for j in range(columns)))
                                                  for r in rows)),)


def _toy_claim(claim: str, rows: tuple[tuple[Any, ...], ...]) -> tuple[Finding, ...]:
    """``claim = "<status>"``: a claim about the draws with that status (``"none"``: no claim)."""
    if claim == "none":
        return ()
    mean = float(np.mean([r[1] for r in rows]))
    return (Finding(f"the mean draw {mean:.3g} stays below 10", claim,
                    "" if claim == "ok" else f"toy claim {claim}: the draws were judged {claim}"),)


def write_toy(folder: Path, name: str = "toy", extra: str = "", seed: int = 7, rigs: str = '["unitau"]') -> Path:
    """A toy study file in ``folder``."""
    path = folder / f"{name}.toml"
    path.write_text(f'[study]\nname = "{name}"\ntitle = "Toy study {name}"\nkind = "toy"\nrigs = {rigs}\n'
                    f"seed = {seed}\n{extra}\n", "utf-8")
    return path


# --------------------------------------------------------------------------- tests
def test_seeds_reproducible_and_per_case(tmp_path: Path) -> None:
    """Same study -> same draws, in any executor; each case has its own stream; the study seed matters."""
    study = load_study(write_toy(tmp_path, extra="count = 3"))
    a = run_study(study)
    b = run_study(study, Executors(2))
    for k in a.outcomes:
        assert np.array_equal(a.outcomes[k].value["x"], b.outcomes[k].value["x"])
        assert a.outcomes[k].seed == b.outcomes[k].seed
    draws = [a.outcomes[k].value["x"] for k in a.outcomes]
    assert not np.array_equal(draws[0], draws[1])
    other = load_study(write_toy(tmp_path, "toy2", extra="count = 3", seed=8))
    c = run_study(other)
    assert not np.array_equal(c.outcomes["unitau/c0"].value["x"], draws[0])


@pytest.mark.parametrize("jobs", [1, 2])
def test_unpicklable_value_fails_alike_everywhere(tmp_path: Path, jobs: int) -> None:
    """A value that cannot be pickled fails its case the same way serially and in a pool (not only there)."""
    study = load_study(write_toy(tmp_path, extra='count = 2\nunpicklable = ["c0"]'))
    with Executors(jobs) as ex:
        run = run_study(study, ex, CaseCache(tmp_path / "cache"))
    bad = run.outcomes["unitau/c0"]
    assert not bad.ok and "cannot be pickled" in bad.error and "mappingproxy" in bad.error
    assert run.outcomes["unitau/c1"].ok


@pytest.mark.parametrize("jobs", [1, 2])
def test_failed_case_is_reported_and_others_run(tmp_path: Path, jobs: int) -> None:
    """A raising case becomes a failed outcome with its error; the others complete; nothing is dropped."""
    study = load_study(write_toy(tmp_path, extra='count = 4\nfail = ["c1"]'))
    with Executors(jobs) as ex:
        run = run_study(study, ex)
    assert list(run.outcomes) == [f"unitau/c{i}" for i in range(4)]
    bad = run.outcomes["unitau/c1"]
    assert not bad.ok and bad.error == "ValueError: deliberate failure of c1"
    assert "Traceback" in bad.traceback and "toy_case" in bad.traceback
    assert [o.key for o in run.outcomes.failed] == ["unitau/c1"]
    assert run.result is not None and len(run.result.tables[0].rows) == 3
    assert run.status == "failed cases" and not run.ok
    if jobs == 2:  # really ran in other processes
        assert {o.value["pid"] for o in run.outcomes.values() if o.ok} != {os.getpid()}


def test_cache_reuse_and_invalidation(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Unchanged: every case from the cache.  Changed rig: its cases rerun.  New code version: all rerun."""
    from fsms_design.studies import cache as cache_mod

    path = write_toy(tmp_path, extra='count = 3\nfail = ["c2"]')
    cache = CaseCache(tmp_path / "cache")
    first = run_study(load_study(path), cache=cache)
    assert first.outcomes.cached == 0
    again = run_study(load_study(path), cache=cache)
    assert again.outcomes.cached == 2  # the failed case is never cached: it runs again
    assert not again.outcomes["unitau/c2"].ok and not again.outcomes["unitau/c2"].cached
    for k in ("unitau/c0", "unitau/c1"):
        assert np.array_equal(first.outcomes[k].value["x"], again.outcomes[k].value["x"])
    assert again.study_key == first.study_key
    # a different rig (inline, another link mass): new keys, recomputed, with the new value
    path.write_text(path.read_text() + "[rigs.unitau]\nlink = { mass = 0.6 }\n")
    rerun = run_study(load_study(path), cache=cache)
    assert rerun.outcomes.cached == 0 and rerun.study_key != first.study_key
    assert rerun.outcomes["unitau/c0"].value["mass"] == 0.6
    monkeypatch.setattr(cache_mod, "code_version", lambda: "9.9.9+other")
    code = run_study(load_study(path), cache=cache)
    assert code.outcomes.cached == 0


def test_a_dying_worker_fails_its_cases_only(tmp_path: Path) -> None:
    """A worker process that dies fails the cases it took down with it (reported); the pool is rebuilt
    and the next study runs normally."""
    crash = load_study(write_toy(tmp_path, "crash", extra='count = 3\ncrash = ["c1"]'))
    fine = load_study(write_toy(tmp_path, "fine", extra="count = 2"))
    with Executors(2) as ex:
        run = run_study(crash, ex)
        after = run_study(fine, ex)
    assert len(run.outcomes) == 3 and not run.outcomes["unitau/c1"].ok
    assert "worker failure" in run.outcomes["unitau/c1"].error
    assert after.ok and len(after.outcomes) == 2


def test_progress_only_on_a_terminal_outside_ci(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from fsms_design.studies.runner import progress_enabled

    class Tty:
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Tty())
    monkeypatch.delenv("CI", raising=False)
    assert progress_enabled()
    monkeypatch.setenv("CI", "true")
    assert not progress_enabled()
    monkeypatch.setenv("CI", "false")
    assert progress_enabled()
    monkeypatch.setattr(sys, "stderr", object.__new__(type("Pipe", (), {"isatty": lambda self: False})))
    assert not progress_enabled()
