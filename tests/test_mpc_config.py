"""The ``[mpc]`` configuration section drives the MPC description and the simulate command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fsms_design.cli import main
from fsms_design.config import load_rig
from fsms_design.model import FsmsModel
from fsms_design.mpc import MpcDescription


def test_description_takes_the_rig_section_and_overrides() -> None:
    rig = load_rig().with_values(mpc={"joint_limit": 0.3, "horizon": 20, "rate_limit": 2.0})
    desc = MpcDescription.from_rig(FsmsModel(rig, 1))
    assert (desc.settings.joint_limit, desc.settings.horizon, desc.settings.rate_limit) == (0.3, 20, 2.0)
    # An explicit override wins over the file, and absent optional keys stay derived.
    desc2 = MpcDescription.from_rig(FsmsModel(rig, 1), joint_limit=0.25)
    assert desc2.settings.joint_limit == 0.25
    assert desc2.settings.accel_limit is None and desc2.motor_limits.accel_limit > 0


def test_simulate_uses_the_file_limit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[mpc]\njoint_limit = 0.2\nhorizon = 20\n")
    code = main(["simulate", "--config", str(cfg), "--controller", "mpc", "--duration", "1", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["joint_limit_rad"] == 0.2


@pytest.mark.parametrize("body, key", [("horizon = 0", "mpc.horizon"), ("joint_limit = 2.0", "mpc.joint_limit"),
                                       ("slack_l1 = -1.0", "mpc.slack_l1"), ("speed = 1.0", "mpc.speed")])
def test_bad_mpc_keys_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str,
                                          key: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(f"[mpc]\n{body}\n")
    code = main(["simulate", "--config", str(cfg), "--controller", "mpc", "--duration", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0]
