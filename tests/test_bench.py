"""The benchmark harness and its accuracy checks, at tiny sizes (no timing is asserted anywhere).

- the timing machinery: statistics, alternation order, pair-by-pair ratios, targets;
- the peers' numpy right-hand sides against the workbench's CasADi expressions;
- the per-sample solve_ivp loop against the workbench's own sampled loop;
- the lockstep MPC loop against the simulator's sampled ideal loop;
- the Monte Carlo batches: identical on 1 and 2 processes;
- the whole ``fsms-design bench`` command at tiny sizes (JSON, page, targets, bad input).
"""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

from fsms_design.bench import continuous, design_rate, mpc_step, optimize_speed, sampled, truth_plant
from fsms_design.bench.numpy_models import IdealLoopRhs, PlantRhs, per_sample_solve_ivp_loop
from fsms_design.bench.timing import Rounds, Target, alternate, first_passing, summary, tail_summary
from fsms_design.controller import Eq28Law, LinearLaw, law_from_design
from fsms_design.design import tune
from fsms_design.model import FsmsModel
from fsms_design.mpc import LinearMpc, MpcDescription, SaturatedLqr
from fsms_design.numerics import pluck_state
from fsms_design.plant import DisturbanceSpec, Plant
from fsms_design.robustness import monte_carlo
from fsms_design.sensors import SensorSuite
from fsms_design.sim import SimulationSpec, build_loop, simulate

from .conftest import make_model, make_rig


# --------------------------------------------------------------------------- timing machinery
def test_summary_statistics() -> None:
    s = summary([4.0, 1.0, 3.0, 2.0, float("nan")])
    assert s["n"] == 4 and s["median"] == 2.5 and s["min"] == 1.0 and s["max"] == 4.0
    assert s["q1"] == pytest.approx(1.75) and s["q3"] == pytest.approx(3.25)
    assert summary([])["median"] is None
    assert tail_summary(np.arange(101.0))["p99"] == pytest.approx(99.0)


def test_alternate_calls_runners_in_rounds() -> None:
    calls: list[str] = []
    runners = {"a": lambda: calls.append("a") or 1, "b": lambda: calls.append("b") or 2}
    r = alternate(runners, 3)
    assert calls == ["a", "b"] * 3
    assert r.rounds == 3 and r.values == {"a": 1, "b": 2}
    with pytest.raises(ValueError, match="rounds"):
        alternate(runners, 0)


def test_ratios_are_pair_by_pair() -> None:
    # a drift that doubles every runner's time from round to round cancels in paired ratios
    r = Rounds(("wb", "peer"), {"wb": (1.0, 2.0, 4.0), "peer": (10.0, 20.0, 40.0)},
               {"wb": (1.0, 1.0, 1.0), "peer": (5.0, 5.0, 5.0)}, {})
    assert r.ratios("peer", "wb") == (10.0, 10.0, 10.0)
    st = r.ratio_stats("peer", "wb")
    assert st["median"] == 10.0 and st["min"] == st["max"] == 10.0 and st["cpu_median"] == 5.0


def test_target_met_and_json() -> None:
    t = Target("speed", 50.0, "at_least", 60.0, "x")
    assert t.met and t.target == ">= 50 x"
    assert not Target("speed", 50.0, "at_least", 40.0, "x").met
    assert Target("time", 0.5, "at_most", 0.4, "ms").met
    missing = Target("time", 0.5, "at_most", None, "ms", "peer missing")
    assert not missing.met
    js = missing.to_json()
    assert {"name", "target", "measured", "met"} <= set(js) and js["measured"] is None and js["met"] is False
    assert Target("x", 1.0, "at_least", math.inf, "x").to_json()["measured"] is None
    with pytest.raises(ValueError):
        Target("x", 1.0, "about", 1.0, "x")


