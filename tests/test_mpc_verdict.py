"""Every MPC run states how it went: a Verdict of the shared vocabulary with the counts behind it.

The loops step the nonlinear accel-driven model (``numerics.accel_step``) with ideal state
feedback; solver failures are forced by starving OSQP of iterations, as in the fallback tests.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.mpc import LinearMpc, MpcController, MpcDescription, build_controller
from fsms_design.numerics import accel_step, pluck_state
from fsms_design.status import Status
from tests.conftest import make_model

STARVED = {"max_iter": 1, "eps_abs": 1e-15, "eps_rel": 1e-15}  # every solve stops unsolved


@pytest.fixture(scope="module")
def desc() -> MpcDescription:
    return MpcDescription.from_rig(make_model("unitau", 1), joint_limit=0.2, horizon=15, sample_time=0.01)


def _run(ctrl: MpcController, x: np.ndarray, steps: int, k0: int = 0) -> np.ndarray:
    ts = ctrl.description.settings.sample_time
    step = accel_step(ctrl.description.model, ts)
    for k in range(k0, k0 + steps):
        x = np.asarray(step(x, ctrl.command(x, k * ts))).ravel()
    return x


@pytest.mark.parametrize("kind", ["mpc", "mpc-ltv", "nmpc"])
def test_a_clean_run_is_ok_with_its_worst_step_and_period(desc: MpcDescription, kind: str) -> None:
    ctrl = build_controller(kind, desc)
    _run(ctrl, pluck_state(desc.model, 0.01), 12)
    st = ctrl.stats()
    assert st["fallbacks_total"] == 0 and st["infeasible_steps"] == 0  # the case is clean
    verdict = st["verdict"]
    assert verdict["status"] == "ok" and verdict["reason"].startswith("all 12 MPC steps solved within tolerance")
    assert st["period_ms"] == pytest.approx(10.0)
    assert verdict["numbers"]["solve_ms_max"] == st["solve_ms_max"] == float(ctrl.solve_times_ms.max())
    json.dumps(st)  # plain values only


def test_fallbacks_are_a_warning_with_the_counts(desc: MpcDescription) -> None:
    ctrl = LinearMpc(desc)
    x = _run(ctrl, pluck_state(desc.model, 0.03), 3)
    ctrl.solver.update_settings(**STARVED)
    _run(ctrl, x, 5, k0=3)
    v = ctrl.verdict()
    assert v.status is Status.WARNING
    assert dict(v.numbers) | {"solve_ms_max": None} == {
        "steps": 8, "solved": 3, "fallbacks": 5, "infeasible_steps": 0, "solve_ms_max": None, "period_ms": 10.0,
        "steps_over_period": 0, "time_limit_steps": 0}
    assert v.reason == "5 of 8 MPC steps fell back (shifted_plan 5; rejected: solver_status 5)"


def test_no_solved_step_is_a_failure(desc: MpcDescription) -> None:
    ctrl = LinearMpc(desc)
    ctrl.solver.update_settings(**STARVED)
    _run(ctrl, pluck_state(desc.model, 0.03), 3)
    ctrl.command(np.full(desc.nx, np.nan), 0.03)
    v = ctrl.verdict()
    assert v.status is Status.FAILED and v.numbers["solved"] == 0 and v.numbers["fallbacks"] == 4
    assert v.reason.startswith("no MPC step was solved: 4 of 4 MPC steps fell back (lqr 3, zero 1; "
                               "rejected: solver_status 3, invalid_state 1); last: invalid_state")
    assert "\n" not in v.reason


def test_unmet_soft_limits_are_a_warning() -> None:
    """Started beyond the stop and moving out, the plan cannot meet the joint limit: solved, but said."""
    d = MpcDescription.from_rig(make_model("unitau", 2), joint_limit=0.1, horizon=30, amplifier_limits=False)
    ctrl = LinearMpc(d)
    ctrl.command(pluck_state(d.model, 0.02, 0.13) + np.r_[0, 0, 0, 0.5, 0, 0], 0.0)
    v = ctrl.verdict()
    assert v.status is Status.WARNING and v.numbers["fallbacks"] == 0
    assert v.reason == "1 of 1 solved steps could not meet the soft limits (slack > 0.001)"


def test_before_any_step_the_verdict_says_so(desc: MpcDescription) -> None:
    v = LinearMpc(desc).verdict()
    assert v.status is Status.WARNING and v.reason == "no MPC step has run"


def test_simulate_reports_the_verdict(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--controller", "mpc", "--duration", "0.5", "--json"]) == 0
    mpc = json.loads(capsys.readouterr().out)["mpc"]
    assert mpc["verdict"]["status"] == "ok"
    assert mpc["verdict"]["numbers"]["steps"] == mpc["steps"] >= 50  # 0.5 s of 10 ms steps
    assert mpc["period_ms"] == pytest.approx(10.0)  # the preset's 10 ms over the 1 ms loop
