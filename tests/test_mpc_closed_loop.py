"""MPC closed loops around the nonlinear acceleration-driven model (ideal sensors and servo).

The loop is the simulator's sampled ideal loop (:func:`fsms_design.sim.simulate` with
``ideal=True`` and an explicit initial state: the command held over each sample, RK4 substeps
of the nonlinear model); the realistic loop calls the same controllers through the
``VibrationLaw`` protocol.
Rigs: a weak-amplifier variant of the default rig (so that joint, rate, acceleration and
voltage limits all bind) and non-preset rigs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsms_design.model import FsmsModel
from fsms_design.mpc import (
    LinearMpc,
    MpcDescription,
    Nmpc,
    SaturatedLqr,
    VibrationLaw,
    build_controller,
)
from fsms_design.numerics import accel_step, pluck_state
from fsms_design.plant import DisturbanceSpec, motor_effort
from fsms_design.sim import SimulationResult, SimulationSpec, simulate
from tests.conftest import make_model, make_rig


@pytest.fixture(scope="module")
def weak_desc() -> MpcDescription:
    """Default rig on a 1.5 V amplifier: a_max ≈ 19 rad/s², rate limit 0.75 rad/s, n = 2."""
    m = FsmsModel(make_rig("unitau").with_values(motor={"voltage_limit": 1.5}), 2)
    return MpcDescription.from_rig(m, joint_limit=0.1, horizon=50, sample_time=0.01)


def _ideal_loop(m: FsmsModel, law: VibrationLaw, x0: np.ndarray, duration: float,
                sample_time: float) -> SimulationResult:
    """The sampled ideal loop from ``x0``: samples ``t_k = k Ts <= duration``, one command at each.

    On the MPC's own model (``P = n``): these tests check the controllers, not spillover.
    """
    return simulate(SimulationSpec(m, law, disturbance=DisturbanceSpec("none"), ideal=True, initial_state=x0,
                                   duration=duration, sample_time=sample_time, plant_modes=m.n))


def _beam_energy(m: FsmsModel, x: np.ndarray) -> np.ndarray:
    n = m.n
    q_f, dq_f = x[..., 1 : n + 1], x[..., n + 2 :]
    return (0.5 * np.einsum("...i,ij,...j->...", dq_f, m.M_ff_locked, dq_f)
            + 0.5 * np.einsum("...i,ij,...j->...", q_f, m.K_ff, q_f))


def test_limits_hold_where_the_lqr_exceeds_them(weak_desc: MpcDescription) -> None:
    d = weak_desc
    m = d.model
    x0 = pluck_state(m, 0.045)
    lqr = _ideal_loop(m, SaturatedLqr(d), x0, 5.0, d.settings.sample_time)
    assert np.abs(lqr.x[:, 0]).max() > 1.2 * d.settings.joint_limit  # the same weights without limits
    ctrl = LinearMpc(d)
    run = _ideal_loop(m, ctrl, x0, 5.0, d.settings.sample_time)
    assert run.status == "ok"
    n = m.n
    # Soft limits: violation below 1 % of each limit (the QP's own accuracy is ~1e-4).
    assert np.abs(run.x[:, 0]).max() <= 1.01 * d.settings.joint_limit
    assert np.abs(run.x[:, n + 1]).max() <= 1.01 * d.rate_limit_value
    # The voltage is constrained through the linear model at q_r0; the truth differs by the
    # cos q_r and centripetal terms, O(q_r²) ≈ 1 %.
    assert np.abs(run.column("quasi_static_voltage")).max() <= 1.01 * m.rig.motor.voltage_limit
    assert np.abs(run.u).max() <= d.accel_limit_value * (1 + 1e-12)  # hard
    # Still damping: the open loop keeps exp(-2 ζ ω₁ 5 s) ≈ 37 % of the energy, this < 0.01 %.
    assert _beam_energy(m, run.x[-1]) < 1e-4 * _beam_energy(m, x0)
    st = ctrl.stats()
    assert st["fallbacks_total"] == 0 and st["infeasible_steps"] == 0
    assert st["steps"] == 501 and st["solve_ms_median"] is not None  # one per sample, t = 0..5 s


def test_an_unreachable_start_is_reported_not_hidden(weak_desc: MpcDescription) -> None:
    """A 60 mm pluck needs more torque at t = 0 than the 1.5 V amplifier has (the beam's
    reaction): the violation is confined to the steps flagged infeasible."""
    d = weak_desc
    m = d.model
    ctrl = LinearMpc(d)
    run = _ideal_loop(m, ctrl, pluck_state(m, 0.06), 3.0, d.settings.sample_time)
    st = ctrl.stats()
    assert st["infeasible_steps"] >= 1 and st["fallbacks_total"] == 0
    over = np.count_nonzero(np.abs(run.column("quasi_static_voltage")) > 1.01 * m.rig.motor.voltage_limit)
    assert 1 <= over <= st["infeasible_steps"]
    assert np.abs(run.x[:, 0]).max() <= 1.01 * d.settings.joint_limit


@pytest.mark.parametrize("kind", ["mpc", "mpc-ltv", "nmpc"])
def test_recovers_from_outside_the_joint_limits(kind: str) -> None:
    m = make_model("heavy", 1)
    d = MpcDescription.from_rig(m, joint_limit=0.1, horizon=20, sample_time=0.02)
    x0 = pluck_state(m, 0.02, 0.13) + np.r_[0, 0, 0.3, 0]  # 30 % beyond the stop, moving outwards
    ctrl = build_controller(kind, d)
    run = _ideal_loop(m, ctrl, x0, 3.0, d.settings.sample_time)
    assert run.status == "ok" and np.all(np.isfinite(run.u))
    assert run.u[0] < 0.0  # brakes
    back = round(1.5 / d.settings.sample_time)
    assert np.abs(run.x[back:, 0]).max() <= 1.01 * d.settings.joint_limit
    st = ctrl.stats()
    assert st["infeasible_steps"] >= 1 and st["fallbacks_total"] == 0


def test_ltv_and_nmpc_beat_linear_mpc_at_large_joint_angles() -> None:
    """From 0.9 rad (52°) with a 0.15 m pluck and a weak joint return, all three controllers damp
    the beam while the joint stays beyond 45° (where M_rf ∝ cos q_r has lost ≥ 29 %) for most
    of the run; the LTV and nonlinear ones, which know the weaker coupling, do it cheaper."""
    m = make_model("unitau", 1)
    d = MpcDescription.from_rig(m, joint_limit=1.3, horizon=20, sample_time=0.02, joint_weight=0.01)
    x0 = pluck_state(m, 0.15, 0.9)
    costs = {}
    for kind in ("mpc", "mpc-ltv", "nmpc"):
        ctrl = build_controller(kind, d)
        run = _ideal_loop(m, ctrl, x0, 4.0, d.settings.sample_time)
        assert ctrl.stats()["fallbacks_total"] == 0
        assert np.mean(np.abs(run.x[:, 0]) >= math.pi / 4) > 0.5  # measured 0.67..0.83
        assert _beam_energy(m, run.x[-1]) < 1e-2 * _beam_energy(m, x0)
        costs[kind] = d.closed_loop_cost(run.x[:-1], run.u[:-1])  # the commands of t < 4 s
    # measured: LTV 0.920, NMPC 0.920 of the linear MPC's closed-loop cost
    assert costs["mpc-ltv"] < 0.97 * costs["mpc"]
    assert costs["nmpc"] < 0.97 * costs["mpc"]


def test_nmpc_ipopt_and_sqp_solve_the_same_problem() -> None:
    m = make_model("stiff", 1)
    d = MpcDescription.from_rig(m, joint_limit=0.2, horizon=10, sample_time=0.01)
    x0 = pluck_state(m, 0.02, 0.1)
    u = [Nmpc(d, solver=s).command(x0, 0.0) for s in ("ipopt", "sqp")]
    # both converge to tol 1e-8 on an O(1)-scaled problem
    assert u[0] == pytest.approx(u[1], rel=1e-6, abs=1e-9 * d.accel_limit_value)


# --------------------------------------------------------------------------- fallbacks
@pytest.fixture(scope="module")
def small_desc() -> MpcDescription:
    return MpcDescription.from_rig(make_model("unitau", 1), joint_limit=0.2, horizon=15, sample_time=0.01)


def test_solver_failures_fall_back_to_the_shifted_plan_then_lqr(small_desc: MpcDescription) -> None:
    d = small_desc
    ctrl = LinearMpc(d)
    step = accel_step(d.model, d.settings.sample_time)
    x = pluck_state(d.model, 0.03)
    for k in range(3):
        x = np.asarray(step(x, ctrl.command(x, k * d.settings.sample_time))).ravel()
    plan = ctrl.plan
    ctrl.solver.update_settings(max_iter=1, eps_abs=1e-15, eps_rel=1e-15)  # every further solve stops unsolved
    us = []
    for k in range(3, 3 + d.settings.horizon + 5):
        us.append(ctrl.command(x, k * d.settings.sample_time))
        x = np.asarray(step(x, us[-1])).ravel()
    st = ctrl.stats()
    assert st["rejected"]["solver_status"] == d.settings.horizon + 5
    # the plan computed at k = 2 covers ages 1..N-1, then the saturated LQR takes over
    assert st["fallbacks"] == {"shifted_plan": d.settings.horizon - 1, "lqr": 6, "zero": 0}
    assert np.allclose(us[: d.settings.horizon - 1], plan.u[1:])
    assert np.all(np.isfinite(us)) and np.abs(us).max() <= d.accel_limit_value
    assert ctrl.plan is plan


def test_never_a_nan_command(small_desc: MpcDescription) -> None:
    d = small_desc
    ctrl = LinearMpc(d)
    bad = np.full(d.nx, np.nan)
    assert ctrl.command(bad, 0.0) == 0.0  # no plan, no state: zero
    x = pluck_state(d.model, 0.03)
    u1 = ctrl.command(x, 0.01)
    u2 = ctrl.command(np.r_[x[:-1], np.inf], 0.02)
    assert np.isfinite(u1) and u2 == pytest.approx(ctrl.plan.u[1])
    st = ctrl.stats()
    assert st["rejected"]["invalid_state"] == 2
    assert st["fallbacks"] == {"shifted_plan": 1, "lqr": 0, "zero": 1}
    assert ctrl.command(np.zeros(3), 0.03) == pytest.approx(ctrl.plan.u[2])  # wrong shape


def test_residual_check_rejects_a_solved_status(small_desc: MpcDescription) -> None:
    """A 'solved' status is not enough: with a check tolerance below OSQP's own accuracy the
    controller rejects the solution and falls back."""
    d = small_desc
    ctrl = LinearMpc(d, primal_check=1e-14, osqp_settings={"eps_abs": 1e-3, "eps_rel": 1e-3})
    u = ctrl.command(pluck_state(d.model, 0.03), 0.0)
    st = ctrl.stats()
    assert st["rejected"]["residual"] == 1 and st["fallbacks"]["lqr"] == 1
    assert u == pytest.approx(d.lqr_command(pluck_state(d.model, 0.03)))
    assert "primal residual" in ctrl.last_failure


@pytest.mark.parametrize("kind", ["mpc-ltv-osqp", "mpc-ltv-dense", "nmpc"])
def test_other_controllers_fall_back_too(small_desc: MpcDescription, kind: str) -> None:
    opts = {"options": {"ipopt.max_iter": 1}} if kind == "nmpc" else {}
    if kind == "mpc-ltv-dense":
        opts = {"daqp_settings": {"iter_limit": 1}}
    solver = {"mpc-ltv-osqp": "osqp", "mpc-ltv-dense": "dense"}.get(kind)
    d = small_desc.with_values(solver=solver) if solver else small_desc
    ctrl = build_controller(kind.removesuffix("-osqp").removesuffix("-dense"), d, **opts)
    x = pluck_state(small_desc.model, 0.03)
    if kind == "mpc-ltv-osqp":
        ctrl.solver.update_settings(max_iter=1, eps_abs=1e-15, eps_rel=1e-15)
    us = [ctrl.command(x, k * small_desc.settings.sample_time) for k in range(3)]
    us.append(ctrl.command(np.full(small_desc.nx, np.nan), 0.03))
    st = ctrl.stats()
    assert np.all(np.isfinite(us))
    assert st["rejected"]["solver_status"] == 3 and st["rejected"]["invalid_state"] == 1
    assert st["fallbacks"] == {"shifted_plan": 0, "lqr": 3, "zero": 1}


# --------------------------------------------------------------------------- protocol
def test_protocol_multirate_hold_and_reset(small_desc: MpcDescription) -> None:
    d = small_desc
    ctrl = LinearMpc(d)
    assert isinstance(ctrl, VibrationLaw) and isinstance(SaturatedLqr(d), VibrationLaw)
    assert ctrl.n_states == 2 * d.n + 2
    x = pluck_state(d.model, 0.03)
    step = accel_step(d.model, 1e-3)
    us = []
    for k in range(30):  # a 1 ms loop around a 10 ms MPC
        us.append(ctrl.command(x, k * 1e-3))
        x = np.asarray(step(x, us[-1])).ravel()
    assert ctrl.stats()["steps"] == 3
    assert len(set(us[:10])) == 1 and len(set(us[10:20])) == 1 and us[9] != us[10]
    ctrl.reset()
    st = ctrl.stats()
    assert st["steps"] == 0 and st["solve_ms_median"] is None and ctrl.plan is None


# --------------------------------------------------------------------------- ideal loop
def test_ideal_loop_conserves_energy_without_damping() -> None:
    """Undamped rig, zero command from rest: the joint stays put (a locked joint does no work),
    and the RK4 loop keeps the beam's T + V to 1e-7 over 2 s."""
    rig = make_rig("heavy").with_values(beam={"damping_ratio": 0.0}, link={"viscous_friction": 0.0})
    m = FsmsModel(rig, 2)

    class Zero:
        n_states = 6

        def reset(self) -> None: ...

        def command(self, x_hat: np.ndarray, t: float) -> float:
            return 0.0

    x0 = pluck_state(m, 0.03, 0.4)
    run = _ideal_loop(m, Zero(), x0, 2.0, 0.01)
    assert np.all(run.x[:, 0] == 0.4)
    e = np.array([m.energy(x) for x in run.x])
    # RK4 at h = simulation.max_step = 0.5 ms (h ω_max = 0.033, substep_count): amplitude error
    # per step ~(hω)^6/144 ≈ 1e-11; measured 4e-12 over 2 s, < 1e-7
    assert np.abs(e / e[0] - 1).max() < 1e-7