def test_first_passing_stops_at_the_first_pass() -> None:
    tried: list[float] = []

    def check(r: float) -> tuple[bool, float]:
        tried.append(r)
        return r <= 1e-4, r

    best, recs = first_passing([1e-2, 1e-3, 1e-4, 1e-5], check)
    assert best == 1e-4 and recs == tried == [1e-2, 1e-3, 1e-4]
    assert first_passing([1.0], lambda r: (False, r))[0] is None


# --------------------------------------------------------------------------- the peers' equations
def _random_states(n: int, rng: np.random.Generator, count: int = 5) -> list[np.ndarray]:
    scale = np.r_[0.5, 0.02 * np.ones(n), 1.0, 0.3 * np.ones(n)]
    return [rng.uniform(-1.0, 1.0, 2 * n + 2) * scale for _ in range(count)]


@pytest.mark.parametrize("rig_name", ["unitau", "heavy"])
def test_ideal_loop_rhs_matches_the_casadi_model(rig_name: str, rng: np.random.Generator) -> None:
    model = make_model(rig_name, 2)
    design = tune(model, "imsc", 0.05)
    laws = [law_from_design(design, "eq28", model=model, joint_regulation=True), LinearLaw(design.K)]
    for law in laws:
        rhs = IdealLoopRhs(model, law)
        for x in _random_states(model.n, rng):
            acc = law.command(x, 0.0)  # the workbench's own numpy law
            assert rhs.command(x) == pytest.approx(acc, rel=1e-12, abs=1e-12)
            ref = np.asarray(model.f_accel_dynamics(x, [acc, 0.0])).ravel()
            # both solve with M_ff (condition ~1e3..1e6 with assumed modes): 1e-9 of the largest term
            np.testing.assert_allclose(rhs(0.0, x), ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
    assert isinstance(laws[0], Eq28Law)


@pytest.mark.parametrize("rig_name", ["unitau", "stiff"])
def test_plant_rhs_matches_the_workbench_plant_and_sensors(rig_name: str, rng: np.random.Generator) -> None:
    model = FsmsModel(make_rig(rig_name).with_values(link={"coulomb_friction": 0.02}), 2)
    plant, sensors = Plant(model), SensorSuite(model)
    n = model.n
    xp, v, f = ca.SX.sym("xp", plant.n_states), ca.SX.sym("v"), ca.SX.sym("f")
    z = ca.SX.sym("z", sensors.n_analog)
    nl, a_tip = plant.nonlinear(xp, v, f)
    dz = ca.DM(sensors.lam) * z + sensors.analog_nonlinear(xp[n + 1], xp[1 : n + 1], a_tip, z)
    ref_f = ca.Function("ref", [xp, z, v, f], [ca.vertcat(ca.DM(plant.lam) * xp + nl, dz)])
    rhs = PlantRhs(model, sensors)
    for x in _random_states(n, rng):
        xi = np.r_[x, rng.uniform(-2.0, 2.0), rng.uniform(-1e-3, 1e-3, sensors.n_analog)]
        volt, force = rng.uniform(-10.0, 10.0), rng.uniform(-1.0, 1.0)
        ref = np.asarray(ref_f(xi[: plant.n_states], xi[plant.n_states :], volt, force)).ravel()
        # exact equations both ways; the difference is rounding in the M_ff solve (see above)
        np.testing.assert_allclose(rhs(0.0, xi, volt, force), ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))


