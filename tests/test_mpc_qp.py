"""The OSQP formulation against a cvxpy oracle, KKT residuals, exact penalty, LTV linearisation.

The oracle is written independently, in physical coordinates: states and input in SI units,
the beam energy from ``M_ff``/``K_ff``, the dynamics from scipy's ZOH of
``linearize(model, q_r0, "design")``, the armature voltage from the joint row of Eq. 14
— none of the sparse matrices, the scaling or the soft-output function of the package.
Only the terminal weight (the DARE, checked in ``test_mpc_description``) is mapped in.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest
import scipy.signal as sig

from fsms_design.linearize import linearize
from fsms_design.model import FsmsModel
from fsms_design.mpc import LinearMpc, LtvMpc, MpcDescription
from fsms_design.numerics import accel_step, pluck_state
from tests.conftest import make_model, make_rig

TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 200000}


@pytest.fixture(scope="module")
def weak() -> MpcDescription:
    """A heavy non-preset rig on a 3 V amplifier: joint, rate and voltage limits all matter."""
    m = FsmsModel(make_rig("heavy").with_values(motor={"voltage_limit": 3.0}), 2)
    return MpcDescription.from_rig(m, joint_limit=0.1, horizon=20, sample_time=0.01)


def _oracle(d: MpcDescription, x0: np.ndarray) -> tuple[cp.Problem, cp.Variable]:
    """The soft-constrained MPC problem in physical coordinates (module docstring)."""
    m, rig = d.model, d.model.rig
    mot = rig.motor
    n, nx, n_h = m.n, d.nx, d.settings.horizon
    lm = linearize(m, d.q_r0, "design")
    ad, bd, *_ = sig.cont2discrete((lm.A, lm.B, np.eye(nx), np.zeros((nx, 1))), d.settings.sample_time, "zoh")
    x = cp.Variable((n_h + 1, nx))
    u = cp.Variable(n_h)
    lim, rate, amax = d.settings.joint_limit, d.rate_limit_value, d.accel_limit_value
    cost = 0
    cons = [x[0] == x0 - d.x_eq]
    for k in range(n_h):
        cons.append(x[k + 1] == ad @ x[k] + bd[:, 0] * u[k])
        energy = 0.5 * cp.quad_form(x[k, n + 2 :], m.M_ff_locked) + 0.5 * cp.quad_form(x[k, 1 : n + 1], m.K_ff)
        w = d.settings
        cost += (w.beam_weight * energy / d.energy_scale + w.joint_weight * cp.square(x[k, 0] / lim)
                 + w.rate_weight * cp.square(x[k, n + 1] / rate) + d.effort_weight_value * cp.square(u[k] / amax))
    p_phys = d.scaling.T @ d.terminal_weight @ d.scaling
    cost += cp.quad_form(x[n_h], cp.psd_wrap(0.5 * (p_phys + p_phys.T)))
    cons.append(cp.abs(u) <= amax)
    # τ = M_rr u + M_rf(q_r0) ddq_f + B_r dq_r with ddq_f from the design model's beam rows
    m_rf = 0.5 * rig.link.mass * rig.link.length * np.cos(d.q_r0) * m.tip
    a_f, b_f = lm.A[n + 2 :], lm.B[n + 2 :, 0]
    tau = (m.M_rr + m_rf @ b_f) * u + x[:n_h] @ (a_f.T @ m_rf) + rig.link.viscous_friction * x[:n_h, n + 1]
    volts = (mot.resistance * tau / (mot.gear_ratio * mot.torque_constant)
             + mot.back_emf_constant * mot.gear_ratio * x[:n_h, n + 1])
    rho = d.slack_weight(d.to_scaled(x0))
    e_q, e_r, e_v = (cp.Variable(n_h, nonneg=True) for _ in range(3))
    cons += [cp.abs(x[1:, 0] + d.q_r0) <= lim * (1 + e_q), cp.abs(x[1:, n + 1]) <= rate * (1 + e_r),
             cp.abs(volts) <= mot.voltage_limit * (1 + e_v)]
    for e in (e_q, e_r, e_v):
        cost += rho * cp.sum(e) + d.settings.slack_l2 * cp.sum_squares(e)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL)
    return prob, u


def _objective(snap: dict) -> float:
    z = snap["z"]
    return float(0.5 * z @ snap["P"] @ z + snap["q"] @ z)


#: Near the stop and moving towards it (limits active, but reachable) / beyond the stop.
STATES = {
    "active": lambda m: pluck_state(m, 0.03, 0.08) + np.r_[0, 0, 0, 0.3, 0, 0],
    "outside": lambda m: pluck_state(m, 0.03, 0.12),
}


@pytest.mark.parametrize("where", list(STATES))
def test_osqp_matches_the_cvxpy_oracle(weak: MpcDescription, where: str) -> None:
    x0 = STATES[where](weak.model)
    prob, u = _oracle(weak, x0)
    assert prob.status == cp.OPTIMAL
    tight = LinearMpc(weak, osqp_settings=TIGHT, time_budget=math.inf)
    u_tight = tight.command(x0, 0.0)
    obj = _objective(tight.qp_snapshot())
    # Both solvers at 1e-8 (Clarabel) / 1e-10 (OSQP, polished): the optimal value agrees to
    # ~1e-9; the minimiser of this L1-penalised problem less well, 1e-5 of a_max is ample.
    assert obj == pytest.approx(prob.value, rel=1e-7)
    assert abs(u_tight - u.value[0]) <= 1e-5 * weak.accel_limit_value
    if where == "outside":
        assert tight.plan.slack_max > 0.1  # 20 % beyond the stop: the joint slack carries it
    # Default settings (eps 1e-4 relative to the largest term, here ρ₁ ≈ 3e4 cost units): the
    # objective to 0.3 % and the first move to 1 % of a_max (measured 0.1 % and 0.4 %).
    fast = LinearMpc(weak)
    u_fast = fast.command(x0, 0.0)
    assert _objective(fast.qp_snapshot()) == pytest.approx(prob.value, rel=3e-3)
    assert abs(u_fast - u.value[0]) <= 1e-2 * weak.accel_limit_value


@pytest.mark.parametrize("where", list(STATES))
def test_kkt_residuals_of_the_osqp_solution(weak: MpcDescription, where: str) -> None:
    """Primal feasibility, stationarity and complementarity recomputed from OSQP's (z, y)."""
    c = LinearMpc(weak, osqp_settings=TIGHT, time_budget=math.inf)
    c.command(STATES[where](weak.model), 0.0)
    snap = c.qp_snapshot()
    p, q, a, lo, up, z, y = (snap[k] for k in ("P", "q", "A", "l", "u", "z", "y"))
    az = a @ z
    scale = 1.0 + max(np.abs(z).max(), np.abs(az).max())
    primal = np.maximum(np.maximum(lo - az, az - up), 0.0).max()
    grad = p @ z + q
    aty = a.T @ y
    dual = np.abs(grad + aty).max()
    dual_scale = 1.0 + max(np.abs(p @ z).max(), np.abs(aty).max(), np.abs(q).max())
    # y > 0 only on rows at their upper bound, y < 0 only at their lower bound
    fin_up, fin_lo = np.isfinite(up), np.isfinite(lo)
    comp_up = np.abs(np.maximum(y, 0.0)[fin_up] * (up - az)[fin_up]).max()
    comp_lo = np.abs(np.minimum(y, 0.0)[fin_lo] * (az - lo)[fin_lo]).max()
    wrong_side = max(np.maximum(y, 0.0)[~fin_up].max(initial=0.0), -np.minimum(y, 0.0)[~fin_lo].min(initial=0.0))
    # eps 1e-10 with polishing: residuals at ~1e-9 of the data's scale (measured ≤ 1e-10).
    assert primal <= 1e-8 * scale
    assert dual <= 1e-8 * dual_scale
    assert max(comp_up, comp_lo) <= 1e-6 * dual_scale
    assert wrong_side <= 1e-8 * dual_scale


