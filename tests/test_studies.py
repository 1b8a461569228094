"""Study files, the built-in study kinds' physics, the Dask executor and the ``study`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.config import load_rig
from fsms_design.errors import ConfigError
from fsms_design.model import FsmsModel
from fsms_design.studies import (
    Executors,
    find_study,
    list_studies,
    load_study,
    plan_study,
    run_study,
)

from .conftest import NON_PRESET, fe_cantilever_frequencies
from .test_studies_toy import write_toy

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- study files
@pytest.mark.parametrize(("extra", "key"), [
    ("colour = 3", "study.colour"),                    # unknown key
    ('count = "three"', "study.count"),                # wrong type (the kind's default is an int)
    ("scale = true", "study.scale"),                   # a bool is not a number
    ('figures = ["nope"]', "study.figures"),           # not a figure of the kind
    ('fail = [1]', "study.fail[0]"),                   # list items typed by the default's first item
    ('rigs = ["no-such-rig.toml"]', "config"),         # neither preset nor file
    ("seed = -1", "study.seed"),
    ('[quick]\nname = "x"', "quick.name"),              # quick may not rename
    ('[quick]\nbogus = 1', "quick.bogus"),
    ('[rigs.unitau]\nlink = { mass = -1.0 }', "rigs.unitau.link.mass"),  # inline rig validated like a file
])
def test_bad_study_files_name_the_key(tmp_path: Path, extra: str, key: str) -> None:
    kw: dict = {"extra": extra}
    if extra.startswith("rigs = "):
        kw = {"rigs": extra.removeprefix("rigs = ")}
    elif extra.startswith("seed = "):
        kw = {"seed": int(extra.removeprefix("seed = "))}
    with pytest.raises(ConfigError) as err:
        load_study(write_toy(tmp_path, **kw))
    assert err.value.key == key


def test_unknown_kind_and_malformed_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nname = "bad"\nkind = "no-such-kind"\n')
    with pytest.raises(ConfigError) as err:
        load_study(bad)
    assert err.value.key == "study.kind" and "modal-convergence" in err.value.expected
    bad.write_text("[study\n")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_study(bad)


def test_rigs_inline_file_and_override(tmp_path: Path) -> None:
    """Rigs from an inline table, a file relative to the study file, and --config's override."""
    (tmp_path / "rigs").mkdir()
    (tmp_path / "rigs" / "long.toml").write_text("[beam]\nlength = 1.1\n")
    path = write_toy(tmp_path, rigs='["heavy", "rigs/long.toml", "paper-table1"]',
                     extra='[rigs.heavy]\nbase = "paper-table1"\nlink = { mass = 1.2, hub_mass = 0.3 }')
    study = load_study(path)
    labels = [lab for lab, _ in study.rigs]
    assert labels == ["heavy", "rigs/long.toml", "paper-table1"]
    heavy = study.rig("heavy")
    assert heavy.link.mass == 1.2 and heavy.link.hub_mass == 0.3
    assert heavy.beam.I == load_rig("paper-table1").beam.I  # the base is kept
    assert "link.hub_mass" not in heavy.assumptions  # a value set by the user is no longer an assumption
    assert study.rig("rigs/long.toml").beam.length == 1.1
    only = load_study(path, rig=load_rig("paper-table1"))
    assert [lab for lab, _ in only.rigs] == ["config"]


def test_quick_overrides_and_the_repository_studies() -> None:
    """Every study in studies/ loads and plans, full and quick; quick is never larger."""
    names = list_studies(REPO / "studies")
    assert {"modal-convergence", "paper-reproduction"} <= set(names)
    for name in names:
        path = find_study(name, REPO / "studies")
        full, quick = load_study(path), load_study(path, quick=True)
        assert quick.quick and not full.quick
        assert 0 < len(plan_study(quick).cases) <= len(plan_study(full).cases)
        assert full.question.endswith("?") and full.question == quick.question  # the report's executive question


# --------------------------------------------------------------------------- modal convergence
def _study_file(tmp_path: Path, kind: str, body: str) -> Path:
    path = tmp_path / f"{kind}.toml"
    path.write_text(f'[study]\nname = "{kind}"\nkind = "{kind}"\n{body}\n')
    return path


