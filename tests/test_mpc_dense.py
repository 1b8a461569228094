"""The condensed (dense) MPC: the cvxpy oracle, its KKT conditions, the time budget, the solver setting.

The oracle is the independent physical-coordinate problem of ``test_mpc_qp`` (cvxpy/Clarabel).
The KKT check here derives the multipliers itself (least squares on the active rows) rather
than reading DAQP's, so it checks the soft penalty's exactness as well as the solve.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.config import load_rig
from fsms_design.errors import ConfigError
from fsms_design.model import FsmsModel
from fsms_design.mpc import DenseLtvMpc, DenseMpc, LinearMpc, LtvMpc, MpcDescription, build_controller, dense_selected
from fsms_design.mpc.condensed import lti_condensed
from fsms_design.numerics import accel_step, pluck_state
from tests.conftest import make_model, make_rig
from tests.test_mpc_qp import STATES, TIGHT, _objective, _oracle


@pytest.fixture(scope="module")
def weak() -> MpcDescription:
    """The heavy non-preset rig on a 3 V amplifier (as in test_mpc_qp): joint, rate and voltage limits all matter."""
    m = FsmsModel(make_rig("heavy").with_values(motor={"voltage_limit": 3.0}), 2)
    return MpcDescription.from_rig(m, joint_limit=0.1, horizon=20, sample_time=0.01)


def _random_states(d: MpcDescription, count: int, seed: int) -> list[np.ndarray]:
    """Plucks with joint angles up to 1.6x the stop and rates towards or away from it (many start outside)."""
    rng = np.random.default_rng(seed)
    lim = d.settings.joint_limit
    out = []
    for _ in range(count):
        x = pluck_state(d.model, rng.uniform(-0.04, 0.04), rng.uniform(-1.6, 1.6) * lim)
        x[d.n + 1] = rng.uniform(-0.6, 0.6)
        out.append(x)
    return out


@pytest.mark.parametrize("k", range(6))
def test_dense_and_sparse_match_the_cvxpy_oracle(weak: MpcDescription, k: int) -> None:
    x0 = [*STATES.values()][k](weak.model) if k < 2 else _random_states(weak, 4, 11)[k - 2]
    prob, u = _oracle(weak, x0)
    assert prob.status == cp.OPTIMAL
    dense = DenseMpc(weak)
    u_dense = dense.command(x0, 0.0)
    sparse = LinearMpc(weak, osqp_settings=TIGHT, time_budget=math.inf)
    u_sparse = sparse.command(x0, 0.0)
    assert dense.stats()["tolerance_met_per_step"] == [True]
    # Clarabel at its default 1e-8, DAQP exact up to round-off, OSQP polished at 1e-10: the
    # optimal values agree to ~1e-9 (measured); 1e-6 is the bound.
    assert dense.objective(x0, dense.plan.u) == pytest.approx(prob.value, rel=1e-6)
    assert _objective(sparse.qp_snapshot()) == pytest.approx(prob.value, rel=1e-6)
    # The minimiser of this L1-penalised problem is less well conditioned: 1e-5 of a_max.
    assert abs(u_dense - u.value[0]) <= 1e-5 * weak.accel_limit_value
    assert abs(u_dense - u_sparse) <= 1e-5 * weak.accel_limit_value


def test_some_random_starts_are_beyond_the_stops(weak: MpcDescription) -> None:
    """The random states of the oracle test include infeasible starts (slack needed at the first stage)."""
    slacks = []
    for x0 in _random_states(weak, 4, 11):
        c = DenseMpc(weak)
        c.command(x0, 0.0)
        slacks.append(c.plan.slack_max)
    assert max(slacks) > 0.1 and min(slacks) < 1e-9


def _kkt(c: DenseMpc, x0: np.ndarray) -> dict[str, float]:
    """KKT residuals of the dense solution with multipliers fitted on the active rows (module docstring)."""
    qp = c.qp_data(x0)
    n_h = c.description.settings.horizon
    h, f, g = qp["H"], qp["f"], qp["G"]
    v = np.asarray(c.plan.u) / c.description.input_scale
    rho1, rho2 = qp["rho1"], c.description.settings.slack_l2
    y = g @ v
    up, lo = qp["bupper"][n_h:], qp["blower"][n_h:]
    over, under = y - up, lo - y
    tol = 1e-8
    grad = h @ v + f
    viol_up, viol_lo = over > tol, under > tol
    grad += g[viol_up].T @ (rho1 + 2 * rho2 * over[viol_up]) - g[viol_lo].T @ (rho1 + 2 * rho2 * under[viol_lo])
    at_up, at_lo = np.abs(over) <= tol, np.abs(under) <= tol
    v_max = qp["bupper"][0]
    b_up, b_lo = v >= v_max - tol, v <= -v_max + tol
    cols = np.hstack([g[at_up].T, g[at_lo].T, np.eye(n_h)[:, b_up], np.eye(n_h)[:, b_lo]])
    mu = np.linalg.lstsq(cols, -grad, rcond=None)[0] if cols.shape[1] else np.zeros(0)
    k1, k2, k3 = np.cumsum([at_up.sum(), at_lo.sum(), b_up.sum()])
    scale = 1.0 + rho1
    # a row at its limit carries a multiplier in [0, ρ₁] (upper) / [−ρ₁, 0] (lower); a bound the right sign
    wrong = np.concatenate([[0.0], -mu[:k1], mu[:k1] - rho1, mu[k1:k2], -mu[k1:k2] - rho1, -mu[k2:k3], mu[k3:]])
    return {
        "stationarity": float(np.abs(grad + cols @ mu).max()) / scale,
        "dual": float(wrong.max()) / scale,
        "primal": float(max(0.0, np.abs(v).max() - v_max)),
        "active": int(cols.shape[1] + viol_up.sum() + viol_lo.sum()),
    }


@pytest.mark.parametrize("where", list(STATES))
def test_kkt_residuals_of_the_dense_solution(weak: MpcDescription, where: str) -> None:
    c = DenseMpc(weak)
    x0 = STATES[where](weak.model)
    c.command(x0, 0.0)
    r = _kkt(c, x0)
    assert r["active"] >= 2  # limits active (else this checks nothing)
    # DAQP's active-set solution is exact to round-off: residuals measured ≤ 1e-12 of 1 + ρ₁.
    assert r["stationarity"] <= 1e-9 and r["dual"] <= 1e-9 and r["primal"] <= 1e-9


def test_condensed_prediction_is_the_model_rollout(weak: MpcDescription, rng: np.random.Generator) -> None:
    cq = lti_condensed(weak)
    s0, v = rng.normal(size=weak.nx), rng.normal(size=weak.settings.horizon)
    a, b = weak.scaled_model.A, weak.scaled_model.B[:, 0]
    s = [s0]
    for vk in v:
        s.append(a @ s[-1] + b * vk)
    # the same products in another order: equal to round-off (states O(1))
    np.testing.assert_allclose(cq.states(s0, v), np.array(s), rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- LTV
def test_dense_and_sparse_ltv_plan_alike_at_large_angles() -> None:
    """Both LTV forms linearise along the same trajectory and solve the same QP each step."""
    d = MpcDescription.from_rig(make_model("unitau", 2), joint_limit=1.0, horizon=15, sample_time=0.01)
    x = pluck_state(d.model, 0.05, 0.8) + np.r_[0, 0, 0, 2.0, 0, 0]
    dense, sparse = DenseLtvMpc(d), LtvMpc(d, osqp_settings=TIGHT, time_budget=math.inf)
    step = accel_step(d.model, d.settings.sample_time)
    for k in range(4):
        t = k * d.settings.sample_time
        u_d, u_s = dense.command(x, t), sparse.command(x, t)
        # OSQP polished at 1e-10 vs DAQP: plans agree to ~1e-7 of a_max (measured)
        assert abs(u_d - u_s) <= 1e-5 * d.accel_limit_value
        x = np.asarray(step(x, u_d)).ravel()
    assert dense.stats()["fallbacks_total"] == 0 and all(dense.stats()["tolerance_met_per_step"])


# --------------------------------------------------------------------------- worst-case bound
@pytest.mark.parametrize("cls", [DenseMpc, LinearMpc, DenseLtvMpc])
def test_a_step_out_of_time_returns_the_shifted_plan(weak: MpcDescription, cls: type) -> None:
    """With a 1 ns budget every step after the cold start is out of time before its solve."""
    c = cls(weak, time_budget=1e-9)
    x = STATES["active"](weak.model)
    ts = weak.settings.sample_time
    us = [c.command(x, k * ts) for k in range(4)]
    plan = c.plan
    assert plan is not None and plan.t0 == 0.0  # only the cold start was solved
    a_max = weak.accel_limit_value
    assert us[1:] == [float(np.clip(plan.u[k], -a_max, a_max)) for k in (1, 2, 3)]
    st = c.stats()
    assert st["rejected"]["time_limit"] == 3 and st["fallbacks"]["shifted_plan"] == 3
    assert st["tolerance_met_per_step"] == [True, False, False, False] and st["tolerance_met_steps"] == 1
    assert st["iterations_per_step"][0] >= 1 and st["iterations_per_step"][1:] == [0, 0, 0]
    assert st["time_budget_ms"] == pytest.approx(1e-6) and st["slowest_step_ms"] == max(c.solve_times_ms)
    v = c.verdict()
    assert v.status.value == "warning" and "time_limit 3" in v.reason and v.numbers["time_limit_steps"] == 3


def _fake_clock(monkeypatch: pytest.MonkeyPatch, c: object, left: list[float]) -> None:
    """The step's clocks (``solve_time_limit``, then ``remaining_time``) give ``left`` in turn, then 0 (the CPU
    budget used up)."""
    it = iter(left)
    monkeypatch.setattr(c, "solve_time_limit", lambda: next(it, 0.0))
    monkeypatch.setattr(c, "remaining_time", lambda: next(it, 0.0))


def test_the_solver_stops_at_its_time_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    """DAQP and OSQP themselves stop at the time left (DAQP looks every 32 iterations): a cold
    solve that needs 63 iterations, given 1 ns, is stopped and falls back."""
    m = FsmsModel(make_rig("heavy").with_values(motor={"voltage_limit": 3.0}), 2)
    d = MpcDescription.from_rig(m, joint_limit=0.1, horizon=100, sample_time=0.01)
    x = pluck_state(m, 0.05, -0.15) + np.r_[0, 0, 0, 2.0, 0, 0]
    for cls, said in ((DenseMpc, "DAQP exit flag -7 after 32 iterations"), (LinearMpc, "run time limit reached")):
        c = cls(d)
        _fake_clock(monkeypatch, c, [1e-9])
        u = c.command(x, 0.0)
        st = c.stats()
        assert st["rejected"]["time_limit"] == 1 and st["fallbacks"]["lqr"] == 1, c.last_failure
        assert u == d.lqr_command(x) and said in c.last_failure
        assert st["tolerance_met_per_step"] == [False]
    # Stopped by the wall clock with CPU time left (a preemption), DAQP goes on from its working
    # set: the 31 iterations left run within the next 32, and the plan is the unlimited one's.
    c = DenseMpc(d)
    _fake_clock(monkeypatch, c, [1e-9, 1e-9])
    u = c.command(x, 0.0)
    assert c.stats()["iterations_per_step"] == [63] and c.stats()["tolerance_met_steps"] == 1
    assert u == pytest.approx(DenseMpc(d).command(x, 0.0), rel=1e-9)


def test_stats_report_the_slowest_step_against_the_period(weak: MpcDescription) -> None:
    c = DenseMpc(weak)
    x = STATES["active"](weak.model)
    for k in range(3):
        c.command(x, k * weak.settings.sample_time)
    st = c.stats()
    assert st["solver"] == "dense" and st["period_ms"] == 10.0 and st["time_budget_ms"] == 10.0
    assert st["slowest_step_ms"] == max(c.solve_times_ms)
    assert st["slowest_step_period_fraction"] == pytest.approx(st["slowest_step_ms"] / 10.0)
    assert len(st["iterations_per_step"]) == 3 and st["tolerance_met_steps"] == 3


# --------------------------------------------------------------------------- the [mpc] solver setting
def test_auto_picks_the_dense_qp_for_short_horizons() -> None:
    m = make_model("unitau", 1)
    d = MpcDescription.from_rig(m, horizon=50)
    assert d.settings.solver == "auto" and dense_selected(d)
    assert isinstance(build_controller("mpc", d), DenseMpc)
    assert isinstance(build_controller("mpc-ltv", d), DenseLtvMpc)
    long = d.with_values(horizon=201)
    assert not dense_selected(long) and isinstance(build_controller("mpc", long), LinearMpc)
    osqp = d.with_values(solver="osqp")
    assert type(build_controller("mpc", osqp)) is LinearMpc
    assert type(build_controller("mpc-ltv", osqp)) is LtvMpc
    assert dense_selected(long.with_values(solver="dense"))
    assert not dense_selected(d.with_values(slack_l2=0.0))  # the dense soft rows need ρ₂ > 0
    with pytest.raises(ConfigError, match=r"mpc\.solver"):
        DenseMpc(d.with_values(slack_l2=0.0, solver="dense"))


@pytest.mark.parametrize("bad", ["fast", 1, True])
def test_bad_solver_values_name_the_key(bad: object) -> None:
    with pytest.raises(ConfigError) as err:
        MpcDescription.from_rig(make_model("unitau", 1), solver=bad)
    assert str(err.value) == f"mpc.solver = {bad!r}: expected one of 'auto', 'dense', 'osqp'"
    with pytest.raises(ConfigError, match=r"mpc\.solver"):
        load_rig().with_values(mpc={"solver": bad})


@pytest.mark.parametrize("body", ['solver = "fast"', "solver = 2", 'solver = "OSQP"'])
def test_bad_solver_in_a_file_is_a_one_line_error(tmp_path, capsys: pytest.CaptureFixture[str], body: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(f"[mpc]\n{body}\n")
    code = main(["simulate", "--config", str(cfg), "--controller", "mpc", "--duration", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "mpc.solver" in err[0] and "'auto', 'dense', 'osqp'" in err[0]


def test_the_presets_state_the_solver_and_why() -> None:
    for preset in ("unitau", "paper-table1"):
        rig = load_rig(preset)
        assert rig.mpc.solver == "auto" and "mpc.solver" in rig.assumptions
        row = next(r for r in rig.describe() if r["key"] == "mpc.solver")
        assert row["value"] == "auto" and row["assumption"]


class _Tampered:
    """A DAQP workspace whose answer ``(v, λ)`` is changed by ``change`` after each solve (a wrong solver)."""

    def __init__(self, model: object, change: object) -> None:
        object.__setattr__(self, "_model", model)
        object.__setattr__(self, "_change", change)

    def __getattr__(self, name: str) -> object:
        return getattr(self._model, name)

    def __setattr__(self, name: str, value: object) -> None:
        setattr(self._model, name, value)

    def solve(self) -> tuple:
        v, fval, flag, info = self._model.solve()
        v, lam = self._change(np.array(v), np.array(info["lam"]))
        return v, fval, flag, {**info, "lam": lam}


def _violated_row_sign_flipped(v: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """λ of the soft rows negated: stationarity is then off, and every active row's slack has the wrong side."""
    out = lam.copy()
    out[v.size :] *= -1.0
    return v, out