def _scaled_hard(d: MpcDescription, x0: np.ndarray) -> tuple[cp.Problem, cp.Variable, list]:
    """The MPC problem with the state limits hard (scaled coordinates; no amplifier limits)."""
    a, b = d.scaled_model.A, d.scaled_model.B
    q, r = d.stage_weights
    c, _, lb, ub = d.soft_rows
    assert not d.soft_mixed.any()
    n_h, nx = d.settings.horizon, d.nx
    s = cp.Variable((n_h + 1, nx))
    v = cp.Variable(n_h)
    cost = sum(cp.quad_form(s[k], q) + r * cp.square(v[k]) for k in range(n_h))
    cost += cp.quad_form(s[n_h], cp.psd_wrap(d.terminal_weight))
    cons = [s[0] == d.to_scaled(x0)]
    cons += [s[k + 1] == a @ s[k] + b[:, 0] * v[k] for k in range(n_h)]
    cons += [cp.abs(v) <= d.input_bound]
    limits = [s[1:] @ c.T <= ub, s[1:] @ c.T >= lb]
    prob = cp.Problem(cp.Minimize(cost), cons + limits)
    prob.solve(solver=cp.CLARABEL, canon_backend=cp.SCIPY_CANON_BACKEND)
    return prob, v, limits


def test_exact_penalty_reproduces_the_hard_solution() -> None:
    """Where the hard problem is feasible and active, its multipliers are below ρ₁(ŝ) and the
    soft problem returns the hard solution with zero slack (exact penalty)."""
    d = MpcDescription.from_rig(make_model("unitau", 2), joint_limit=0.1, horizon=30, amplifier_limits=False)
    x0 = pluck_state(d.model, 0.02, 0.08) + np.r_[0, 0, 0, 0.4, 0, 0]
    prob, v, limits = _scaled_hard(d, x0)
    assert prob.status == cp.OPTIMAL
    lam = max(np.abs(con.dual_value).max() for con in limits)
    rho = d.slack_weight(d.to_scaled(x0))
    assert lam > 1e-3 * rho  # the joint limit is active ...
    assert lam < rho  # ... and the exact-penalty condition holds
    c = LinearMpc(d, osqp_settings=TIGHT, time_budget=math.inf)
    u0 = c.command(x0, 0.0)
    assert c.plan.slack_max < 1e-8
    assert _objective(c.qp_snapshot()) == pytest.approx(prob.value, rel=1e-7)
    assert abs(u0 - v.value[0] * d.input_scale) <= 1e-5 * d.accel_limit_value
    assert np.max(np.abs(c.plan.x[:, 0])) <= d.settings.joint_limit * (1 + 1e-8)


