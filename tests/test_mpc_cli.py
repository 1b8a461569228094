"""``fsms-design simulate --controller mpc|mpc-ltv|nmpc``: JSON result and bad input."""

from __future__ import annotations

import json

import pytest

from fsms_design.cli import main


def test_simulate_mpc_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["simulate", "--controller", "mpc", "--ideal", "--joint-limit", "0.1", "--amplitude", "0.05",
               "--duration", "2", "--horizon", "30", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["status"] == "ok"
    assert out["joint_limit_rad"] == 0.1
    assert out["peak_joint_rad"] <= 1.01 * 0.1  # the 50 mm pluck drives the LQR to 0.15 rad
    mpc = out["mpc"]
    assert mpc["fallbacks"] == {"shifted_plan": 0, "lqr": 0, "zero": 0} and mpc["infeasible_steps"] == 0
    assert mpc["steps"] == 201  # a 1 ms loop, the MPC every 10 ms, t = 0..2 s
    assert mpc["solve_ms_median"] > 0 and mpc["description"]["horizon"] == 30


@pytest.mark.parametrize(("argv", "needle"), [
    (["--controller", "mpc", "--joint-limit", "2"], "--joint-limit = 2.0: expected a finite number in [0.001, 1.5708)"),
    (["--controller", "nmpc", "--horizon", "0"], "--horizon = 0: expected an integer in [1, 2000]"),
    (["--controller", "lqr", "--joint-limit", "0.2"], "--joint-limit needs --controller"),
    (["--controller", "mpc", "--gains", "g.json"], "--gains does not apply"),
])
def test_simulate_mpc_bad_input(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    rc = main(["simulate", "--duration", "0.1", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1
