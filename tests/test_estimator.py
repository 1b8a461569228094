"""Estimators: one signature, exact on noise-free data, Kalman gain from a verified Riccati solution."""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np
import pytest

from fsms_design.errors import InputError
from fsms_design.estimator import BUILDERS, ESTIMATORS, LinearEstimator, build_estimator, kalman_model
from fsms_design.model import state_names
from fsms_design.sensors import ANALOG_STATES, CHANNELS, SensorSuite

from .conftest import make_model

CASES = [("static", "unitau", 1), ("least-squares", "unitau", 1), ("least-squares", "heavy", 3),
         ("kalman", "unitau", 1), ("kalman", "stiff", 2), ("kalman", "heavy", 4)]


@pytest.mark.parametrize(("kind", "name", "n"), CASES)
def test_shared_signature_and_form(kind: str, name: str, n: int) -> None:
    """Every estimator is built the same way and has the shapes of the shared linear form."""
    model = make_model(name, n)
    sensors = SensorSuite(model)
    ts = model.rig.control.sample_time
    est = build_estimator(kind, model, sensors, ts)
    assert est == est and isinstance(est, LinearEstimator) and est.kind == kind
    assert BUILDERS[kind](model, sensors, ts, 0.0).F.shape == est.F.shape
    m = est.n_states
    assert est.G_y.shape == (m, 6) and est.G_u.shape == (m,) and est.H.shape == (2 * n + 2, m)
    assert est.J.shape == (2 * n + 2, 6) and est.G0.shape == (m, 6)
    assert est.spectral_radius < 1.0
    assert not est.F.flags.writeable
    # CasADi form equals the numpy form.
    rng = np.random.default_rng(3)
    s, y, u = rng.normal(size=m), rng.normal(size=6), 0.7
    ss, ys, us, fs = ca.SX.sym("s", m), ca.SX.sym("y", 6), ca.SX.sym("u"), ca.SX.sym("f")
    f = ca.Function("e", [ss, ys, us, fs], list(est.symbolic(ss, ys, us, fs)))
    s1, x1 = (np.asarray(v).ravel() for v in f(s, y, u, 0.0))
    np.testing.assert_allclose(s1, est.update(s, y, u), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(x1, est.estimate(est.update(s, y, u), y), rtol=1e-13, atol=1e-13)
    s0, _ = (np.asarray(v).ravel() for v in f(s, y, u, 1.0))
    np.testing.assert_allclose(s0, est.init(y), rtol=1e-13, atol=1e-13)


def test_refusals() -> None:
    for kind, n in (("static", 2), ("least-squares", 4)):
        model = make_model("unitau", n)
        with pytest.raises(InputError, match=kind):
            build_estimator(kind, model, SensorSuite(model), 1e-3)
    with pytest.raises(InputError):
        build_estimator("magic", make_model("unitau", 1), SensorSuite(make_model("unitau", 1)), 1e-3)
    assert set(ESTIMATORS) == set(BUILDERS)


def _channels(sensors: SensorSuite, x: np.ndarray) -> np.ndarray:
    """Noise-free engineering-unit channels of a static state (filters settled)."""
    n = sensors.model.n
    eps = sensors.strain_matrix @ x[1 : n + 1]
    return np.r_[x[0], x[n + 1], eps, 0.0]


@pytest.mark.parametrize(("kind", "name", "n"), [("static", "unitau", 1), ("least-squares", "unitau", 2),
                                                 ("least-squares", "heavy", 3)])
def test_static_and_least_squares_are_exact_and_differentiate(kind: str, name: str, n: int) -> None:
    """Noise-free strains give ``q_f`` exactly; a ramp ``q_f = v t`` gives ``dq_f -> v``."""
    model = make_model(name, n)
    sensors = SensorSuite(model)
    ts = 1e-3
    est = build_estimator(kind, model, sensors, ts)
    q = np.linspace(1e-3, -5e-4, n)
    v = np.linspace(-0.02, 0.03, n)
    s = None
    for k in range(400):
        x = np.r_[0.1, q + v * k * ts, 0.2, v]
        y = _channels(sensors, x)
        s = est.init(y) if s is None else est.update(s, y, 0.0)
        x_hat = est.estimate(s, y)
    np.testing.assert_allclose(x_hat[: n + 2], x[: n + 2], rtol=1e-10, atol=1e-12)
    # Backward-Euler derivative of a ramp: error v (tau/(tau+Ts))^k, negligible after 400 samples.
    np.testing.assert_allclose(x_hat[n + 2 :], v, rtol=1e-8)


@pytest.mark.parametrize(("name", "n", "ts"), [("unitau", 1, 1e-3), ("heavy", 3, 2e-3), ("unitau", 2, 0.032)])
def test_kalman_gain_solves_the_riccati_equation(name: str, n: int, ts: float) -> None:
    """The a-priori covariance satisfies the DARE and ``L = P C^T (C P C^T + R)^{-1}``."""
    model = make_model(name, n)
    sensors = SensorSuite(model)
    est = build_estimator("kalman", model, sensors, ts)
    m = kalman_model(model, sensors)
    sysd = ct.c2d(ct.ss(m.A, np.column_stack([m.input_column("ddq_r"), m.B]), m.C, 0), ts, method="zoh")
    phi, gw = sysd.A, sysd.B[:, 1:]
    est_cfg = model.rig.estimator
    variances = [est_cfg.accel_process_noise**2, est_cfg.force_process_noise**2, est_cfg.chain_process_noise**2]
    q = gw @ np.diag(variances) @ gw.T
    r = np.diag(sensors.measurement_variance)
    c = m.C
    p = est.info["covariance"]
    s = c @ p @ c.T + r
    resid = phi @ p @ phi.T - phi @ p @ c.T @ np.linalg.solve(s, c @ p @ phi.T) + q - p
    # Residual relative to |P|: the DARE is solved to ~1e-12; 1e-8 covers conditioning.
    assert np.max(np.abs(resid)) < 1e-8 * np.max(np.abs(p))
    np.testing.assert_allclose(est.G_y, p @ c.T @ np.linalg.inv(s), rtol=1e-8, atol=1e-10 * np.abs(est.G_y).max())
    np.testing.assert_allclose(est.F, (np.eye(phi.shape[0]) - est.G_y @ c) @ phi, atol=1e-10)
    assert est.spectral_radius < 1.0


@pytest.mark.parametrize(("name", "n"), [("unitau", 1), ("stiff", 3)])
def test_kalman_converges_on_noise_free_data(name: str, n: int) -> None:
    """On data of its own (python-control discretised) model with a known input the error vanishes."""
    model = make_model(name, n)
    sensors = SensorSuite(model)
    ts = model.rig.control.sample_time
    est = build_estimator("kalman", model, sensors, ts)
    m = kalman_model(model, sensors)
    sysd = ct.c2d(ct.ss(m.A, m.input_column("ddq_r")[:, None], m.C, 0), ts, method="zoh")
    rng = np.random.default_rng(7)
    xi = np.zeros(sysd.nstates)
    xi[1 : n + 1] = 2e-3 * rng.normal(size=n)  # a deflection the filter does not know
    u_prev = 0.0
    s = None
    errs = []
    for k in range(3000):
        y = m.C @ xi
        s = est.init(y) if s is None else est.update(s, y, u_prev)
        errs.append(np.max(np.abs(est.estimate(s, y) - xi[: 2 * n + 2])))
        u_prev = float(np.sin(0.01 * k))
        xi = sysd.A @ xi + sysd.B[:, 0] * u_prev
    # The error decays at least like the spectral radius (< 1) towards rounding.
    assert errs[-1] < 1e-6 * max(errs[0], 1e-6) + 1e-12


def test_kalman_model_is_a_labelled_linear_model() -> None:
    """The augmented model is a continuous ``LinearModel`` with named signals; a held static deflection
    settles the analog filters, and the channels then read the joint angle and the gauge strains."""
    n = 2
    model = make_model("unitau", n)
    sensors = SensorSuite(model)
    m = kalman_model(model, sensors)
    nx = 2 * n + 2
    assert m.kind == "sensed" and m.sample_time is None and m.ss.nstates == nx + len(ANALOG_STATES)
    assert m.states == (*state_names(n), *ANALOG_STATES) and m.outputs == CHANNELS
    assert m.inputs == ("ddq_r", "F_tip", "a_chain") and m.D.shape == (len(CHANNELS), 3) and not m.D.any()
    x = np.zeros(nx)
    x[0], x[1 : n + 1] = 0.1, [2e-3, -3e-4]
    z = -np.linalg.solve(m.A[nx:, nx:], m.A[nx:, :nx] @ x)  # the filters at rest under the held state
    y = m.C @ np.r_[x, z]
    assert y[0] == 0.1 and y[1] == 0.0  # pot reads q_r, the tach dq_r = 0
    # unit DC gain of the first-order strain filters: exact to the solve's round-off
    np.testing.assert_allclose(y[2:5], sensors.strain_matrix @ x[1 : n + 1], rtol=1e-12)
    assert abs(y[5]) < 1e-12 * abs(x[1])  # the accelerometer chain is high-passed: no static reading
