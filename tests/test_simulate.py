"""The closed-loop simulator: ideal loop vs linear design, Eq. 28 drift, paths agree, seeds, statuses."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fsms_design.analysis import closed_loop_metrics, joint_drift_rate, linear_first_mode
from fsms_design.controller import Eq28Law, LinearLaw, PythonLaw, SingularLawError, law_from_design, zero_law
from fsms_design.design import tune
from fsms_design.errors import ConfigError, InputError
from fsms_design.model import FsmsModel
from fsms_design.plant import DisturbanceSpec
from fsms_design.sim import EFFORT_CHANNELS, SimulationSpec, cache, codegen, simulate
from fsms_design.status import Status

from .conftest import make_model, make_rig


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Compiled sample functions go to a per-session folder (compiled once per structure)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FSMS_CACHE", str(tmp_path_factory.mktemp("fsms-cache")))
        yield


def _imsc(model: FsmsModel, zeta: float):
    return tune(model, "imsc", zeta)


# --------------------------------------------------------------------------- ideal loop
@pytest.mark.parametrize(("name", "n", "method", "zeta"), [
    ("unitau", 1, "imsc", 0.05), ("unitau", 3, "lqr", 0.05), ("heavy", 2, "imsc", 0.03), ("stiff", 1, "place", 0.1),
])
def test_ideal_damping_matches_linear_design(name: str, n: int, method: str, zeta: float) -> None:
    """Small-amplitude nonlinear response of the ideal loop: damping within 5 % of the linear design."""
    model = make_model(name, n)
    res = tune(model, method, zeta)
    law = law_from_design(res)
    zeta_lin, omega = linear_first_mode(model, law.linear_gain())
    duration = min(30.0, 5.0 / (zeta_lin * omega))  # the decay window ends at 5 % anyway
    # The simulator against the linear design on the same model (P = n); truth plants: tests/test_truth_plant.py.
    r = simulate(SimulationSpec(model, law, disturbance=DisturbanceSpec("pluck", 1e-3), duration=duration, ideal=True,
                                plant_modes=n))
    assert r.status is Status.OK and r.backend == "compiled" and r.info["integrator"] == "rk4"
    m = closed_loop_metrics(r, design_damping=zeta_lin)
    assert m["damping_fit"] == pytest.approx(zeta_lin, rel=0.05)
    assert m["damping_log_decrement"] == pytest.approx(zeta_lin, rel=0.05)
    assert abs(m["damping_difference_rel"]) < 0.05
    assert zeta_lin == pytest.approx(res.damping_ratios[0], rel=1e-6)


@pytest.mark.parametrize("integrator", ["rk4", "cvodes"])
def test_continuous_ideal_loop_matches_an_independent_integration(integrator: str) -> None:
    """Compiled RK4 / CVODES on the CasADi closed loop vs DOP853 on numpy ``accel_dynamics`` and ``command``."""
    model = make_model("heavy", 2)
    law = law_from_design(_imsc(model, 0.05))
    spec = SimulationSpec(model, law, disturbance=DisturbanceSpec("pluck", 0.01), duration=2.0, ideal=True,
                          ideal_integrator=integrator, plant_modes=model.n)  # the reference integrates the model
    r = simulate(spec)
    assert r.backend == ("cvodes" if integrator == "cvodes" else "compiled")
    n = model.n
    x0 = r.data[0, 1 : 2 * n + 3]

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return model.accel_dynamics(x, law.command(x, t), 0.0)

    sol = solve_ivp(rhs, (0.0, 2.0), x0, method="DOP853", rtol=1e-12, atol=1e-14, t_eval=r.t)
    states = r.data[:, 1 : 2 * n + 3]
    scale = np.abs(sol.y.T).max(axis=0)
    # CVODES at rtol 1e-10 and RK4 at h|λ|max <= 0.1 (frequency error <= 1e-6 per unit time scale,
    # measured ~1e-9 here): agreement to 1e-7 of the largest state.
    np.testing.assert_allclose(states, sol.y.T, atol=1e-7 * scale.max(), rtol=0)
    np.testing.assert_allclose(r.column("ddq_r_cmd"), [law.command(x, 0.0) for x in states], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- Eq. 28
def test_literal_eq28_drifts_and_stops_singular() -> None:
    """docs/model.rst item 4: ~0.2 rad/s after a 20 mm pluck at ζ = 0.05, then singular M_rf, no exception."""
    model = make_model("unitau", 1)
    res = _imsc(model, 0.05)
    literal = law_from_design(res, "eq28", model=model)
    for ideal in (True, False):
        r = simulate(SimulationSpec(model, literal, disturbance=DisturbanceSpec("pluck", 0.02), duration=12.0,
                                    ideal=ideal))
        assert r.status is Status.SINGULAR, r.message
        assert 0 < r.n_time < 12001 and np.all(np.isfinite(r.data))
        q = r.column("q_r")
        assert np.all(np.abs(np.cos(q)) >= model.rig.simulation.singular_cos - 1e-3)
        drift = abs(joint_drift_rate(r.t, q, r.column("dq_r")))
        # d/dt sin q_r is the conserved coupling momentum per m_r L_r/2 φ(L): 0.20 rad/s measured.
        assert 0.15 < drift < 0.25, drift
        assert 3.0 < r.t[-1] < 8.0  # "runs into the singularity within seconds"
    regulated = law_from_design(res, "eq28", model=model, joint_regulation=True)
    np.testing.assert_allclose(regulated.linear_gain(), res.K, rtol=1e-12, atol=1e-12)
    r = simulate(SimulationSpec(model, regulated, disturbance=DisturbanceSpec("pluck", 0.02), duration=25.0,
                                ideal=True))
    assert r.status is Status.OK
    q = r.column("q_r")
    assert abs(q[-1]) < 2e-3 < np.abs(q).max()  # the joint moved and came home
    assert closed_loop_metrics(r)["damping_fit"] == pytest.approx(0.05, rel=0.05)


def test_eq28_law_forms_agree() -> None:
    """Numeric and CasADi forms of Eq. 28 agree; near cos q_r = 0 the numeric form raises singular."""
    import casadi as ca

    model = make_model("heavy", 2)
    res = _imsc(model, 0.04)
    law = Eq28Law(model, res.G_P, res.G_D, regulation=res.K * 0.1)
    x = ca.SX.sym("x", 6)
    f = ca.Function("l", [x], list(law.symbolic(x, 0.0)))
    fp = ca.Function("lp", [x], list(law.symbolic(x, 0.0, ca.DM(law.parameters()))))
    xs = np.array([0.4, 1e-3, -2e-4, 0.3, 0.02, -0.01])
    assert float(f(xs)[0]) == pytest.approx(law.command(xs, 0.0), rel=1e-12)
    assert float(fp(xs)[0]) == pytest.approx(law.command(xs, 0.0), rel=1e-12)
    near = xs.copy()
    near[0] = math.pi / 2 - 0.01
    with pytest.raises(SingularLawError):
        law.command(near, 0.0)
    assert float(f(near)[1]) == 1.0 and float(f(near)[0]) == 0.0


# --------------------------------------------------------------------------- paths and seeds
def test_python_loop_equals_compiled_and_casadi() -> None:
    """A linear law gives the same run in the compiled, CasADi-VM and plain Python paths."""
    model = make_model("stiff", 2)
    law = law_from_design(_imsc(model, 0.05))
    base = {"disturbance": DisturbanceSpec("tip-doublet", 0.5, 0.05, 0.02), "duration": 0.8, "seed": 3}
    compiled = simulate(SimulationSpec(model, law, **base))
    python = simulate(SimulationSpec(model, PythonLaw(law), **base))
    vm = simulate(SimulationSpec(model, law, backend="casadi", **base))
    assert (compiled.backend, python.backend, vm.backend) == ("compiled", "python", "casadi")
    for other in (python, vm):
        assert other.status is compiled.status is Status.OK
        assert other.channels == compiled.channels
        # Same operations in a different order (C vs the CasADi VM): agreement to rounding. An
        # ADC code flipping at a rounding boundary would show as a 1-LSB jump, far beyond this.
        np.testing.assert_allclose(other.data, compiled.data, rtol=1e-9, atol=1e-12)
    ideal = {"disturbance": DisturbanceSpec("pluck", 0.005), "duration": 0.5, "ideal": True, "continuous": False}
    a = simulate(SimulationSpec(model, law, **ideal))
    b = simulate(SimulationSpec(model, PythonLaw(law), **ideal))
    assert a.backend == "compiled" and b.backend == "python"
    np.testing.assert_allclose(a.data, b.data, rtol=1e-10, atol=1e-14)


def test_seeds() -> None:
    """Same seed: identical; another seed: other noise (ADC readings differ), nearly the same plant."""
    model = make_model("unitau", 1)
    law = law_from_design(_imsc(model, 0.05))
    runs = [simulate(SimulationSpec(model, law, duration=1.0, seed=s)) for s in (5, 5, 6)]
    np.testing.assert_array_equal(runs[0].data, runs[1].data)
    adc = runs[0].column("adc_strain_1"), runs[2].column("adc_strain_1")
    assert np.mean(adc[0] != adc[1]) > 0.2
    tip = runs[0].column("tip_deflection"), runs[2].column("tip_deflection")
    assert np.max(np.abs(tip[0] - tip[1])) < 0.02 * np.max(np.abs(tip[0]))
    lsb = 2 * model.rig.sensors.adc_range / 2**model.rig.sensors.adc_bits
    np.testing.assert_allclose(adc[0] / lsb, np.round(adc[0] / lsb), atol=1e-9)  # quantised readings


# --------------------------------------------------------------------------- the paper's figures
def test_open_loop_decay_and_the_002_law() -> None:
    """Figs. 4–7 on unitau: the servo-held beam rings ~40 s; the ζ = 0.02 law cuts that to 0.2–0.6 of it."""
    model = make_model("unitau", 1)
    open_loop = simulate(SimulationSpec(model, zero_law(1), duration=60.0))
    closed = simulate(SimulationSpec(model, law_from_design(_imsc(model, 0.02)), duration=60.0))
    t_open = closed_loop_metrics(open_loop)["settling_time_s"]
    t_closed = closed_loop_metrics(closed)["settling_time_s"]
    assert 32.0 < t_open < 48.0, t_open  # 37.8 s measured
    assert 0.2 < t_closed / t_open < 0.6, (t_closed, t_open)  # 0.34 measured (paper: "half")
    m = closed_loop_metrics(closed, design_damping=0.02)
    assert abs(m["damping_difference_rel"]) < 0.1  # realistic loop: -2 % measured, reported not hidden
    assert m["peak_voltage_v"] > 0 and m["rms_voltage_v"] > 0 and m["peak_current_a"] > 0


@pytest.mark.parametrize("estimator", ["static", "least-squares", "kalman"])
def test_estimators_in_the_loop(estimator: str) -> None:
    """Each estimator closes the realistic loop and gives the designed damping within 10 %."""
    model = FsmsModel(make_rig("unitau").with_values(beam={"damping_ratio": 0.01}), 1)
    r = simulate(SimulationSpec(model, law_from_design(_imsc(model, 0.05)), estimator=estimator, duration=12.0))
    assert r.status is Status.OK and r.estimator == estimator
    assert closed_loop_metrics(r)["damping_fit"] == pytest.approx(0.05, rel=0.1)


def test_paper_sample_time_and_multirate_servo() -> None:
    """Ts = 32 ms runs; a 1 ms servo under a 4 ms controller holds the joint like the 1 ms loop does."""
    model = make_model("unitau", 1)
    r = simulate(SimulationSpec(model, law_from_design(_imsc(model, 0.02)), duration=10.0, sample_time=0.032))
    assert r.status is Status.OK and r.info["servo"]["bandwidth_rad_s"] == pytest.approx(0.3 / 0.032)
    single = simulate(SimulationSpec(model, None, duration=12.0))
    multi_model = FsmsModel(make_rig("unitau").with_values(control={"sample_time": 0.004},
                                                            servo={"sample_time": 0.001}), 1)
    multi = simulate(SimulationSpec(multi_model, None, duration=12.0))
    assert multi.info["servo"]["sample_time_s"] == 0.001 and multi.sample_time == 0.004
    z1, z4 = (closed_loop_metrics(x)["damping_fit"] for x in (single, multi))
    assert z4 == pytest.approx(z1, rel=0.1)
    with pytest.raises(InputError, match=r"servo\.sample_time"):
        simulate(SimulationSpec(FsmsModel(make_rig("unitau").with_values(servo={"sample_time": 0.0007}), 1),
                                None, duration=0.1))


# --------------------------------------------------------------------------- disturbances and limits
def test_doublets_excite_the_beam() -> None:
    model = make_model("heavy", 1)
    law = law_from_design(_imsc(model, 0.05))
    jd = simulate(SimulationSpec(model, law, disturbance=DisturbanceSpec("doublet", 0.05), duration=3.0))
    assert jd.status is Status.OK
    assert np.max(jd.column("q_r_ref")) == pytest.approx(0.05, rel=0.05)
    assert np.max(np.abs(jd.column("tip_deflection"))) > 1e-4
    td = simulate(SimulationSpec(model, law, disturbance=DisturbanceSpec("tip-doublet", 2.0), duration=3.0))
    assert np.max(td.column("f_tip")) == pytest.approx(2.0, rel=1e-3)
    assert np.max(np.abs(td.column("tip_deflection"))) > 1e-4


def test_current_limit_and_coulomb_friction() -> None:
    """A 0.3 A limit is held (and counted); Coulomb friction runs; saturation counts are integers."""
    rig = make_rig("unitau").with_values(motor={"current_limit": 0.3}, link={"coulomb_friction": 0.02})
    model = FsmsModel(rig, 1)
    r = simulate(SimulationSpec(model, law_from_design(_imsc(model, 0.05)),
                                disturbance=DisturbanceSpec("doublet", 0.2, 0.1), duration=2.0))
    assert r.status is Status.OK
    assert r.saturation["current"] > 0 and isinstance(r.saturation["current"], int)
    assert np.max(np.abs(r.column("current"))) <= 0.3 + 1e-12


# --------------------------------------------------------------------------- statuses
def test_divergence_is_a_status_not_nan() -> None:
    """An unstable law ends as 'diverged' with only finite samples kept (realistic and ideal)."""
    model = make_model("unitau", 1)
    k = np.array([0.0, 3000.0, 0.0, 300.0])  # u = -K x pumps the beam (negative stiffness and damping)
    for ideal in (False, True):
        r = simulate(SimulationSpec(model, LinearLaw(k), disturbance=DisturbanceSpec("pluck", 0.01), duration=20.0,
                                    ideal=ideal))
        assert r.status is Status.DIVERGED, (ideal, r.status, r.message)
        assert 0 < r.n_time < 20001 and np.all(np.isfinite(r.data))
        assert "diverged" in r.message or "non-finite" in r.message


class _BadLaw:
    n_states = 4

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def command(self, x_hat: np.ndarray, t: float) -> float:
        self.calls += 1
        if self.calls < 50:
            return 0.0
        if self.mode == "nan":
            return float("nan")
        if self.mode == "singular":
            raise SingularLawError("no can do")
        raise ValueError("broken")


@pytest.mark.parametrize(("mode", "status"), [("nan", Status.FAILED), ("singular", Status.SINGULAR),
                                              ("raise", Status.FAILED)])
def test_python_law_failures_keep_the_run(mode: str, status: Status) -> None:
    model = make_model("unitau", 1)
    r = simulate(SimulationSpec(model, _BadLaw(mode), duration=0.2))
    assert r.status is status and r.n_time == 49 and r.backend == "python"
    assert np.all(np.isfinite(r.data))


def test_spec_validation() -> None:
    model = make_model("unitau", 1)
    bad = [{"duration": 0.0}, {"duration": float("inf")}, {"sample_time": -1e-3}, {"seed": -1}, {"seed": 1.5},
           {"estimator": "magic"}, {"law": LinearLaw(np.zeros(6))}, {"backend": "gpu"}, {"q_r0": float("nan")}]
    for kw in bad:
        with pytest.raises(InputError):
            SimulationSpec(model, **kw)
    with pytest.raises(InputError, match="no CasADi form"):
        simulate(SimulationSpec(model, PythonLaw(zero_law(1)), duration=0.1, backend="compiled"))


def test_spec_errors_name_the_key_the_value_and_the_range() -> None:
    model = make_model("unitau", 1)
    cases = [({"duration": 0.0}, "duration = 0.0: expected a finite number in (0, 3600] [s]"),
             ({"duration": 5e-4, "sample_time": 1e-3}, "duration = 0.0005: expected a number in [0.001, 3600] [s]"),
             ({"sample_time": 2.0}, "sample_time = 2.0: expected a finite number in [1e-05, 1] [s]"),
             ({"seed": -1}, "seed = -1: expected an integer >= 0"),
             ({"backend": "gpu"}, "backend = 'gpu': expected one of ['auto', 'compiled', 'casadi', 'python']"),
             ({"law": LinearLaw(np.zeros(6))}, "law.n_states = 6: expected 4"),
             ({"initial_state": [0.0, 1e-3, 0.0]}, "initial_state = [0.0, 0.001, 0.0]: expected 4 finite numbers"),
             ({"initial_state": [0.0, np.nan, 0.0, 0.0]}, "initial_state = [0.0, nan, 0.0, 0.0]: expected 4")]
    for kw, start in cases:
        with pytest.raises(ConfigError) as info:
            SimulationSpec(model, **kw)
        assert str(info.value).startswith(start) and "\n" not in str(info.value), str(info.value)
    spec = SimulationSpec(model, seed=np.int64(3), duration=np.float64(0.5))  # numpy scalars are numbers
    assert spec.seed == 3 and type(spec.seed) is int and spec.n_samples == 501


@pytest.mark.parametrize("loop", [{}, {"ideal": True}, {"ideal": True, "ideal_integrator": "cvodes"},
                                  {"ideal": True, "backend": "python"}])
def test_an_initial_state_is_the_start_of_every_loop(loop: dict) -> None:
    """``initial_state`` equal to the pluck's start gives the pluck's run bit for bit (a pluck's
    signals are zero, so only the start differs from no disturbance); another start, another run."""
    model = make_model("stiff", 1)
    law = law_from_design(_imsc(model, 0.05))
    law = PythonLaw(law) if loop.get("backend") == "python" else law
    loop = {**loop, "plant_modes": 1}  # a design-sized state on the design-sized plant
    pluck = SimulationSpec(model, law, disturbance=DisturbanceSpec("pluck", 0.01), duration=0.3, seed=2, **loop)
    given = SimulationSpec(model, law, disturbance=DisturbanceSpec("none"), initial_state=pluck.x0, duration=0.3,
                           seed=2, **loop)
    a, b = simulate(pluck), simulate(given)
    assert a.ok and b.ok and a.channels == b.channels
    np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_array_equal(b.x[0], pluck.x0)
    assert not given.initial_state.flags.writeable
    x0 = np.array([0.05, -4e-3, 0.1, 0.0])  # off the joint's rest angle, moving, beam deflected the other way
    c = simulate(SimulationSpec(model, law, initial_state=x0, duration=0.3, seed=2, **loop))
    np.testing.assert_array_equal(c.x[0], x0)
    assert c.column("tip_deflection")[0] == pytest.approx(float(model.tip_deflection(x0)))
    assert c.x.shape == (c.n_time, 4) and np.array_equal(c.u, c.column("ddq_r_cmd"))


def test_ideal_sampled_loop_reports_the_quasi_static_effort() -> None:
    """The current it reports, as joint torque in the torque-driven model with the same tip force,
    reproduces the joint acceleration the ideal servo imposed (Eq. 14's joint row inverted)."""
    model = make_model("heavy", 2)
    law = law_from_design(_imsc(model, 0.05))
    r = simulate(SimulationSpec(model, PythonLaw(law), disturbance=DisturbanceSpec("tip-doublet", 0.5, 0.05, 0.02),
                                duration=0.2, ideal=True, plant_modes=model.n))
    assert r.ok and r.channels[-2:] == EFFORT_CHANNELS and r.units[-2:] == ("V", "A")
    mot = model.rig.motor
    acc, f_tip, amps = r.column("ddq_r_ref"), r.column("f_tip"), r.column("quasi_static_current")
    assert np.abs(f_tip).max() > 0.4  # the doublet is in the window
    for k in range(0, r.n_time, 20):
        tau = amps[k] * mot.gear_ratio * mot.torque_constant
        # Coulomb friction is zero on this rig; the solve is exact up to rounding
        assert model.dynamics(r.x[k], tau, f_tip[k])[model.n + 1] == pytest.approx(acc[k], rel=1e-9, abs=1e-9)
    volts = r.column("quasi_static_voltage")
    np.testing.assert_allclose(volts, mot.resistance * amps + mot.back_emf_constant * mot.gear_ratio * r.column("dq_r"),
                               rtol=1e-12, atol=1e-12)
    continuous = simulate(SimulationSpec(model, law, duration=0.2, ideal=True))
    assert not continuous.has("quasi_static_voltage") and not continuous.has("voltage")


def test_result_is_immutable_and_written(tmp_path) -> None:
    model = make_model("unitau", 1)
    r = simulate(SimulationSpec(model, None, duration=0.2))
    assert not r.data.flags.writeable
    with pytest.raises(ValueError):
        r.data[0, 0] = 1.0
    with pytest.raises(TypeError):
        r.saturation["voltage"] = 3  # type: ignore[index]
    cols = r.column_names
    assert cols[0] == "t_s" and "tip_deflection_m" in cols and "voltage_v" in cols and "q_r_rad" in cols
    paths = r.write(tmp_path / "out")
    back = np.load(paths["npz"])
    np.testing.assert_array_equal(back["data"], r.data)
    assert list(back["columns"]) == list(cols)
    header = open(paths["csv"]).readline().strip().split(",")
    assert header == list(cols)
    table = np.loadtxt(paths["csv"], delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table, r.data)
    assert not list((tmp_path / "out").glob(".*tmp"))


def test_fallback_without_a_compiler(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """No compiler, or a failing one: the same function runs in the CasADi VM, with the same result."""
    model = make_model("unitau", 1)
    law = law_from_design(_imsc(model, 0.05))
    ref = simulate(SimulationSpec(model, law, duration=0.3))
    cache.clear_function_cache()  # build again: nothing in memory
    monkeypatch.setattr(codegen, "_compiler", lambda: None)
    r = simulate(SimulationSpec(model, law, duration=0.3))
    assert r.backend == "casadi" and "no C compiler" in r.info["compile_note"]
    np.testing.assert_allclose(r.data, ref.data, rtol=1e-9, atol=1e-12)
    monkeypatch.setattr(codegen, "_compiler", lambda: "/bin/false")
    monkeypatch.setenv("FSMS_CACHE", str(tmp_path))  # an empty cache: it has to compile
    cache.clear_function_cache()
    r2 = simulate(SimulationSpec(model, law, duration=0.3))
    assert r2.backend == "casadi" and "compiler failed" in r2.info["compile_note"]

