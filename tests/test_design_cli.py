"""``fsms-design tune``: the JSON object, ``--out`` files read back by ``load_gains``, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.design import load_gains
from fsms_design.errors import InputError
from fsms_design.linearize import linearize
from tests.conftest import make_model


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = main(["tune", *argv])
    except SystemExit as exc:  # argparse errors
        code = int(exc.code)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("method", ["imsc", "place", "lqr", "lmi"])
def test_json_object_and_out_file(capsys, tmp_path: Path, method: str) -> None:
    out_file = tmp_path / "sub" / "gains.json"
    code, out, err = run_cli(capsys, "--config", "paper-table1", "--modes", "2", "--zeta", "0.12",
                             "--method", method, "--angle", "0.3", "--json", "--out", str(out_file))
    assert code == 0 and err == ""
    obj = json.loads(out)
    for key in ("method", "zeta_target", "K", "G_P", "G_D", "closed_loop", "achieved_min_damping"):
        assert key in obj
    assert obj["method"] == method and obj["zeta_target"] == 0.12 and obj["q_r0"] == 0.3
    assert len(obj["K"]) == 6 and np.shape(obj["G_P"]) == (2, 2) and np.shape(obj["G_D"]) == (2, 2)
    cl = obj["closed_loop"]
    assert np.shape(cl["eigenvalues"]) == (6, 2) and len(cl["damping_ratios"]) == 2
    assert obj["states"] == ["q_r", "q_f1", "q_f2", "dq_r", "dq_f1", "dq_f2"]
    assert json.loads(out_file.read_text()) == obj  # --out writes the same object
    res = load_gains(out_file)
    model = make_model("paper-table1", 2)
    lin = linearize(model, 0.3, "design")
    eigs = np.linalg.eigvals(np.asarray(lin.A) - np.asarray(lin.B) @ res.K[None, :])
    ref = np.array([complex(*e) for e in cl["eigenvalues"]])
    # JSON keeps 17 significant digits: the eigenvalues of the read-back K match to round-off.
    assert np.max(np.min(np.abs(eigs[:, None] - ref[None, :]), axis=1) / np.abs(eigs)) < 1e-9
    assert res.info["config"] == "paper-table1"
    assert not list(out_file.parent.glob(".*.tmp"))  # atomic write left no temporary file


def test_readable_table(capsys) -> None:
    code, out, err = run_cli(capsys, "--zeta", "0.1", "--method", "imsc", "--modes", "2")
    assert code == 0 and err == ""
    assert "least flexible damping" in out and "MISSED" in out  # IMSC with 2 modes: spillover
    assert "dq_f2" in out and "warning: target missed" in out


@pytest.mark.parametrize("argv", [
    ("--zeta", "0", "--method", "place"),
    ("--zeta", "1", "--method", "imsc"),
    ("--zeta", "-0.2", "--method", "lqr"),
    ("--zeta", "nan", "--method", "lmi"),
    ("--zeta", "0.1", "--method", "place", "--angle", "1.5708"),
    ("--zeta", "0.1", "--method", "imsc", "--angle", "-1.6"),
    ("--zeta", "0.95", "--method", "lqr", "--modes", "3"),
    ("--zeta", "0.1", "--method", "lqr", "--modes", "0"),
    ("--zeta", "0.1", "--method", "hinf"),
    ("--zeta", "0.1", "--method", "place", "--config", "no-such-rig"),
    ("--zeta", "abc", "--method", "place"),
])
def test_bad_input_is_one_line_exit_2_no_file(capsys, tmp_path: Path, argv: tuple[str, ...]) -> None:
    out_file = tmp_path / "gains.json"
    code, out, err = run_cli(capsys, *argv, "--out", str(out_file))
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out_file.exists() and not list(tmp_path.iterdir())


def test_entry_point_exit_status(tmp_path: Path) -> None:
    out_file = tmp_path / "g.json"
    proc = subprocess.run([sys.executable, "-m", "fsms_design", "tune", "--zeta", "0.1", "--method", "place",
                           "--angle", "1.57", "--out", str(out_file)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "cos q_r0" in proc.stderr
    assert not out_file.exists()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "g.json"
    p.write_text(text)
    return p


def test_load_gains_rejects_bad_files(tmp_path: Path, capsys) -> None:
    good = tmp_path / "good.json"
    assert run_cli(capsys, "--zeta", "0.1", "--method", "place", "--out", str(good))[0] == 0
    obj = json.loads(good.read_text())
    bad = {
        "not json": "{",
        "wrong format": json.dumps({**obj, "format": "something"}),
        "short K": json.dumps({**obj, "K": obj["K"][:-1]}),
        "nan K": json.dumps({**obj, "K": [None, *obj["K"][1:]]}),
        "bad method": json.dumps({**obj, "method": "pid"}),
        "no closed loop": json.dumps({k: v for k, v in obj.items() if k != "closed_loop"}),
        "array": "[1, 2]",
    }
    for why, text in bad.items():
        with pytest.raises(InputError) as info:
            load_gains(_write(tmp_path, text))
        assert "\n" not in str(info.value), why
    with pytest.raises(InputError, match="readable"):
        load_gains(tmp_path / "missing.json")
    assert load_gains(good).method == "place"
