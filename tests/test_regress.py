"""``fsms-design regress``: what ``tune --out`` records, exit 0 unchanged, 1 when the rig moved, 2 on bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from fsms_design.cli import main
from fsms_design.config import load_rig
from fsms_design.design import load_gains
from fsms_design.gains import DEFAULT_RTOL, read_record


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse errors
        code = int(exc.code)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One ``tune --out`` file (LQR, 2 modes, at an angle), written once for the module."""
    path = tmp_path_factory.mktemp("gains") / "gains.json"
    assert main(["tune", "--modes", "2", "--zeta", "0.05", "--method", "lqr", "--angle", "0.2", "--json",
                 "--out", str(path)]) == 0
    return path


@pytest.fixture
def gains(recorded: Path, tmp_path: Path) -> Path:
    """A private copy of the recorded file (tests edit and rewrite it)."""
    return Path(shutil.copy(recorded, tmp_path / "gains.json"))


def heavier_rig(tmp_path: Path, factor: float = 1.05) -> Path:
    """A user rig file: the default rig with the link mass changed by ``factor``."""
    mass = load_rig("unitau").link.mass * factor
    path = tmp_path / "heavier.toml"
    path.write_text(f'base = "unitau"\n[link]\nmass = {mass!r}\n')
    return path


def test_tune_out_records_the_design_the_rig_and_the_code(recorded: Path) -> None:
    obj = json.loads(recorded.read_text())
    assert (obj["method"], obj["zeta_target"], obj["n"], obj["q_r0"]) == ("lqr", 0.05, 2, 0.2)
    assert set(obj["code_version"]) == {"fsms_design", "commit"}
    rec = read_record(recorded)
    # The whole rig is recorded: rebuilt from the file it equals the rig tune designed for.
    assert rec.rig == load_rig("unitau", modes=2)
    assert rec.loop_prediction is not None and rec.loop_prediction["available"]


def test_unchanged_rig_and_code_exit_0(capsys, gains: Path) -> None:
    code, out, err = run_cli(capsys, "regress", str(gains), "--json")
    assert code == 0 and err == "", err
    rep = json.loads(out)
    assert rep["ok"] and rep["moved"] == [] and rep["rig_changes"] == []
    assert rep["compared"] >= 6 + 8 + 4 + 6 + 10  # K, G_P/G_D, mode zeta/omega, eigenvalues, 5 loop modes x 2
    # Same code, same rig, same machine: the LQR weight search and every factorisation repeat
    # exactly, so nothing moves even by round-off far below the default tolerance.
    assert rep["largest"]["relative"] < 1e-3 * DEFAULT_RTOL
    code, out, _ = run_cli(capsys, "regress", str(gains))
    assert code == 0 and "ok: all" in out


def test_link_mass_plus_5_percent_exit_1_with_a_table(capsys, gains: Path, tmp_path: Path) -> None:
    rig = heavier_rig(tmp_path)
    code, out, err = run_cli(capsys, "regress", str(gains), "--config", str(rig))
    assert code == 1 and err == ""
    assert "MOVED:" in out and "rig changed: link.mass: 0.45 -> 0.4725" in out
    for name in ("K[q_f1]", "G_P[1,1]", "mode 1 omega", "loop mode 1 omega"):
        assert name in out
    code, out, _ = run_cli(capsys, "regress", str(gains), "--config", str(rig), "--json")
    rep = json.loads(out)
    assert code == 1 and not rep["ok"]
    moved = {r["name"]: r for r in rep["moved"]}
    # The first frequency goes like 1/sqrt(tip mass) (Rayleigh): 5 % more mass, about 2.4 % lower
    # (a little less: the beam's own mass does not change); K moves by percents.
    assert 0.015 < moved["mode 1 omega"]["relative"] < 0.025
    assert max(r["relative"] for n, r in moved.items() if n.startswith("K[")) > 1e-2
    # The same change made in the file's own recorded rig is found without --config.
    obj = json.loads(gains.read_text())
    obj["rig"]["values"]["link"]["mass"] *= 1.05
    gains.write_text(json.dumps(obj))
    code, out, _ = run_cli(capsys, "regress", str(gains))
    assert code == 1 and "K[q_r]" in out


def test_tolerance_decides(capsys, gains: Path, tmp_path: Path) -> None:
    # A 1e-4 change of the link mass moves the gains by about 1e-4: caught at 1e-6, accepted at 1e-2.
    rig = heavier_rig(tmp_path, 1.0001)
    assert run_cli(capsys, "regress", str(gains), "--config", str(rig))[0] == 1
    assert run_cli(capsys, "regress", str(gains), "--config", str(rig), "--rtol", "1e-2")[0] == 0


def test_update_rewrites_atomically(capsys, gains: Path, tmp_path: Path) -> None:
    rig = heavier_rig(tmp_path)
    code, out, _ = run_cli(capsys, "regress", str(gains), "--config", str(rig), "--update")
    assert code == 0 and "updated" in out
    assert not [p.name for p in gains.parent.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert load_gains(gains).method == "lqr"
    assert read_record(gains).rig.link.mass == pytest.approx(0.4725)
    assert run_cli(capsys, "regress", str(gains), "--config", str(rig))[0] == 0
    assert run_cli(capsys, "regress", str(gains))[0] == 0  # the file now records the heavier rig


@pytest.mark.parametrize("content, expect", [
    ("{not json", "invalid JSON"),
    ('{"format": "something-else"}', "format"),
    ("[1, 2, 3]", "expected a JSON object"),
])
def test_malformed_file_exit_2(capsys, tmp_path: Path, content: str, expect: str) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    code, out, err = run_cli(capsys, "regress", str(bad))
    assert code == 2 and out == "" and expect in err and len(err.strip().splitlines()) == 1


def test_bad_input_exit_2(capsys, gains: Path, tmp_path: Path) -> None:
    code, _, err = run_cli(capsys, "regress", str(tmp_path / "missing.json"))
    assert code == 2 and "missing.json" in err
    code, _, err = run_cli(capsys, "regress", str(gains), "--rtol", "0")
    assert code == 2 and "--rtol" in err
    obj = json.loads(gains.read_text())
    rig_block = obj.pop("rig")  # a file that does not record its rig needs --config
    gains.write_text(json.dumps(obj))
    code, _, err = run_cli(capsys, "regress", str(gains))
    assert code == 2 and "--config" in err
    assert run_cli(capsys, "regress", str(gains), "--config", "unitau")[0] == 0
    obj["rig"] = rig_block
    obj["rig"]["values"]["link"]["mass"] = -1.0  # a recorded rig is checked like a rig file
    gains.write_text(json.dumps(obj))
    code, _, err = run_cli(capsys, "regress", str(gains))
    assert code == 2 and "link.mass" in err