def _inline(name: str) -> str:
    """A conftest non-preset rig as a [rigs.NAME] table."""
    from .conftest import _BASES

    lines = [f"[rigs.{name}]", f'base = "{_BASES[name]}"']
    for sec, vals in NON_PRESET[name].items():
        lines.append(f"{sec} = {{ " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in vals.items()) + " }")
    return "\n".join(lines)


def test_modal_convergence_physics(tmp_path: Path) -> None:
    """On a non-preset rig: errors >= 0 and non-increasing in n (Rayleigh–Ritz with nested bases), small at
    n = 6, the exact reference agrees with finite elements and the shapes converge (MAC -> 1)."""
    path = _study_file(tmp_path, "modal-convergence",
                       f'rigs = ["heavy"]\nmax_modes = 6\ntrack_modes = 2\n{_inline("heavy")}')
    run = run_study(load_study(path))
    assert run.ok, run.error
    for joint in ("locked", "free"):
        d = run.result.data[f"heavy/{joint}"]
        err = d["frequency_error_rel"]
        # round-off of a generalised symmetric eigenproblem: ~1e-12 relative; the bases are nested, so
        # each eigenvalue can only fall as n grows (Cauchy interlacing)
        assert np.nanmin(err) > -1e-10
        for j in range(2):
            col = err[j:, j]
            assert np.all(np.diff(col) <= 1e-10 * np.abs(col[:-1]) + 1e-14)
        assert err[5, 0] < 1e-3 and err[5, 1] < 1e-2
        assert 1 - d["one_minus_mac"][5, 0] > 0.9999
        rig = load_study(path).rig("heavy")
        tip = rig.tip_mass if joint == "locked" else FsmsModel(rig, 1).free_joint_tip_mass(0.0)
        fe = fe_cantilever_frequencies(rig.beam.length, rig.beam.EI, rig.beam.mass_per_length, tip, 2, 60)
        # 60 Hermite elements converge as h^4: ~1e-8 relative on the first two modes
        np.testing.assert_allclose(d["exact_rad_s"], fe, rtol=1e-6)
    tables = {t.name: t for t in run.result.tables}
    assert len(tables["convergence"].rows) == 2 * 6 and len(tables["shapes"].rows) == 2 * 2
    assert {f.family for f in run.result.figures} == {"frequency_convergence", "shape_convergence", "mode_shapes"}


# --------------------------------------------------------------------------- paper reproduction
def test_paper_reproduction_numbers(tmp_path: Path) -> None:
    """The decay measured on the exact free response matches ln(50)/(ζω1); ζ is identified back; the
    observation table states Table 1's factor-10 I; a non-preset rig works the same way."""
    path = _study_file(tmp_path, "paper-reproduction",
                       'rigs = ["paper-table1", "stiff"]\nmodes = 2\nduration_s = 30.0\ndt_s = 0.002\n'
                       + _inline("stiff"))
    run = run_study(load_study(path))
    assert run.ok, run.error
    obs, dec = run.result.data["observations"], run.result.data["decay"]
    section = 0.0254 * 0.0052**3 / 12  # the listed section, by hand
    assert obs["paper-table1"]["I_m4"] / section == pytest.approx(2.97e-9 / section, rel=1e-12)
    assert obs["paper-table1"]["I_m4"] / section == pytest.approx(9.98, abs=0.01)
    for lab in ("paper-table1", "stiff"):
        d = dec[lab]
        z, w = d["zeta1"], d["omega1_rad_s"]
        assert z == pytest.approx(load_study(path).rig(lab).beam.damping_ratios(1)[0], rel=1e-9)
        predicted = np.log(50) / (z * w)
        if predicted < 30.0 - 1.0:
            # the peak envelope is sampled once per period (2π/ω) and starts from the static shape, whose
            # faster higher modes add ~1 % to the first peak: one period plus 1 % of the decay time
            assert d["decay_s"] == pytest.approx(predicted, abs=2 * np.pi / w + 0.01 * predicted)
        # log decrement over many cycles of a single dominant mode: exact up to the residue of mode 2
        # in the first counted peak, < 0.5 % here
        assert d["zeta_identified"] == pytest.approx(z, rel=5e-3)
    rows = {r[0]: r for r in next(t for t in run.result.tables if t.name == "observations").rows}
    assert rows["second moment of area I"][3] == 2.97e-9
    # decay time ∝ 1/(ζ ω) at the same ω: the ideal ratio is ζ_ol / ζ_target
    ratio = rows["closed-loop / open-loop decay time, ideal"][3]
    assert ratio == pytest.approx(obs["paper-table1"]["zeta"] / 0.02, rel=1e-12)