def test_plant_rhs_with_the_antialias_filters(rng: np.random.Generator) -> None:
    """The peer's right-hand side follows the whole sensor chain of a sampled suite (anti-alias stages too)."""
    model = FsmsModel(make_rig("unitau").with_values(sensors={"antialias_order": 3}), 2)
    plant, sensors = Plant(model), SensorSuite(model, 1e-3, 5e-4)
    n = model.n
    xp, v, f = ca.SX.sym("xp", plant.n_states), ca.SX.sym("v"), ca.SX.sym("f")
    z = ca.SX.sym("z", sensors.n_chain)
    nl, a_tip = plant.nonlinear(xp, v, f)
    dz = ca.DM(sensors.chain_lam) * z + sensors.chain_nonlinear(xp[n + 1], xp[1 : n + 1], a_tip, xp[: 2 * n + 2], z)
    ref_f = ca.Function("ref", [xp, z, v, f], [ca.vertcat(ca.DM(plant.lam) * xp + nl, dz)])
    rhs = PlantRhs(model, sensors)
    for x in _random_states(n, rng):
        xi = np.r_[x, rng.uniform(-2.0, 2.0), rng.uniform(-1e-3, 1e-3, sensors.n_chain)]
        volt, force = rng.uniform(-10.0, 10.0), rng.uniform(-1.0, 1.0)
        ref = np.asarray(ref_f(xi[: plant.n_states], xi[plant.n_states :], volt, force)).ravel()
        np.testing.assert_allclose(rhs(0.0, xi, volt, force), ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))


def test_per_sample_solve_ivp_loop_matches_the_workbench_loop() -> None:
    """Same rig, noise, converters, estimator, law and servo: the trajectories coincide.

    Against the workbench's loop with 16 substeps per sample (converged: its difference from 8
    substeps is ~1e-10 m), a tight solve_ivp agrees to 1e-8 m over 60 samples; no reading
    is within that of an AD code boundary here, so the codes are the same in both runs.
    """
    model = make_model("unitau", 1)
    law = law_from_design(tune(model, "imsc", 0.05), "eq28", model=model, joint_regulation=True)
    ref = simulate(sampled.make_spec(sampled.fine_model(model, 16), law, 0.06, "compiled"))
    assert ref.ok
    loop = build_loop(sampled.make_spec(model, law, 0.06))
    run = per_sample_solve_ivp_loop(loop, law, rtol=1e-10, atol=1e-13)
    states = run.states
    assert states.shape == (ref.n_time, 2 * model.n + 2)
    np.testing.assert_allclose(states[:, 1:2] @ model.tip, ref.column("tip_deflection"), rtol=0, atol=1e-8)
    np.testing.assert_allclose(states[:, 0], ref.column("q_r"), rtol=0, atol=1e-8)
    # the same converter codes, sample by sample (the accuracy window of benchmark 2 is the whole run)
    trace, ref_trace = sampled.Trace.of_peer(run, model), sampled.Trace.of_result(ref)
    assert sampled.first_code_difference(trace, ref_trace) == ref.n_time
    assert sampled.window_error(trace, ref_trace, ref.n_time - 1) <= 1e-8


def test_code_difference_window() -> None:
    codes = np.zeros((5, 7))
    other = codes.copy()
    other[3, 6] = 0.5  # a different DA code at sample 3
    a = sampled.Trace(np.array([0.0, 1.0, 2.0, 3.0, 9.0]), codes)
    b = sampled.Trace(np.array([0.0, 1.0, 2.5, 3.0, 3.0]), other)
    assert sampled.first_code_difference(a, b) == 3
    assert sampled.window_error(a, b, 3) == 0.5  # samples 0..3: the state at 3 precedes the different code
    assert sampled.whole_deviation(a, b) == 6.0
    assert sampled.first_code_difference(a, a) == 5


# --------------------------------------------------------------------------- benchmark 1 at tiny size
def test_continuous_benchmark_accuracy_at_tiny_size() -> None:
    """Every runner meets the 1e-6 m check against the DOP853 reference; the JSON says so."""
    cfg = continuous.ContinuousConfig(config=make_rig("heavy"), n=2, duration=0.3, rounds=1)
    section, targets = continuous.run(cfg)
    acc = section["accuracy"]["runners"]
    assert set(acc) == {"workbench", "python-control", "scipy-LSODA", "scipy-Radau"}
    for name, rec in acc.items():
        assert rec["passed"], name
        assert rec["timed_error_m"] <= cfg.accuracy, name
    assert section["problem"]["output_samples"] == continuous.build_problem(cfg).t.size
    assert [t.name for t in targets] == ["continuous: speed-up vs python-control at equal accuracy",
                                         "continuous: speed-up vs scipy LSODA at equal accuracy"]
    assert all(t.measured is not None and t.measured > 0 for t in targets)