def test_motor_effort_inverts_the_torque_model(rng: np.random.Generator) -> None:
    """The torque behind the reported voltage reproduces the demanded acceleration in f_dynamics."""
    m = make_model("stiff", 2)
    for _ in range(5):
        x = rng.normal(size=6) * np.r_[0.5, 1e-3, 1e-4, 1.0, 1e-2, 1e-3]
        u = float(rng.normal() * 10)
        volts, current = motor_effort(m, x, u)
        mot = m.rig.motor
        tau = current * mot.gear_ratio * mot.torque_constant
        assert m.dynamics(x, tau)[m.n + 1] == pytest.approx(u, rel=1e-9, abs=1e-9)
        assert volts == pytest.approx(mot.resistance * current + mot.back_emf_constant * mot.gear_ratio * x[3])


def test_linear_gain_is_the_unconstrained_move(small_desc: MpcDescription) -> None:
    """Inside the limits the MPC's first move equals −K x with K its LQR gain (DARE terminal cost)."""
    d = small_desc
    x = pluck_state(d.model, 0.002)  # small: no limit active
    ctrl = LinearMpc(d, osqp_settings={"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True}, time_budget=math.inf)
    k = ctrl.linear_gain()
    assert ctrl.command(x, 0.0) == pytest.approx(-k @ (x - d.x_eq), rel=1e-6)
    assert SaturatedLqr(d).command(x, 0.0) == pytest.approx(-k @ (x - d.x_eq), rel=1e-12)
