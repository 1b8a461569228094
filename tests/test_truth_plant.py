"""The truth plant (P > n modes) in the realistic loop, and the exact linear prediction of that loop.

The prediction (:mod:`fsms_design.prediction`) and the simulator (:mod:`fsms_design.sim`) are
written independently — a matrix composition of zero-order-hold blocks against a CasADi
graph of the nonlinear plant integrated by ETDRK4 — and must agree: exactly on the
one-period map (up to the simulator's integration error), and through a decay fit on the
nonlinear response.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from fsms_design import sensors as sensors_module
from fsms_design.controller import law_from_design
from fsms_design.decay import decay_damping
from fsms_design.design import tune
from fsms_design.model import FsmsModel
from fsms_design.plant import DisturbanceSpec
from fsms_design.prediction import LoopParts, one_period_map, plant_chain_model, predict, predict_loop
from fsms_design.sensors import SensorSuite
from fsms_design.sim import RealisticLoop, SimulationSpec, simulate
from fsms_design.status import Status

from .conftest import make_model, make_rig


# --------------------------------------------------------------------------- sensors on the truth plant
@pytest.mark.parametrize("name", ["unitau", "heavy"])
def test_gauges_read_the_curvature_of_a_single_plant_mode(name: str) -> None:
    """A static deflection in one locked mode of the truth plant (one the design does not know) gives each
    gauge ``GF V_exc G (t/2) w''(x_k) / 2`` of that exact shape, ``w'' = Σ_i Φ_ij φ_i''(x_k)`` from the
    closed-form second derivatives of Eq. 2, to within one AD step (the first sample, noise off)."""
    quiet = {"pot_noise": 0.0, "tach_noise": 0.0, "strain_noise": 0.0, "accel_noise": 0.0, "adc_bits": 24}
    design = FsmsModel(make_rig(name).with_values(sensors=quiet), 1)
    p = 5
    plant = FsmsModel(design.rig, p)
    phi = plant.locked_modes[1]
    s = SensorSuite(plant)
    xg = s.gauge_positions
    k_i = np.arange(1, p + 1) * np.pi / plant.rig.beam.length
    sign = np.where(np.arange(1, p + 1) % 2 == 1, 1.0, -1.0)
    ddphi = k_i**2 * (np.cos(np.outer(xg, k_i)) + sign)  # φ_i''(x_k) = k_i² (cos k_i x_k + s_i)
    volts_per_curvature = 0.5 * plant.rig.beam.thickness * s.gains[2]
    for j in (1, 3):  # locked modes 2 and 4: unmodelled by the one-mode design
        shape = phi[:, j] * (5.0 / np.max(np.abs(volts_per_curvature * ddphi @ phi[:, j])))  # 5 V at most
        x0 = np.zeros(2 * p + 2)
        x0[1 : p + 1] = shape
        spec = SimulationSpec(design, None, estimator="static", disturbance=DisturbanceSpec("none"),
                              initial_state=x0, duration=design.rig.control.sample_time, plant_modes=p)
        r = simulate(spec)
        expected = volts_per_curvature * ddphi @ shape
        got = np.array([r.column(f"adc_strain_{k}")[0] for k in (1, 2, 3)])
        np.testing.assert_allclose(got, expected, rtol=0, atol=s.adc.lsb)
        assert np.max(np.abs(expected)) > 1e3 * s.adc.lsb  # a real reading, not the floor


# --------------------------------------------------------------------------- prediction = the simulator's map
def _simulator_map(spec: SimulationSpec, monkeypatch: pytest.MonkeyPatch) -> tuple[np.ndarray, RealisticLoop]:
    """The Jacobian of the simulator's one-sample function at rest, with ideal converters.

    The converters' rounding has a zero derivative (it would cut the loop open), so for this
    check they pass the voltage through; the noise inputs are zero.
    """
    monkeypatch.setattr(sensors_module.Converter, "convert", lambda self, v: (v, 0.0 * v))
    loop = RealisticLoop(spec)
    f = loop.full(spec.law)
    c = ca.SX.sym("c", f.size1_in(0))
    inp = ca.SX.sym("i", f.size1_in(1))
    par = ca.SX.sym("p", f.size1_in(2))
    jac = ca.Function("one_period_jacobian", [c, inp, par], [ca.jacobian(f(c, inp, par)[0], c)])
    c0 = np.zeros(f.size1_in(0))  # rest at q_r0 = 0, estimator at rest, "first" flag off
    m = np.asarray(jac(c0, np.zeros(f.size1_in(1)), np.r_[spec.law.parameters(), 0.0]))
    return m[:-1, :-1], loop  # drop the "first sample" flag


def _clusters(z: np.ndarray, tol: float) -> list[np.ndarray]:
    """Eigenvalues grouped where they lie within ``tol`` of each other (a defective cluster, e.g. the
    servo's double pole, is perturbed by sqrt(eps); its mean is well conditioned)."""
    groups: list[list[complex]] = []
    for v in sorted(z, key=lambda c: (c.real, c.imag)):
        for g in groups:
            if min(abs(v - u) for u in g) < tol:
                g.append(v)
                break
        else:
            groups.append([v])
    return [np.array(g) for g in groups]


@pytest.mark.parametrize(("name", "n", "p", "ts", "servo_ts", "estimator"), [
    ("unitau", 1, 4, 1e-3, None, "kalman"),
    ("heavy", 2, 5, 5e-3, 1e-3, "kalman"),
    ("stiff", 1, 3, 2e-3, None, "static"),
])
def test_prediction_is_the_simulators_one_period_map(name: str, n: int, p: int, ts: float, servo_ts: float | None,
                                                     estimator: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Eigenvalues of the exact prediction against those of the differentiated simulator, 1e-6 relative.

    The simulator's map differs only by its integration error; with 40 substeps per servo sample
    (ETDRK4, error ~(h ω)^5) it is below 1e-8 here.  Poles with |z| < 1e-3 (faster than 7/Ts: the
    motor current, the filters) are beyond any sampled identification and not compared.
    """
    rig = make_rig(name).with_values(simulation={"max_step": (servo_ts or ts) / 40, "step_frequency_ratio": 0.05})
    if servo_ts:
        rig = rig.with_values(servo={"sample_time": servo_ts})
    model = FsmsModel(rig, n)
    law = law_from_design(tune(model, "imsc", 0.05))
    spec = SimulationSpec(model, law, estimator=estimator, sample_time=ts, duration=ts, plant_modes=p)
    jm, loop = _simulator_map(spec, monkeypatch)
    plant = spec.plant_model
    parts = LoopParts(plant_chain_model(plant, SensorSuite(plant, ts, loop.ts_servo)), loop.estimator, loop.servo,
                      law.linear_gain(), ts, loop.ts_servo)
    mp = one_period_map(parts)
    assert mp.shape == jm.shape
    zp = np.linalg.eigvals(mp)
    zj = np.linalg.eigvals(jm)
    slow_p, slow_j = zp[np.abs(zp) > 1e-3], zj[np.abs(zj) > 1e-3]
    assert slow_p.size == slow_j.size
    for cluster in _clusters(slow_p, 1e-4):
        near = np.array([slow_j[np.argmin(np.abs(slow_j - c))] for c in cluster])
        assert abs(near.mean() - cluster.mean()) <= 1e-6 * abs(cluster.mean()), cluster
    pred = predict(spec)
    assert pred.plant_modes == p and [m.index for m in pred.modes] == list(range(1, p + 1))


# --------------------------------------------------------------------------- the nonlinear loop agrees
def _fitted(r, ts: float) -> tuple[float, float]:
    # down to 1 % of the first peak (0.2 mm): a loop damped to zeta ~ 0.3 leaves only three half-cycles
    # above 5 %; the quantisation floor of the loop is ~0.1 mm
    est = decay_damping(r.t, r.column("tip_deflection"), t_start=0.0, floor=0.01)
    return est.zeta, est.omega_d


CASES = [  # (rig, n, method, estimator, Ts): every method, estimator and sample time on three rigs
    ("unitau", 1, "imsc", "kalman", 1e-3),
    ("unitau", 1, "lqr", "static", 1e-2),
    ("unitau", 2, "place", "kalman", 1e-2),
    ("unitau-4ms-servo", 1, "imsc", "static", 0.032),
    ("unitau", 3, "lqr", "kalman", 1e-3),
    ("heavy", 1, "place", "static", 1e-3),
    ("heavy", 2, "lqr", "least-squares", 1e-2),
    ("heavy", 1, "imsc", "kalman", 0.032),
    ("stiff", 1, "imsc", "static", 1e-3),
    ("stiff", 3, "place", "kalman", 1e-3),
    ("stiff", 2, "imsc", "kalman", 1e-2),
]


@pytest.mark.parametrize(("name", "n", "method", "estimator", "ts"), CASES)
def test_nonlinear_decay_agrees_with_the_prediction(name: str, n: int, method: str, estimator: str,
                                                    ts: float) -> None:
    """20 mm pluck, default truth plant: the damping fitted to the simulated tip deflection is within 5 %
    of the predicted damping of the beam mode it decays at (the one nearest the fitted frequency)."""
    if name == "unitau-4ms-servo":  # the paper's 32 ms loop with a servo sampled 8x faster (its 40 s decay)
        model = FsmsModel(make_rig("unitau").with_values(servo={"sample_time": 0.004}), n)
    else:
        model = make_model(name, n)
    design = tune(model, method, 0.05)
    law = law_from_design(design)
    pred = predict_loop(model, design.K, estimator=estimator, sample_time=ts)
    assert pred.stable, pred.to_json()
    mode1 = min(pred.modes, key=lambda m: m.index)
    duration = min(60.0, 6.0 / (mode1.damping_ratio * mode1.frequency_rad_s))
    r = simulate(SimulationSpec(model, law, estimator=estimator, sample_time=ts, duration=duration,
                                disturbance=DisturbanceSpec("pluck", 0.02)))
    assert r.status is Status.OK and r.info["plant_modes"] == pred.plant_modes > n
    zeta, omega = _fitted(r, ts)
    mode = min(pred.modes, key=lambda m: abs(m.frequency_rad_s - omega))
    assert mode.index == 1  # a pluck decays in the first mode
    assert zeta == pytest.approx(mode.damping_ratio, rel=0.05), (zeta, mode.to_json())


def test_an_unstable_prediction_grows_in_the_simulation() -> None:
    """Three-mode pole placement read by the least-squares gauges at 1 ms: the prediction finds the third
    beam mode unstable (the gauges' view of it through the anti-alias filters and the estimator).  Started in
    that mode's shape, the nonlinear simulation grows at the predicted rate: a log-linear fit of the mode's
    half-cycle peaks until the growing demand first reaches the acceleration limit (which then caps the
    growth), 5 % (measured 0.6 %; the sensor noise adds a random part of ~1e-2 of the start)."""
    from fsms_design.decay import half_cycle_peaks

    model = make_model("unitau", 3)
    design = tune(model, "place", 0.1)
    ts = 1e-3
    pred = predict_loop(model, design.K, estimator="least-squares", sample_time=ts)
    assert not pred.stable and pred.verdict(0.1).status in (Status.UNSTABLE, Status.SPILLOVER_UNSTABLE)
    bad = min(pred.modes, key=lambda m: m.damping_ratio)
    sigma = -bad.damping_ratio * bad.frequency_rad_s  # predicted growth rate [1/s]
    assert sigma > 5.0
    p = pred.plant_modes
    plant = FsmsModel(model.rig, p)
    shapes = plant.locked_modes[1]
    x0 = np.zeros(2 * p + 2)
    x0[1 : p + 1] = 1e-5 * shapes[:, bad.index - 1]  # eta = 1e-5 sqrt(kg) m in the growing mode
    r = simulate(SimulationSpec(model, law_from_design(design), estimator="least-squares", sample_time=ts,
                                duration=1.0, disturbance=DisturbanceSpec("none"), initial_state=x0))
    eta = r.x[:, 1 : p + 1] @ (shapes.T @ plant.M_ff_locked)[bad.index - 1]  # eta = Phi^T M q_f
    tp, yp = half_cycle_peaks(r.t, eta)
    limited = np.flatnonzero(np.abs(r.u) > model.rig.servo.acceleration_limit)
    assert limited.size, "the growing mode never reached the acceleration limit"
    keep = (tp > 0.02) & (tp < r.t[limited[0]])
    assert keep.sum() > 20 and np.abs(yp[keep]).max() > 5 * np.abs(yp[keep]).min()  # a real growth
    slope = np.polyfit(tp[keep], np.log(np.abs(yp[keep])), 1)[0]
    assert slope == pytest.approx(sigma, rel=0.05), (slope, sigma)


@pytest.mark.parametrize(("name", "n", "estimator", "ts"), [("unitau", 2, "kalman", 1e-3), ("heavy", 1, "static", 1e-2),
                                                            ("stiff", 3, "least-squares", 2e-3)])
def test_prediction_equals_the_loop_built_in_python_control(name: str, n: int, estimator: str, ts: float) -> None:
    """The same sampled loop assembled independently from python-control blocks (``sample_system`` of the plant
    chain, the estimator, the law, the servo with its reference generator, ``interconnect``) has the
    prediction's poles: cluster means agree to 1e-6 relative (two different compositions of the same
    matrices, whose entries span ~1e-6..1e5; measured 4e-10..1.3e-7 over two LAPACK builds, the largest at a
    triple pole of the Kalman loop, where the eigenvalues themselves move by eps^(1/3) ~ 6e-6))."""
    from fsms_design.bench.truth_plant import eigen_agreement, python_control_poles
    from fsms_design.prediction import predict_parts

    model = make_model(name, n)
    law = law_from_design(tune(model, "imsc", 0.05))
    spec = SimulationSpec(model, law, estimator=estimator, sample_time=ts, duration=ts)
    loop = RealisticLoop(spec)
    plant = spec.plant_model
    parts = LoopParts(plant_chain_model(plant, SensorSuite(plant, ts, loop.ts_servo)), loop.estimator, loop.servo,
                      law.linear_gain(), ts, loop.ts_servo)
    pred = predict_parts(parts, plant, n)
    assert eigen_agreement(pred, python_control_poles(parts)) < 1e-6
