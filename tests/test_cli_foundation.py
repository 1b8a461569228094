"""The foundation commands (modal, check-params) end to end, and the output helpers."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsms_design import __version__
from fsms_design.cli import main
from fsms_design.io import dumps, to_jsonable, write_atomic, write_json_atomic, write_text_atomic
from fsms_design.modes import cantilever_tip_mass_frequencies
from tests.conftest import joint_inertia, make_rig


def _json_run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    assert main(argv) == 0
    out = capsys.readouterr()
    assert out.err == ""
    doc = json.loads(out.out)  # all of stdout is exactly one JSON object
    assert isinstance(doc, dict)
    return doc


HEAVY_TOML = """\
# a rig that is not a preset: longer, thinner beam, heavy link, hub mass, per-mode damping
[beam]
length = 1.2
thickness = 0.004
mass_per_length = 0.27
damping_ratio = [0.004, 0.011, 0.017, 0.023, 0.031, 0.037, 0.041, 0.047]
[link]
mass = 1.2
length = 0.45
inertia = 0.02
hub_mass = 0.3
"""


def test_modal_json_locked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "heavy.toml"
    path.write_text(HEAVY_TOML, encoding="utf-8")
    doc = _json_run(["modal", "--config", str(path), "--modes", "8", "--json"], capsys)
    assert {"frequencies_rad_s", "frequencies_hz", "damping_ratios", "exact_rad_s"} <= set(doc)
    w = np.array(doc["frequencies_rad_s"])
    assert len(w) == 8 and np.all(np.diff(w) > 0)  # flexible modes only, ascending
    np.testing.assert_allclose(doc["frequencies_hz"], w / (2 * math.pi), rtol=1e-15)
    # the per-mode damping list, in order, to eigenvalue round-off
    # (the eigenvalue round-off grows with ω_8/ω_1 and with the mass matrix's conditioning: measured 1.1e-11
    # at mode 8 with one LAPACK build (AMD EPYC), below 1e-12 with another; 1e-10 leaves a margin of 10)
    zeta = [0.004, 0.011, 0.017, 0.023, 0.031, 0.037, 0.041, 0.047]
    np.testing.assert_allclose(doc["damping_ratios"], zeta, rtol=0, atol=1e-10)
    rig = make_rig("unitau").with_values(beam={"length": 1.2, "thickness": 0.004, "mass_per_length": 0.27},
                                         link={"mass": 1.2, "length": 0.45, "inertia": 0.02, "hub_mass": 0.3})
    exact = cantilever_tip_mass_frequencies(rig.beam, 1.5, 8)
    np.testing.assert_allclose(doc["exact_rad_s"], exact, rtol=1e-13)
    # 8 assumed modes: first two within 0.1 % / 0.5 % of exact (measured 8e-5 and 8e-4), from above
    err = w[:2] / exact[:2] - 1
    assert np.all(err > 0) and err[0] < 1e-3 and err[1] < 5e-3
    assert doc["joint"] == "locked" and doc["modes"] == 8 and doc["tip_mass_kg"] == pytest.approx(1.5)
    assert doc["config"] == str(path)


def test_modal_json_free_at_angle(capsys: pytest.CaptureFixture[str]) -> None:
    doc = _json_run(["modal", "--config", "unitau", "--modes", "3", "--joint", "free", "--angle", "0.7", "--json"],
                    capsys)
    rig = make_rig("unitau")
    m_r, l_r, j_r = rig.link.mass, rig.link.length, joint_inertia(rig)
    m_eff = rig.link.hub_mass + m_r - (0.5 * m_r * l_r * math.cos(0.7)) ** 2 / (0.25 * m_r * l_r**2 + j_r)
    assert doc["tip_mass_kg"] == pytest.approx(m_eff, rel=1e-12)
    np.testing.assert_allclose(doc["exact_rad_s"], cantilever_tip_mass_frequencies(rig.beam, m_eff, 3), rtol=1e-13)
    assert len(doc["frequencies_rad_s"]) == len(doc["damping_ratios"]) == 3
    assert len(doc["rigid_eigenvalues"]) == 2 and doc["angle_rad"] == 0.7


def test_modal_text_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["modal", "--config", "paper-table1", "--modes", "3"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("Modal analysis of paper-table1: 3 assumed mode(s), joint locked")
    rows = [line.split() for line in out[2:5]]
    assert [r[0] for r in rows] == ["1", "2", "3"]
    first = float(rows[0][1])
    assert first == pytest.approx(48.25, rel=2e-3)  # ≈ 48 rad/s with Table 1's literal I (docs/model.rst item 2)


def test_console_script_in_subprocess(tmp_path: Path) -> None:
    """The real entry point: exit 2, one stderr line and no traceback; --json is clean JSON."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[beam]\nlength = -1.0\n", encoding="utf-8")
    env_cmd = [sys.executable, "-m", "fsms_design"]
    proc = subprocess.run([*env_cmd, "modal", "--config", str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "beam.length = -1.0" in proc.stderr and "in [0.01, 100] [m]" in proc.stderr
    proc = subprocess.run([*env_cmd, "modal", "--modes", "2", "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stderr == ""
    assert len(json.loads(proc.stdout)["frequencies_rad_s"]) == 2


def test_help_and_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and __version__ in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main(["modal", "--help"])
    assert info.value.code == 0 and "--joint" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main([])
    assert info.value.code == 2 and len(capsys.readouterr().err.splitlines()) == 1


# --------------------------------------------------------------------------- io
def test_json_helpers() -> None:
    data = {"a": np.arange(3), "b": np.float64(1.5), "c": (np.int64(2), np.bool_(True)), 4: 1 + 2j}
    assert to_jsonable(data) == {"a": [0, 1, 2], "b": 1.5, "c": [2, True], "4": [1.0, 2.0]}
    assert json.loads(dumps(data))["a"] == [0, 1, 2]
    with pytest.raises(ValueError):
        dumps({"x": float("nan")})  # NaN is not JSON


def test_atomic_writes(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.json"
    write_json_atomic(target, {"x": np.array([1.0, 2.0])})
    assert json.loads(target.read_text()) == {"x": [1.0, 2.0]}
    write_text_atomic(target, "old")

    def failing(fh) -> None:
        fh.write(b"half a fi")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_atomic(target, failing)
    assert target.read_text() == "old"  # a failed write leaves the previous file intact
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]  # and no temp file
