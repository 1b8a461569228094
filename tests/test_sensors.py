"""Sensors and converters of Section 4: gains, strain = (t/2) w'', the accelerometer high-pass, ADC/DAC."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fsms_design.linearize import linearize
from fsms_design.model import FsmsModel
from fsms_design.sensors import ANALOG_STATES, CHANNELS, Converter, SensorSuite

from .conftest import make_model, make_rig


@pytest.mark.parametrize(("bits", "span"), [(12, 10.0), (8, 2.5), (16, 5.0)])
def test_converter_quantisation_and_clipping(bits: int, span: float, rng: np.random.Generator) -> None:
    """Mid-tread rounding: error <= LSB/2 inside the range, codes clipped (and flagged) outside."""
    conv = Converter(bits, span)
    assert conv.lsb == pytest.approx(2 * span / 2**bits)
    lo, hi = conv.code_range
    assert (lo, hi) == (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    v = rng.uniform(-1.5 * span, 1.5 * span, 2000)
    q, clipped = conv.convert_numpy(v)
    inside = (v > (lo - 0.5) * conv.lsb) & (v < (hi + 0.5) * conv.lsb)
    assert np.all(np.abs(q[inside] - v[inside]) <= 0.5 * conv.lsb * (1 + 1e-12))
    assert np.all(clipped == ~inside)
    assert q.max() == pytest.approx(hi * conv.lsb) and q.min() == pytest.approx(lo * conv.lsb)
    assert np.allclose(q / conv.lsb, np.round(q / conv.lsb))
    x = ca.SX.sym("x", v.size)
    f = ca.Function("adc", [x], list(conv.convert(x)))
    q_ca, c_ca = (np.asarray(a).ravel() for a in f(v))
    np.testing.assert_array_equal(q_ca, q)
    np.testing.assert_array_equal(c_ca.astype(bool), clipped)


def test_gains_follow_the_hardware() -> None:
    """pot ``k_pot``; tach ``k_tach n_r`` (5:1 belt); half bridge ``GF V_exc ε/2 · G``; accel ``k_acc``."""
    rig = make_rig("unitau").with_values(sensors={"tach_belt_ratio": 4.0, "gauge_factor": 2.0,
                                                  "strain_amplifier_gain": 1000.0})
    s = SensorSuite(FsmsModel(rig, 1))
    sc = rig.sensors
    np.testing.assert_allclose(s.gains, [sc.pot_gain, sc.tach_gain * 4.0, 0.5 * 2.0 * sc.bridge_excitation * 1000.0,
                                         0.5 * 2.0 * sc.bridge_excitation * 1000.0,
                                         0.5 * 2.0 * sc.bridge_excitation * 1000.0, sc.accel_gain], rtol=1e-15)
    var = (s.noise_std**2 + s.adc.lsb**2 / 12) / s.gains**2
    np.testing.assert_allclose(s.measurement_variance, var, rtol=1e-15)


@pytest.mark.parametrize("name", ["unitau", "heavy", "stiff"])
@pytest.mark.parametrize("n", [1, 3])
def test_strain_is_half_thickness_times_curvature(name: str, n: int, rng: np.random.Generator) -> None:
    """Gauges at L/4, L/2, 3L/4 read ``(thickness/2) w''(x)``, as the model and the linearisation say."""
    model = make_model(name, n)
    s = SensorSuite(model)
    length = model.rig.beam.length
    np.testing.assert_allclose(s.gauge_positions, [0.25 * length, 0.5 * length, 0.75 * length])
    q_f = rng.normal(size=n) * 1e-3
    x = np.r_[0.0, q_f, 0.0, np.zeros(n)]
    by_model = np.array([model.strain(xp, x) for xp in s.gauge_positions]).ravel()
    np.testing.assert_allclose(s.strain_matrix @ q_f, by_model, rtol=1e-12)
    lm = linearize(model, 0.0, "locked")
    for k in range(3):
        row, _ = lm.output_row(f"strain_{k + 1}")
        np.testing.assert_allclose(row[:n], s.strain_matrix[k], rtol=1e-12)
    # Independent: curvature of Eq. 2 by hand, phi_i'' = (i pi/L)^2 (cos(i pi x/L) + (-1)^(i+1)).
    i = np.arange(1, n + 1)
    kk = i * math.pi / length
    hand = np.array([(kk**2 * (np.cos(kk * xg) + (-1.0) ** (i + 1))) for xg in s.gauge_positions])
    np.testing.assert_allclose(s.strain_matrix, 0.5 * model.rig.beam.thickness * hand, rtol=1e-12)


def test_accelerometer_chain_is_a_third_order_high_pass() -> None:
    """From tip deflection to the reading: ``s^3 / ((s+ω_c)(s+ω_i)^2)`` — no DC, unity far above the corners."""
    model = make_model("unitau", 1)
    s = SensorSuite(model)
    a_z, _, e_a = s.linear_model()
    c = np.zeros(s.n_analog)
    c[6] = 1.0
    wc, wi = s.rates["highpass"], s.rates["integrator"]
    for w in (0.05, 0.63, 15.3, 300.0):
        jw = 1j * w
        from_accel = c @ np.linalg.solve(jw * np.eye(s.n_analog) - a_z, e_a)  # z3 per unit tip acceleration
        from_deflection = from_accel * jw**2
        expected = jw**3 / ((jw + wc) * (jw + wi) ** 2)
        assert from_deflection == pytest.approx(expected, rel=1e-10)
    # No DC: a static deflection (zero acceleration) leaves the chain at rest; at 1e-4 rad/s the gain is
    # (1e-4)^3 / (ω_c ω_i^2) ~ 4e-12.
    jw = 1e-4j
    assert abs(c @ np.linalg.solve(jw * np.eye(s.n_analog) - a_z, e_a) * jw**2) < 1e-10
    # Above the corners the chain reads the deflection itself (|H| -> 1 at the first mode, phase lead small).
    jw = 1j * 15.3
    h = jw**3 / ((jw + wc) * (jw + wi) ** 2)
    assert abs(h) == pytest.approx(1.0, abs=5e-3) and abs(np.angle(h)) < 0.15  # 3 atan(0.63/15.3) = 0.12 rad


def test_analog_dynamics_match_linear_model(rng: np.random.Generator) -> None:
    """``λ ∘ z + N(dq_r, q_f, a, z)`` is the linear system ``A_z z + E_x x + e_a a``."""
    model = make_model("heavy", 2)
    s = SensorSuite(model)
    n = model.n
    a_z, e_x, e_a = s.linear_model()
    x = rng.normal(size=2 * n + 2)
    z = rng.normal(size=s.n_analog)
    a = float(rng.normal())
    xs, zs, as_ = ca.SX.sym("x", 2 * n + 2), ca.SX.sym("z", s.n_analog), ca.SX.sym("a")
    rhs = ca.DM(s.lam) * zs + s.analog_nonlinear(xs[n + 1], xs[1 : n + 1], as_, zs)
    got = np.asarray(ca.Function("r", [xs, zs, as_], [rhs])(x, z, a)).ravel()
    np.testing.assert_allclose(got, a_z @ z + e_x @ x + e_a * a, rtol=1e-12)


def test_voltages_and_rest_state() -> None:
    """Channel voltages of a known state, and the analog filters settled at a static deflection."""
    model = make_model("unitau", 2)
    s = SensorSuite(model)
    n = model.n
    x = np.r_[0.3, 1e-3, -2e-4, 0.7, 0.0, 0.0]
    z = s.analog_initial(x)
    assert z[0] == 0.7 and np.allclose(z[1:4], s.strain_matrix @ x[1 : n + 1]) and np.all(z[4:] == 0)
    xs, zs = ca.SX.sym("x", 2 * n + 2), ca.SX.sym("z", s.n_analog)
    v = np.asarray(ca.Function("v", [xs, zs], [s.voltages(xs, zs)])(x, z)).ravel()
    g = s.gains
    np.testing.assert_allclose(v, [g[0] * 0.3, g[1] * 0.7, *(g[2] * (s.strain_matrix @ x[1:3])), 0.0], rtol=1e-14)
    # Settled: with zero acceleration and constant rate the filters do not move.
    zdot = np.asarray(ca.Function("zd", [xs, zs], [ca.DM(s.lam) * zs + s.analog_nonlinear(
        xs[n + 1], xs[1 : n + 1], 0.0, zs)])(x, z)).ravel()
    np.testing.assert_allclose(zdot, 0.0, atol=1e-12)
    assert len(CHANNELS) == 6 and len(ANALOG_STATES) == s.n_analog == 7
