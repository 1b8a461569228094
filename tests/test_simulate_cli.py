"""``fsms-design simulate``: JSON keys, written series, the Eq. 28 run, and bad input (exit 2, one line)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.design import tune
from fsms_design.io import write_json_atomic

from .conftest import make_model

KEYS = ("status", "estimated_damping_ratio", "settling_time_s", "peak_joint_rad", "peak_voltage_v", "rms_voltage_v",
        "series", "linear_damping_ratio", "damping_difference_rel", "saturation")


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FSMS_CACHE", str(tmp_path_factory.mktemp("fsms-cache-cli")))
        yield


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["simulate", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_and_series(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_dir = tmp_path / "run"
    code, out, err = _run(capsys, "--controller", "imsc", "--zeta", "0.05", "--duration", "6", "--json",
                          "--out", str(out_dir), "--seed", "2")
    assert code == 0, err
    s = json.loads(out)
    for k in KEYS:
        assert k in s
    assert s["status"] == "ok" and s["backend"] in ("compiled", "casadi")
    assert s["estimated_damping_ratio"] == pytest.approx(0.05, rel=0.1)
    assert s["linear_damping_ratio"] == pytest.approx(0.05, rel=1e-6)
    assert s["peak_voltage_v"] > 0 and s["rms_voltage_v"] > 0
    csv = Path(s["series"]["csv"])
    npz = Path(s["series"]["npz"])
    assert csv.parent == out_dir and npz.exists() and (out_dir / "summary.json").exists()
    header = csv.read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "tip_deflection_m" in header and "voltage_v" in header
    data = np.load(npz)["data"]
    assert data.shape == (6001, len(header))
    assert json.loads((out_dir / "summary.json").read_text())["status"] == "ok"


def test_ideal_eq28_is_singular_not_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "--controller", "eq28", "--ideal", "--duration", "10", "--json")
    s = json.loads(out)
    assert code == 0 and s["status"] == "singular_M_rf" and s["backend"] in ("compiled", "casadi")
    assert 0.15 < abs(s["joint_drift_rate_rad_s"]) < 0.25
    assert s["peak_voltage_v"] is None  # the ideal loop has no motor
    code, out, _ = _run(capsys, "--controller", "eq28-joint", "--ideal", "--duration", "20", "--json",
                        "--ideal-integrator", "cvodes")
    s = json.loads(out)
    assert s["status"] == "ok" and s["backend"] == "cvodes" and abs(s["joint_drift_rate_rad_s"]) < 1e-3


def test_gains_file_and_text_output(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    model = make_model("unitau", 2)
    gains = write_json_atomic(tmp_path / "g.json", tune(model, "lqr", 0.04).to_json())
    code, out, err = _run(capsys, "--modes", "2", "--controller", "lqr", "--gains", str(gains), "--duration", "2",
                          "--disturbance", "tip-doublet", "--amplitude", "1.5", "--estimator", "least-squares")
    assert code == 0, err
    assert "status: ok" in out and "tip-doublet 1.5" in out and "least-squares" in out


BAD = [
    ("--zeta", "1.5"), ("--zeta", "nan"), ("--duration", "-1"), ("--duration", "inf"), ("--sample-time", "0"),
    ("--modes", "0"), ("--modes", "13"), ("--seed", "-3"), ("--amplitude", "nan"), ("--controller", "magic"),
    ("--estimator", "static", "--modes", "2"), ("--estimator", "least-squares", "--modes", "4"),
    ("--controller", "none", "--gains", "g.json"), ("--controller", "imsc", "--gains", "missing.json"),
    ("--config", "no-such-rig"), ("--disturbance", "kick"), ("--duration", "abc"),
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(b) for b in BAD])
def test_bad_input_exits_2_with_one_line(argv: tuple[str, ...], capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "g.json").write_text("{}")
    out_dir = tmp_path / "never"
    try:
        code = main(["simulate", *argv, "--out", str(out_dir), "--duration", "0.5"]
                    if "--duration" not in argv else ["simulate", *argv, "--out", str(out_dir)])
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert not out_dir.exists()


def test_out_must_be_a_directory(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    code, out, err = _run(capsys, "--out", str(f), "--duration", "0.1")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