@pytest.mark.parametrize("change", [
    lambda v, lam: (v + 1e-3, lam),  # a primal answer off by 1e-3 of the scaled inputs: stationarity fails
    _violated_row_sign_flipped,
    lambda v, lam: (np.clip(v * 1.01, -10.0, 10.0), lam * 1.01),  # 1 % off in both
])
def test_a_wrong_solver_answer_is_refused(weak: MpcDescription, change: object) -> None:
    """The step's own KKT check (recomputed from v and λ, not trusting DAQP's flag) rejects a wrong answer and the
    step falls back to the shifted plan; the untouched answer at the same state is accepted."""
    ts = weak.settings.sample_time
    for x in _random_states(weak, 4, 11):  # the first start beyond the stops (a soft row violated)
        c = DenseMpc(weak)
        c.command(x, 0.0)
        if c.plan.slack_max > 0.1:
            break
    assert c.stats()["tolerance_met_steps"] == 1 and c.plan.slack_max > 0.1
    c._model = _Tampered(c._model, lambda v, lam: (v, lam))  # the wrapper alone changes nothing
    c.command(x, ts)
    assert c.stats()["tolerance_met_per_step"] == [True, True]
    c._model = _Tampered(c._model._model, change)
    c.command(x, 2 * ts)
    st = c.stats()
    assert st["tolerance_met_per_step"] == [True, True, False] and st["rejected"]["residual"] == 1
    assert st["fallbacks"]["shifted_plan"] == 1 and "stationarity" in c.last_failure
    c.command(x, 3 * ts)  # a new workspace after the rejection: solved again
    assert c.stats()["tolerance_met_per_step"][-1] is True