def test_outside_the_limits_only_the_soft_problem_is_feasible() -> None:
    d = MpcDescription.from_rig(make_model("unitau", 2), joint_limit=0.1, horizon=30, amplifier_limits=False)
    x0 = pluck_state(d.model, 0.02, 0.13) + np.r_[0, 0, 0, 0.5, 0, 0]
    prob, _, _ = _scaled_hard(d, x0)
    assert prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
    c = LinearMpc(d)
    u0 = c.command(x0, 0.0)
    assert np.isfinite(u0) and u0 < 0.0  # brakes back towards the stop
    assert c.plan.slack_max > 0.3 and c.stats()["infeasible_steps"] == 1
    assert c.stats()["fallbacks_total"] == 0


# --------------------------------------------------------------------------- LTV
@pytest.fixture(scope="module")
def ltv() -> LtvMpc:
    return LtvMpc(MpcDescription.from_rig(make_model("unitau", 2), joint_limit=1.3, horizon=10, sample_time=0.01))


def test_ltv_stage_model_at_rest_is_the_lti_model(ltv: LtvMpc) -> None:
    d = ltv.description
    a_s, b_s, c_s = ltv.stage_models(np.repeat(d.x_eq[None], d.settings.horizon, 0), np.zeros(d.settings.horizon))
    a, b = d.scaled_model.A, d.scaled_model.B
    # Same Jacobian at the same point, same expm: equal to round-off.
    assert np.abs(a_s - a).max() < 1e-12 and np.abs(b_s - b[:, 0]).max() < 1e-12
    assert np.abs(c_s).max() < 1e-12


def test_ltv_stage_model_predicts_the_nonlinear_step_at_large_angles(
        ltv: LtvMpc, rng: np.random.Generator) -> None:
    """At a large, moving joint angle the LTV one-step prediction is far better than the LTI one."""
    d = ltv.description
    m = d.model
    n_h = d.settings.horizon
    xbar = pluck_state(m, 0.02, 1.0) + np.r_[0, 0, 0, 2.0, 0, 0]
    ubar = 20.0
    a_s, b_s, c_s = ltv.stage_models(np.repeat(xbar[None], n_h, 0), np.full(n_h, ubar))
    step = accel_step(m, d.settings.sample_time, substeps=40)
    a_lti, b_lti = d.scaled_model.A, d.scaled_model.B
    direction = rng.normal(size=d.nx) * np.r_[0.05, 1e-4, 1e-4, 0.3, 2e-3, 2e-3]
    for h in (0.0, 0.5, 1.0):
        x = xbar + h * direction
        u = ubar + h * 3.0
        truth = d.to_scaled(np.asarray(step(x, u)).ravel())
        s, v = d.to_scaled(x), u / d.input_scale
        err = np.abs(a_s[0] @ s + b_s[0] * v + c_s[0] - truth).max()
        lti_err = np.abs(a_lti @ s + b_lti[:, 0] * v - truth).max()
        # The stage model freezes the Jacobian over the sample while q_r moves by dq_r·Ts =
        # 0.02 rad: measured 1.6e-4 at the point itself (scaled units, states O(1)), 1.6e-3
        # one perturbation away, against 0.13 for the LTI model.
        assert err < (1e-3 if h == 0.0 else 0.05 * lti_err)
        assert lti_err > 0.05


def test_ltv_keeps_the_sparsity_pattern(ltv: LtvMpc) -> None:
    """After steps at large joint angles the workspace matrix has the set-up pattern and the
    dynamics entries of the stage models (update(Ax=...) with the same structure)."""
    d = ltv.description
    ltv.reset()
    before = ltv.qp_snapshot()["A"]
    x = pluck_state(d.model, 0.05, 0.9) + np.r_[0, 0, 0, 1.5, 0, 0]
    step = accel_step(d.model, d.settings.sample_time)
    for k in range(5):
        u = ltv.command(x, k * d.settings.sample_time)
        x = np.asarray(step(x, u)).ravel()
    after = ltv.qp_snapshot()["A"]
    assert np.array_equal(before.indices, after.indices) and np.array_equal(before.indptr, after.indptr)
    assert not np.allclose(before.data, after.data)
    assert ltv.stats()["fallbacks_total"] == 0