# --------------------------------------------------------------------------- dask
def test_dask_local_cluster_runs_the_same_cases(tmp_path: Path) -> None:
    """Through a Dask LocalCluster (worker processes) the results equal the serial ones and a failing
    case is reported, not dropped."""
    distributed = pytest.importorskip("distributed")
    path = _study_file(tmp_path, "modal-convergence", 'rigs = ["unitau"]\nmax_modes = 3\njoints = ["free"]')
    toy = load_study(write_toy(tmp_path, extra='count = 2\nfail = ["c1"]'))
    study = load_study(path)
    serial = run_study(study)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with Executors(scheduler=cluster.scheduler_address) as ex:
            remote = run_study(study, ex)
            toy_run = run_study(toy, ex)
    for key in serial.outcomes:
        a, b = serial.outcomes[key].value, remote.outcomes[key].value
        assert np.array_equal(a["omega_rad_s"], b["omega_rad_s"])
    assert remote.result.summary == serial.result.summary
    assert [o.key for o in toy_run.outcomes.failed] == ["unitau/c1"]
    assert toy_run.outcomes["unitau/c1"].error == "ValueError: deliberate failure of c1"
    assert toy_run.outcomes["unitau/c0"].ok


# --------------------------------------------------------------------------- the command
def test_cli_list_and_bad_input(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    assert main(["study", "--list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert "modal-convergence" in listed and "paper-reproduction" in listed
    assert main(["study", "no-such-study"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-study" in err[0]
    assert main(["study", "modal-convergence", "--jobs", "0"]) == 2
    assert main(["study"]) == 2


@pytest.mark.parametrize("flag", ["--list", "--all"])
def test_cli_no_studies_found_is_an_error(flag: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    # An empty ./studies is the study folder (it shadows the package's): nothing to list is exit 2, not 0.
    (tmp_path / "studies").mkdir()
    monkeypatch.chdir(tmp_path)
    assert main(["study", flag]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == "" and len(err) == 1 and "studies" in err[0] and "none found" in err[0]


def test_cli_runs_reports_caches_and_fails_loudly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two studies through the command: a failing toy case gives exit 1 and shows in the index; the
    reports pass the checks; an unchanged study is not rerun; a changed one is."""
    from fsms_design.report.check import check_reports

    good = _study_file(tmp_path, "modal-convergence", 'rigs = ["unitau"]\nmax_modes = 2\ntrack_modes = 1\n'
                                                      'joints = ["locked"]\nfigures = ["frequency_convergence"]')
    toy = write_toy(tmp_path, extra='count = 2\nfail = ["c1"]')
    out, cache = tmp_path / "reports", tmp_path / "cache"
    args = ["study", str(good), str(toy), "--out", str(out), "--cache", str(cache), "--jobs", "1", "--json"]
    assert main(args) == 1
    res = json.loads(capsys.readouterr().out)
    assert res["studies"]["modal-convergence"]["ok"] and not res["studies"]["toy"]["ok"]
    failed = [{"key": "unitau/c1", "error": "ValueError: deliberate failure of c1"}]
    assert res["studies"]["toy"]["failed_cases"] == failed
    assert check_reports(out, expect=["modal-convergence", "toy"]) == []
    index = (out / "index.html").read_text()
    assert "1 of 2 cases failed" in index and "deliberate failure of c1" in index
    assert main(args) == 1
    again = json.loads(capsys.readouterr().out)["studies"]
    assert again["modal-convergence"]["status"] == "unchanged"  # complete, successful, same key: kept
    assert again["toy"]["cached"] == 1  # the failed study reruns; its good case comes from the cache
    good.write_text(good.read_text().replace("max_modes = 2", "max_modes = 3"))
    assert main(args) == 1
    third = json.loads(capsys.readouterr().out)["studies"]["modal-convergence"]
    assert third["status"] == "ok" and third["cached"] == 3 and third["cases"] == 4  # n=1,2 + exact reused