# --------------------------------------------------------------------------- benchmark 3 pieces
def _tiny_mpc() -> MpcDescription:
    return MpcDescription.from_rig(make_model("stiff", 1), horizon=10, sample_time=0.01, joint_limit=0.05)


def test_mpc_peers_solve_the_workbench_qp() -> None:
    """cvxpy (Clarabel), do-mpc (IPOPT) and the workbench's OSQP controller find the same plan.

    From a pluck large enough to make the joint stops active.  The two interior-point peers
    solve to ~1e-8; the workbench runs OSQP with tight tolerances (1e-9) and polishing here,
    so all plans agree to 1e-5 of the input bound.
    """
    pytest.importorskip("do_mpc", reason="the peers are in the bench extra (make installs it)")
    from fsms_design.bench.mpc_peers import CvxpyMpc, DoMpc

    d = _tiny_mpc()
    x0 = pluck_state(d.model, 0.05)
    wb = LinearMpc(d, osqp_settings={"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 200000},
                   time_budget=math.inf)
    u_wb = wb.command(x0, 0.0)
    assert wb.stats()["fallbacks_total"] == 0
    plan_wb = np.asarray(wb.plan.u) / d.input_scale
    cv = CvxpyMpc(d, solver="CLARABEL", solver_options={})
    dm = DoMpc(d)
    u_cv, u_dm = cv.command(x0, 0.0), dm.command(x0, 0.0)
    assert cv.failures == dm.failures == 0
    tol = 1e-5 * d.input_bound
    np.testing.assert_allclose(cv.last_plan, plan_wb, atol=tol)
    np.testing.assert_allclose(dm.last_plan, plan_wb, atol=tol)
    assert u_cv == pytest.approx(u_wb, abs=tol * d.input_scale)
    assert u_dm == pytest.approx(u_wb, abs=tol * d.input_scale)
    # the joint stop is active in the plan (else the limits would not be tested)
    assert np.max(np.abs(np.asarray(wb.plan.x)[:, 0])) > 0.9 * d.settings.joint_limit


def test_dense_peers_reach_the_workbench_optimum() -> None:
    """DAQP cold, PIQP dense and OSQP sparse solve exactly the workbench's QP: their optima agree
    with the dense workbench's to the benchmark's 1e-6 relative (measured ≤ 1e-8), also from
    beyond the joint stop, and the workbench's with the cvxpy/Clarabel oracle of test_mpc_qp."""
    from fsms_design.bench.mpc_peers import DaqpColdMpc, OsqpSparseMpc, PiqpDenseMpc
    from tests.test_mpc_qp import _oracle

    d = MpcDescription.from_rig(FsmsModel(make_rig("heavy").with_values(motor={"voltage_limit": 3.0}), 2),
                                joint_limit=0.1, horizon=20, sample_time=0.01)
    states = np.array([pluck_state(d.model, 0.03, 0.12), pluck_state(d.model, 0.03, 0.08) + np.r_[0, 0, 0, 0.3, 0, 0],
                       pluck_state(d.model, -0.02, -0.05)])
    peers = {"daqp": DaqpColdMpc(d), "piqp": PiqpDenseMpc(d), "osqp": OsqpSparseMpc(d)}
    out = mpc_step.optimum_agreement(d, states, peers)
    assert max(out["max_relative_difference"].values()) <= mpc_step.OPTIMUM_RTOL
    assert all(p.failures == 0 for p in peers.values())
    prob, _ = _oracle(d, states[0])
    assert out["objective"][0] == pytest.approx(prob.value, rel=1e-6)


def test_lockstep_equals_the_workbench_ideal_loop() -> None:
    """The benchmark's lockstep loop follows the simulator's sampled ideal loop (same substeps;
    the structured and the generic flexible-row solves differ by rounding only)."""
    d = _tiny_mpc()
    x0 = pluck_state(d.model, 0.02)
    run = mpc_step.lockstep(d.model, {"lqr": SaturatedLqr(d), "mpc": LinearMpc(d)}, x0, 0.1, d.settings.sample_time)
    for name, law in (("lqr", SaturatedLqr(d)), ("mpc", LinearMpc(d))):
        ref = simulate(SimulationSpec(d.model, law, disturbance=DisturbanceSpec("none"), ideal=True, initial_state=x0,
                                      duration=0.1, sample_time=d.settings.sample_time, plant_modes=d.model.n))
        # the simulator also commands at the last sample (t = 0.1 s), which the lockstep loop does not
        np.testing.assert_allclose(run.x[name], ref.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(run.u[name], ref.u[:-1], rtol=0, atol=1e-12)
        assert run.step_ms[name].shape == ref.u[:-1].shape


# --------------------------------------------------------------------------- benchmark 4 pieces
def test_batch_sizes() -> None:
    assert design_rate.batch_sizes(10, 4) == [3, 3, 2, 2]
    assert design_rate.batch_sizes(3, 8) == [1, 1, 1]
    assert sum(design_rate.batch_sizes(1000, 8)) == 1000


def test_relative_difference_of_nested_values() -> None:
    a = {"k": ["x", "y"], "m": {"z": np.array([1.0, 2.0, np.nan]), "s": 3.0}}
    b = {"k": ["x", "y"], "m": {"z": np.array([1.0, 2.0 * (1 + 1e-7), np.nan]), "s": 3.0}}
    assert design_rate.max_relative_difference(a, a) == 0.0 and design_rate.same_values(a, a)
    assert design_rate.max_relative_difference(a, b) == pytest.approx(1e-7, rel=1e-3)
    assert not design_rate.same_values(a, b)
    c = {"k": ["x", "y"], "m": {"z": np.array([1.0, 2.0, 0.0]), "s": 3.0}}
    assert design_rate.max_relative_difference(a, c) == math.inf  # NaN against a number
    assert design_rate.max_relative_difference(a, {"k": ["x"], "m": {}}) == math.inf


def test_monte_carlo_batches_identical_on_one_and_two_processes() -> None:
    rig = make_rig("unitau")
    model = FsmsModel(rig, 1)
    designs = {m: tune(model, m, 0.05).K for m in ("imsc", "place")}
    one = design_rate.parallel_monte_carlo(rig, 1, designs, 5, 7, jobs=1, batches=2)
    two = design_rate.parallel_monte_carlo(rig, 1, designs, 5, 7, jobs=2, batches=2)
    assert design_rate._same(one, two)
    assert one["factors"].shape == (5, len(one["keys"]))
    # the batches are exactly the library's Monte Carlo with generators default_rng([seed, batch])
    first = monte_carlo(rig, 1, designs, 3, np.random.default_rng([7, 0]))
    np.testing.assert_array_equal(one["factors"][:3], first.factors)
    np.testing.assert_array_equal(one["metrics"]["place"]["zeta_servo"][:3], first.metrics["place"]["zeta_servo"])
    summ = design_rate.mc_summary(one)
    assert set(summ) == {"imsc", "place"}


# --------------------------------------------------------------------------- the command
def _tiny_sizes(quick: bool = False, config: object = None) -> object:
    import fsms_design.bench as bench

    rig = make_rig("unitau")
    return bench.Sizes(
        continuous.ContinuousConfig(config=rig, n=1, duration=0.2, rounds=1),
        sampled.SampledConfig(config=rig, n=1, duration=0.03, search_duration=0.02, rounds=1),
        mpc_step.MpcConfig(config=rig, n=1, horizon=10, duration=0.05),
        design_rate.DesignConfig(config=rig, n=1, targets=2, methods=("imsc", "place"), mc_quick=True,
                                 mc_samples=4, mc_batch=2),
        truth_plant.TruthConfig(config=rig, n=1, duration=0.05, peer_duration=0.02, rounds=1, predictions=2),
        optimize_speed.OptimizeConfig(config=rig, n=1, sample_times=(0.01,), rounds=1, scenarios=2),
    )


def test_bench_command_end_to_end(monkeypatch: pytest.MonkeyPatch, tmp_path, capsys) -> None:
    pytest.importorskip("do_mpc", reason="the peers are in the bench extra (make installs it)")
    import fsms_design.bench as bench
    from fsms_design.cli import main

    monkeypatch.setattr(bench, "sizes", _tiny_sizes)
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path / "out")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["format"] == "fsms-design-bench" and out["quick"] is True
    assert [b["name"] for b in out["benchmarks"]] == ["continuous", "sampled", "mpc", "design", "truth", "optimize"]
    assert all("error" not in b for b in out["benchmarks"]), [b.get("error") for b in out["benchmarks"]]
    assert out["targets_total"] == len(out["targets"]) == 18
    opt = out["benchmarks"][5]  # each optimum was on target on its own loop prediction, so its time counts
    assert all(opt["accuracy"]["met"].values()) and all(t["measured"] is not None for t in out["targets"][-2:])
    for t in out["targets"]:
        assert {"name", "target", "measured", "met"} <= set(t)
        assert isinstance(t["met"], bool)
    for b in out["benchmarks"]:
        assert {"problem", "accuracy", "repetitions"} <= set(b)
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["targets"] == out["targets"]
    design = out["benchmarks"][3]
    mc = design["problem"]["monte_carlo"]
    assert mc["source"].startswith("robustness study") and mc["samples"] == 4 and mc["cases"] == 3
    assert design["accuracy"]["identical"] is True and not mc["failed_cases"]
    assert mc["max_relative_difference"] <= design_rate.AGREEMENT_RTOL
    page = (tmp_path / "out" / "index.html").read_text()
    assert "Targets" in page and "results.json" in page and "Paired ratios" in page


def test_failing_benchmark_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    import fsms_design.bench as bench

    def broken(cfg: object, progress: object) -> None:
        raise ImportError("No module named 'do_mpc'")

    monkeypatch.setattr(bench, "sizes", _tiny_sizes)
    monkeypatch.setitem(bench._RUNNERS, "mpc", broken)
    rep = bench.run_benchmarks(True, ("mpc",))
    assert "fsms-design[bench]" in rep["benchmarks"][0]["error"]
    assert len(rep["targets"]) == 9 and not any(t["met"] for t in rep["targets"])
    assert all(t["measured"] is None for t in rep["targets"])


@pytest.mark.parametrize("argv, needle", [
    (["bench", "--only", "nonsense"], "--only"),
    (["bench", "--config", "no-such-preset-or-file"], "no-such-preset-or-file"),
])
def test_bench_bad_input_is_one_line_exit_2(argv: list[str], needle: str, capsys) -> None:
    from fsms_design.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_optimize_bench_does_not_time_an_unstable_optimum() -> None:
    """Benchmark 6 times only an optimum on target: the same result with its loop prediction replaced by a diverging
    one (a thousand times the gain) is not met, though its predicted_zeta still reads on target."""
    from dataclasses import replace

    from fsms_design.design.optimize import TARGET_TOL, optimize
    from fsms_design.prediction import predict_loop

    model = make_model("unitau", 1)
    res = optimize(model, 0.05, sample_time=0.01)
    assert optimize_speed._met(res, 0.05)
    bad = replace(res, predicted=predict_loop(model, 1e3 * np.asarray(res.design.K), sample_time=0.01))
    # predicted_zeta is the design's recorded number (design.info), untouched by the swap: on target as before
    assert not bad.predicted.stable and abs(bad.predicted_zeta / 0.05 - 1.0) <= TARGET_TOL
    assert not optimize_speed._met(bad, 0.05)