@pytest.mark.parametrize("cls", [DenseMpc, DenseLtvMpc])
def test_a_plans_lazy_states_survive_later_steps_and_pickle(cls: type) -> None:
    """A plan's states are computed when read: read after three more steps (the LTV passes rebuild the maps) they
    are those read at once by a twin controller, bit for bit, and the plan pickles (study workers return data)."""
    import pickle

    d = MpcDescription.from_rig(make_model("unitau", 2), joint_limit=1.0, horizon=15, sample_time=0.01)
    step = accel_step(d.model, d.settings.sample_time)
    late, twin, early = cls(d), cls(d), []
    x, plans = pluck_state(d.model, 0.05, 0.8) + np.r_[0, 0, 0, 2.0, 0, 0], []
    for k in range(4):
        t = k * d.settings.sample_time
        late.command(x, t)
        twin.command(x, t)
        plans.append(late.plan)
        early.append(np.array(twin.plan.x))
        x = np.asarray(step(x, float(late.plan.u[0]))).ravel()
    for plan, x_early in zip(plans, early, strict=True):
        np.testing.assert_array_equal(plan.x, x_early)  # same code, same inputs: identical, not merely close
        np.testing.assert_array_equal(pickle.loads(pickle.dumps(plan)).x, x_early)


def test_a_step_descheduled_past_its_wall_budget_still_solves_on_cpu_time(weak: MpcDescription) -> None:
    """The budget is CPU time: a step whose wall clock ran past the budget (the thread descheduled) but has CPU time
    left gets that CPU time as its first solve's limit, not a refusal; with both spent there is no time left."""
    import time

    c = DenseMpc(weak)
    c._wall_deadline, c._deadline = time.perf_counter() - 1.0, time.thread_time() + 1.0  # wall spent, CPU left
    before = c.remaining_time()  # read first: the CPU clock only advances
    left = c.solve_time_limit()
    assert 0.0 < left <= before
    c._deadline = time.thread_time() - 1.0  # both spent
    assert c.solve_time_limit() <= 0.0
    c._wall_deadline = c._deadline = math.inf  # the cold start: no limit
    assert c.solve_time_limit() == math.inf
