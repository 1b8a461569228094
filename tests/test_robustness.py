"""Robustness Monte Carlo: sampling, the servo-loop model against the simulator, the LMI guarantee, peaks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsms_design.controller import design_servo, law_from_design
from fsms_design.design import DesignOptions, tune
from fsms_design.model import FsmsModel
from fsms_design.plant import DisturbanceSpec
from fsms_design.robustness import (
    DEFAULT_SPREADS,
    check_spreads,
    evaluate,
    flexible_damping,
    ideal_servo_matrix,
    monte_carlo,
    peak_response,
    perturbed_rig,
    servo_loop_matrix,
)
from fsms_design.sim import SimulationSpec, servo_rate, simulate

from .conftest import make_rig


def _servo(model: FsmsModel):
    return design_servo(model, servo_rate(model, model.rig.control.sample_time)[0])


def test_perturbed_rig_scales_values_and_couples_the_back_emf() -> None:
    rig = make_rig("heavy")  # per-mode damping ratios (a list), hub mass
    keys = ("link.mass", "beam.damping_ratio", "motor.torque_constant")
    new = perturbed_rig(rig, keys, (1.2, 0.5, 0.9))
    assert new.link.mass == pytest.approx(1.2 * rig.link.mass, rel=1e-15)
    np.testing.assert_allclose(new.beam.damping_ratio, 0.5 * np.asarray(rig.beam.damping_ratio), rtol=1e-15)
    assert new.motor.torque_constant == pytest.approx(0.9 * rig.motor.torque_constant, rel=1e-15)
    assert new.motor.back_emf_constant == pytest.approx(0.9 * rig.motor.back_emf_constant, rel=1e-15)
    assert new.beam.length == rig.beam.length
    with pytest.raises(Exception, match="spread"):
        check_spreads(rig, {"link.colour": 0.1})
    with pytest.raises(Exception, match="half-width"):
        check_spreads(rig, {"link.mass": 1.5})


def test_zero_spread_reproduces_the_nominal_design_and_seeds_reproduce() -> None:
    rig = make_rig("stiff")
    model = FsmsModel(rig, 2)
    d = tune(model, "place", 0.05)
    res = monte_carlo(rig, 2, {"place": d.K}, 3, np.random.default_rng(1), spreads={"link.mass": 0.0})
    # pole placement is exact on the design model: the ideal-servo loop of the nominal rig realises 0.05
    # (eigenvalues of a 6x6 matrix: ~1e-12 relative)
    np.testing.assert_allclose(res.metrics["place"]["zeta_ideal"], d.achieved_min_damping, rtol=1e-9)
    assert np.all(res.metrics["place"]["stable_servo"] == 1.0)
    a = monte_carlo(rig, 1, {"k": tune(FsmsModel(rig, 1), "lqr", 0.05).K}, 4, np.random.default_rng(5))
    b = monte_carlo(rig, 1, {"k": tune(FsmsModel(rig, 1), "lqr", 0.05).K}, 4, np.random.default_rng(5))
    np.testing.assert_array_equal(a.factors, b.factors)
    np.testing.assert_array_equal(a.metrics["k"]["zeta_servo"], b.metrics["k"]["zeta_servo"])
    assert a.factors.shape == (4, len(DEFAULT_SPREADS)) and np.all(np.abs(a.factors - 1) <= 0.5)
    assert not a.factors.flags.writeable


def test_servo_loop_model_agrees_with_the_realistic_simulation() -> None:
    """The continuous servo-loop model and the sampled nonlinear simulator (1 ms, Kalman filter, noise) give
    the same first-mode damping: the 1 ms sample delay shifts the phase by ω₁Ts/2 ≈ 0.4°, noise and the
    fit add ~1 %, so 3 % relative."""
    rig = make_rig("unitau")
    model = FsmsModel(rig, 1)
    d = tune(model, "place", 0.05)
    z_model = evaluate(model, d.K, _servo(model))["zeta_servo"]
    assert z_model < 0.05  # the servo's tracking lag costs a little damping (measured 0.0489)
    run = simulate(SimulationSpec(model, law_from_design(d), disturbance=DisturbanceSpec("pluck", 0.02),
                                  duration=12.0))
    from fsms_design.analysis import closed_loop_metrics

    z_sim = closed_loop_metrics(run)["estimated_damping_ratio"]
    assert z_sim == pytest.approx(z_model, rel=0.03)


def test_a_stiff_servo_recovers_the_ideal_loop() -> None:
    """With a 3000 rad/s servo on a fast motor the joint follows the demand: servo-loop ζ -> ideal ζ.

    The residual tracking lag is ~ω₁/ω_s, so 1 % relative at ω_s = 3000 rad/s (ω₁ = 15 rad/s)."""
    rig = make_rig("unitau").with_values(control={"sample_time": 1e-4}, motor={"inductance": 1e-5},
                                         servo={"bandwidth": 3000.0, "max_bandwidth_sampling": 0.9})
    model = FsmsModel(rig, 2)
    d = tune(model, "lqr", 0.1)
    out = evaluate(model, d.K, _servo(model))
    assert out["zeta_servo"] == pytest.approx(out["zeta_ideal"], rel=0.01)
    assert out["zeta_ideal"] == pytest.approx(d.achieved_min_damping, rel=1e-9)


def test_servo_loop_matrix_is_the_rigid_pid_loop_without_a_beam_coupling() -> None:
    """With the coupling removed (m_r L_r/2 -> tiny link mass) and K = 0 the joint, current and PID poles are
    those the servo was designed for: J_v (s + ω_s)² (s + ω_i) with the electrical pole far away."""
    rig = make_rig("unitau").with_values(link={"mass": 1e-6, "inertia": 3.375e-3}, motor={"inductance": 1e-6})
    model = FsmsModel(rig, 1)
    sv = _servo(model)
    a = servo_loop_matrix(model, np.zeros(4), sv)
    eig = np.linalg.eigvals(a)
    # keep the three slowest non-zero non-beam poles (the reference states give two zeros, the beam is at
    # ω₁ with its own damping, the electrical pole is at -R/L = -2e6)
    beam = np.abs(np.abs(eig) - model.locked_modes[0][0]) < 1.0
    rest = np.sort_complex(eig[~beam & (np.abs(eig) > 1e-6) & (np.abs(eig) < 1e5)])
    expected = np.sort_complex(np.array([-sv.bandwidth, -sv.bandwidth, -min(3.0, sv.bandwidth)], complex))
    # a double pole is perturbed by sqrt of the neglected electrical lag (~sqrt(ω_s L/R) ~ 1e-2)
    np.testing.assert_allclose(np.sort(rest.real), np.sort(expected.real), rtol=2e-2)


def test_lmi_keeps_its_target_over_its_payload_set() -> None:
    """The LMI design is robust over payload ±10 % (its default mass tolerance): every sampled payload
    inside that set keeps ζ >= target in the ideal-servo loop (the design checks a grid with a margin of
    1e-3 on ζ); IMSC/place, designed for the nominal rig only, do not."""
    rig = make_rig("heavy")
    model = FsmsModel(rig, 1)
    zeta = 0.05
    lmi = tune(model, "lmi", zeta, options=DesignOptions(mass_tolerance=0.1))
    place = tune(model, "place", zeta)
    res = monte_carlo(rig, 1, {"lmi": lmi.K, "place": place.K}, 30, np.random.default_rng(3),
                      spreads={"link.mass": 0.1})
    assert np.min(res.metrics["lmi"]["zeta_ideal"]) >= zeta * (1 - 1e-6)
    assert np.min(res.metrics["place"]["zeta_ideal"]) < zeta  # heavier payloads lose damping


def test_peak_response_of_a_damped_oscillator() -> None:
    """x'' + 2ζω x' + ω² x = 0 from x = 1 at rest: max |x'| = ω exp(−ζω t*), tan(ω_d t*) = sqrt(1−ζ²)/ζ.
    Sampled at 40 points per period: within 1 − cos(π/40) = 0.3 %."""
    w, z = 7.0, 0.08
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    wd = w * math.sqrt(1 - z * z)
    t_star = math.atan2(math.sqrt(1 - z * z), z) / wd
    exact = w * math.exp(-z * w * t_star)
    got = peak_response(a, np.array([1.0, 0.0]), np.array([0.0, 1.0]), 5.0)
    assert got == pytest.approx(exact, rel=3.1e-3) and got <= exact * (1 + 1e-12)
    assert peak_response(-a, np.array([1.0, 0.0]), np.array([1.0, 0.0]), 1.0) == math.inf


def test_flexible_damping_picks_the_beam_modes() -> None:
    model = FsmsModel(make_rig("point_link"), 3)
    d = tune(model, "place", 0.07)
    z, w = flexible_damping(model, ideal_servo_matrix(model, d.K))
    np.testing.assert_allclose(z, d.damping_ratios, rtol=1e-9)
    np.testing.assert_allclose(w, d.frequencies_rad_s, rtol=1e-9)


def test_a_plant_rig_is_the_plant_the_loop_runs_and_the_prediction_sees() -> None:
    """``SimulationSpec.plant_rig``: a beam 21 % stiffer than the design's rings about 10 % faster
    (ω ∝ √EI).  The realistic loop (the servo holding the joint, the nominal estimator and servo) oscillates
    at the sampled-loop prediction's first-mode frequency of *that* plant — counted from the tip's zero
    crossings over 12 periods, one sample (1 ms) in 5 s: 0.1 %, so 0.5 % — and the nominal plant's run, made
    first in the same process, at the nominal one (the compiled loop is not reused across plants)."""
    from fsms_design.prediction import predict
    from fsms_design.robustness import LoopPredictor, loop_metrics

    rig = make_rig("unitau")
    model = FsmsModel(rig, 1)
    stiff = perturbed_rig(rig, ("beam.youngs_modulus",), (1.21,))
    freqs = {}
    for name, plant_rig in (("nominal", None), ("stiff", stiff)):
        spec = SimulationSpec(model, None, disturbance=DisturbanceSpec("pluck", 0.01), duration=5.0,
                              plant_rig=plant_rig)
        assert spec.plant_model.rig == (rig if plant_rig is None else stiff)
        run = simulate(spec)
        w = run.column("tip_deflection")
        w = w - np.mean(w[run.t > 1.0])
        up = np.flatnonzero((w[:-1] < 0) & (w[1:] >= 0))
        f_sim = 2 * math.pi * (up.size - 1) / (run.t[up[-1]] - run.t[up[0]])
        f_pred = predict(spec).modes[0].frequency_rad_s
        assert f_sim == pytest.approx(f_pred, rel=5e-3)
        freqs[name] = f_pred
    assert freqs["stiff"] / freqs["nominal"] == pytest.approx(1.1, rel=0.02)  # √1.21, the tip mass aside
    # the robustness predictor assembles the same loop (nominal estimator and servo, the sample's plant)
    zeta = LoopPredictor(model)(stiff, np.zeros(4))
    k_zero = SimulationSpec(model, None, plant_rig=stiff, duration=0.01)
    assert loop_metrics(zeta)["zeta_loop"] == pytest.approx(predict(k_zero).least_damped_zeta, rel=1e-9)
