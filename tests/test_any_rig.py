"""Regressions found by driving the public CLI and library with many valid, unusual rigs.

A seeded draw of 40 rigs (beam 0.3-3 m of aluminium, steel or CFRP, links of 0.05-5 kg,
motors of 0.3-10 ohm, 0.1-10 mH, gears 1-100, 5-48 V, sample times 0.5-32 ms) broke
defaults and thresholds that only held for the presets.  Each test below rebuilds one such
rig (values rounded from the draw) with ``Rig.with_values`` and checks the physics that
failed, with the tolerance it needs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from fsms_design.analysis import closed_loop_metrics, linear_first_mode
from fsms_design.audit import Finding, audit
from fsms_design.config import Rig, load_rig
from fsms_design.controller import ELECTRICAL_POLE_RATIO, ServoGains, design_servo, law_from_design
from fsms_design.design import tune
from fsms_design.estimator import kalman_estimator, kalman_model, process_variances
from fsms_design.linearize import linearize
from fsms_design.modal import modal_analysis
from fsms_design.model import FsmsModel
from fsms_design.modes import cantilever_tip_mass_frequencies
from fsms_design.mpc import MpcDescription
from fsms_design.plant import drive_voltage
from fsms_design.sensors import SensorSuite
from fsms_design.sim import SimulationSpec, simulate
from fsms_design.status import Status

#: A near direct drive (gear 1.3) with joint friction on a long, slow steel beam: at half
#: the electrical no-load rate V/(K_e n_m) = 640 rad/s the friction B_r * rate exceeds the
#: whole torque, so the old default rate limit left a negative acceleration limit.
DIRECT_DRIVE: dict[str, dict] = {
    "beam": {"length": 2.05, "youngs_modulus": 2.17e11, "width": 0.056, "thickness": 0.00134,
             "mass_per_length": 0.665, "damping_ratio": 0.044, "density": 7850.0},
    "link": {"mass": 0.18, "length": 0.40, "inertia": 0.0, "viscous_friction": 0.0147, "hub_mass": 0.0},
    "motor": {"resistance": 1.54, "inductance": 0.0096, "torque_constant": 0.0317, "back_emf_constant": 0.0317,
              "rotor_inertia": 1.24e-5, "gear_ratio": 1.31, "voltage_limit": 26.6},
    "control": {"sample_time": 0.00386},
}

#: A strong geared motor (a_max ~ 2e4 rad/s^2) on a slow 2.6 m beam (1.3 rad/s): the effort
#: weight relative to (u/a_max)^2 is ~1e10, beyond the old scan (1e-6..1e10), and the
#: discrete Riccati equation with R ~ 1e10 against Q ~ 1 failed its Schur reordering.
STRONG_MOTOR_SLOW_BEAM: dict[str, dict] = {
    "beam": {"length": 2.57, "youngs_modulus": 7.02e10, "width": 0.0196, "thickness": 0.00503,
             "mass_per_length": 0.262, "damping_ratio": [0.0315, 0.0013, 0.0328], "density": 2700.0},
    "link": {"mass": 0.60, "length": 0.13, "inertia": 7.0e-4, "viscous_friction": 0.086, "hub_mass": 0.86},
    "motor": {"resistance": 1.56, "inductance": 0.0040, "torque_constant": 0.437, "back_emf_constant": 0.437,
              "rotor_inertia": 3.8e-6, "gear_ratio": 18.0, "voltage_limit": 44.7},
    "control": {"sample_time": 0.0065},
}

#: Like the one above, slower still (0.5 rad/s) with a heavier tip: the damping target 0.1
#: needs r ~ 1e11.
STRONG_MOTOR_SLOWER_BEAM: dict[str, dict] = {
    "beam": {"length": 2.76, "youngs_modulus": 1.10e11, "width": 0.0191, "thickness": 0.00308,
             "mass_per_length": 0.0904, "damping_ratio": [0.0332, 0.0402], "density": 1600.0},
    "link": {"mass": 1.52, "length": 0.135, "inertia": 0.00237, "viscous_friction": 0.0985, "hub_mass": 1.41,
             "coulomb_friction": 0.0446},
    "motor": {"resistance": 0.424, "inductance": 0.00409, "torque_constant": 0.35, "back_emf_constant": 0.35,
              "rotor_inertia": 2.29e-5, "gear_ratio": 20.07, "voltage_limit": 17.48},
    "control": {"sample_time": 0.00135},
}


def rig_of(values: dict[str, dict]) -> Rig:
    """A non-preset rig: ``unitau`` with these values replaced (validated like a file)."""
    return load_rig().with_values(**values)


def mpc_of(model: FsmsModel, **kw: float) -> MpcDescription:
    """The MPC description ``simulate --controller mpc`` builds (Ts rounded up to the loop's)."""
    ts = model.rig.control.sample_time
    return MpcDescription.from_rig(model, sample_time=ts * max(1, math.ceil(model.rig.mpc.sample_time / ts - 1e-9)),
                                   **kw)


# --------------------------------------------------------------------------- MPC defaults
def test_default_rate_limit_leaves_torque_on_a_direct_drive_with_friction() -> None:
    """Half the usable rate: there the torque less the reserve exceeds the friction by half its rest value."""
    rig = rig_of(DIRECT_DRIVE)
    model = FsmsModel(rig, 1)
    d = mpc_of(model)
    mot, link = rig.motor, rig.link
    k_drive = mot.gear_ratio * mot.torque_constant
    keep = 1.0 - d.settings.torque_margin

    v_max = drive_voltage(rig)  # 24 V: the amplifier's reach, below the 26.6 V supply

    def spare(rate: float) -> float:
        """Torque left for acceleration at a joint rate [N m] (voltage-limited current)."""
        current = (v_max - mot.back_emf_constant * mot.gear_ratio * rate) / mot.resistance
        return keep * k_drive * current - link.viscous_friction * rate - link.coulomb_friction

    rate = d.rate_limit_value
    assert rate < 0.05 * v_max / (mot.back_emf_constant * mot.gear_ratio)  # friction dominates
    # spare() is linear in the rate: zero at twice the limit, half its rest value at the limit
    # (1e-12: a few roundings of terms of the size of the stall torque).
    assert spare(2.0 * rate) == pytest.approx(0.0, abs=1e-12 * spare(0.0))
    assert spare(rate) == pytest.approx(0.5 * spare(0.0), rel=1e-12)
    assert d.accel_limit_value == pytest.approx(spare(rate) / model.M_rr, rel=1e-12)


@pytest.mark.parametrize("values", [STRONG_MOTOR_SLOW_BEAM, STRONG_MOTOR_SLOWER_BEAM],
                         ids=["slow-beam", "slower-beam"])
def test_mpc_weights_on_a_strong_motor_and_a_slow_beam(values: dict[str, dict]) -> None:
    """The effort weight reaches the damping target far beyond 1e10; the terminal cost solves the DARE."""
    model = FsmsModel(rig_of(values), 2)
    d = mpc_of(model)
    assert d.effort_weight_value > 1e9  # the old scan stopped at 1e10 and missed the second rig
    a, b = d.scaled_model.A, d.scaled_model.B
    q, r = d.stage_weights
    p = d.terminal_weight
    g = b.T @ p @ a
    res = a.T @ p @ a - p - g.T @ np.linalg.solve(r + b.T @ p @ b, g) + q
    # A backward-stable DARE solve leaves a residual of a few eps times |P| (cond ~1e3 here).
    assert np.abs(res).max() < 1e-9 * np.abs(p).max()
    assert np.all(np.linalg.eigvalsh(p) > 0)
    # The LQR of these weights damps the first mode at the target; the bisection runs 50
    # halvings of a decade of r, so the damping is on target to far better than 1e-6.
    k = d.lqr_gain
    lam = np.log(np.linalg.eigvals(a - b @ k).astype(complex)) / d.settings.sample_time
    omega1, zeta1 = model.locked_modes[0][0], model.rig.beam.damping_ratios(2)[0]
    pole = lam[np.argmin(np.abs(lam - complex(-zeta1 * omega1, omega1)))]
    assert -pole.real / abs(pole) == pytest.approx(d.settings.damping_target, abs=1e-6)


def test_mpc_motor_limits_use_the_voltage_the_amplifier_reaches() -> None:
    """A 48 V supply behind unitau's 2.4 V/V amplifier and +-10 V converter drives the motor with 24 V only.

    The MPC derived its rate and acceleration limits (and its soft voltage limit) from the
    48 V supply and planned moves the realistic loop's amplifier cannot make.
    """
    base = load_rig()
    assert base.motor.amplifier_gain * base.sensors.dac_range == 24.0 == base.motor.voltage_limit
    d48 = MpcDescription.from_rig(FsmsModel(base.with_values(motor={"voltage_limit": 48.0}), 1))
    d24 = MpcDescription.from_rig(FsmsModel(base, 1))
    # the same motor seen through the same 24 V: identical limits (to round-off)
    assert d48.rate_limit_value == pytest.approx(d24.rate_limit_value, rel=1e-12)
    assert d48.accel_limit_value == pytest.approx(d24.accel_limit_value, rel=1e-12)
    x = np.zeros(4)
    x[2] = 0.5 * d24.rate_limit_value
    y48 = np.asarray(d48.soft_function(x, 10.0)).ravel()
    y24 = np.asarray(d24.soft_function(x, 10.0)).ravel()
    np.testing.assert_allclose(y48, y24, rtol=1e-12)


# --------------------------------------------------------------------------- servo
#: A slow armature (L_a/R_a = 19 ms) on a light link, sampled at 0.84 ms: the servo designed
#: with the electrical pole neglected put its pair at zeta = 0.04 (continuous) and was
#: unstable sampled (the joint limit-cycled at the supply voltage; with MPC it spun 19 rad).
SLOW_ARMATURE: dict[str, dict] = {
    "beam": {"length": 0.775, "youngs_modulus": 2.19e11, "width": 0.0417, "thickness": 0.00108,
             "mass_per_length": 0.401, "damping_ratio": [0.0183, 0.0467], "density": 7850.0},
    "link": {"mass": 0.284, "length": 0.0908, "inertia": 0.0, "viscous_friction": 0.0611, "hub_mass": 0.0,
             "coulomb_friction": 0.0071},
    "motor": {"resistance": 0.342, "inductance": 0.00648, "torque_constant": 0.0168, "back_emf_constant": 0.0168,
              "rotor_inertia": 3.53e-5, "gear_ratio": 11.7, "voltage_limit": 19.46},
    "control": {"sample_time": 0.00084},
}

#: A motor whose own back-emf damping exceeds what the servo poles need (K_d would be < 0):
#: flooring K_d at 0 and keeping K_p, K_i of the placement left a 0.5 rad/s, zeta = 0.1 pair.
STRONG_BACK_EMF: dict[str, dict] = {
    "beam": {"length": 1.01, "youngs_modulus": 6.46e10, "width": 0.054, "thickness": 0.00862,
             "mass_per_length": 1.16, "damping_ratio": 0.045, "density": 2700.0},
    "link": {"mass": 0.555, "length": 0.0744, "inertia": 0.0, "viscous_friction": 0.0821, "hub_mass": 0.0,
             "coulomb_friction": 0.098},
    "motor": {"resistance": 0.981, "inductance": 3.87e-4, "torque_constant": 0.217, "back_emf_constant": 0.217,
              "rotor_inertia": 1.94e-6, "gear_ratio": 6.26, "voltage_limit": 6.34},
    "control": {"sample_time": 0.0209},
}


def rigid_servo_matrix(model: FsmsModel, g: ServoGains) -> np.ndarray:
    """Rigid joint, armature and PID ``V = −K_p q + z − K_d ω``, ``z' = −K_i q``: state ``[q, ω, i, z]``."""
    rig = model.rig
    m, b_r, m_rr = rig.motor, rig.link.viscous_friction, model.M_rr
    k, ke = m.gear_ratio * m.torque_constant, m.back_emf_constant * m.gear_ratio
    return np.array([[0.0, 1.0, 0.0, 0.0],
                     [0.0, -b_r / m_rr, k / m_rr, 0.0],
                     [-g.kp / m.inductance, -(g.kd + ke) / m.inductance, -m.resistance / m.inductance,
                      1.0 / m.inductance],
                     [-g.ki, 0.0, 0.0, 0.0]])


def sampled_servo_eigenvalues(model: FsmsModel, g: ServoGains, ts: float) -> np.ndarray:
    """Continuous-equivalent poles ``log(z)/Ts`` of the sampled servo of the realistic loop.

    The rigid joint and armature held over ``Ts`` (exact ZOH), the tachometer's first-order
    filter, and the PID read at the start of each sample with its forward-Euler integrator,
    as :func:`fsms_design.controller.servo_step` and the realistic loop apply them.
    """
    rig = model.rig
    m = rig.motor
    a = rigid_servo_matrix(model, ServoGains(g.bandwidth, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, g.j_v, g.b_v))[:3, :3]
    wt = 2.0 * np.pi * rig.sensors.tach_bandwidth
    a4 = np.zeros((4, 4))
    a4[:3, :3] = a
    a4[3, 1], a4[3, 3] = wt, -wt
    aug = np.zeros((5, 5))
    aug[:4, :4] = a4
    aug[2, 4] = 1.0 / m.inductance
    e = sla.expm(aug * ts)
    phi, gam = e[:4, :4], e[:4, 4]
    row = np.array([-g.kp, 0.0, 0.0, -g.kd])  # V = -K_p q + z - K_d (filtered rate)
    acl = np.zeros((5, 5))
    acl[:4, :4] = phi + np.outer(gam, row)
    acl[:4, 4] = gam
    acl[4, 0], acl[4, 4] = -ts * g.ki, 1.0
    return np.log(np.linalg.eigvals(acl).astype(complex)) / ts


def test_servo_places_four_poles_with_the_armature() -> None:
    """Direct drive, L_a/R_a = 6 ms: the armature's pole is placed too, >= 2 omega_s (bandwidth capped).

    With the armature neglected the sampled servo had a zeta = 0.09 pair and limit-cycled at
    the supply voltage with two modes.
    """
    model = FsmsModel(rig_of(DIRECT_DRIVE), 1)
    ts = model.rig.control.sample_time
    g = design_servo(model, ts)
    m = model.rig.motor
    w, wi = g.bandwidth, min(model.rig.servo.integral_rate, g.bandwidth)
    p_e = m.resistance / m.inductance + model.rig.link.viscous_friction / model.M_rr - 2 * w - wi
    assert g.kd > 0.0 and w < model.rig.servo.max_bandwidth_sampling / ts
    assert p_e == pytest.approx(ELECTRICAL_POLE_RATIO * w, rel=1e-12)
    eig = np.sort_complex(np.linalg.eigvals(rigid_servo_matrix(model, g)))
    # A double real pole is defective: numerically it splits by ~sqrt(eps) relative.
    np.testing.assert_allclose(eig, np.sort_complex(np.array([-p_e, -w, -w, -wi], complex)), rtol=1e-6)
    s = sampled_servo_eigenvalues(model, g, ts)
    assert (-s.real / np.abs(s)).min() > 0.5


@pytest.mark.parametrize("values", [SLOW_ARMATURE, STRONG_BACK_EMF], ids=["slow-armature", "strong-back-emf"])
def test_servo_without_derivative_places_the_remaining_poles(values: dict[str, dict]) -> None:
    """K_d = 0 where the motor damps enough: -omega_s and -omega_i exact, the motor's pair faster still."""
    model = FsmsModel(rig_of(values), 1)
    ts = model.rig.control.sample_time
    g = design_servo(model, ts)
    w, wi = g.bandwidth, min(model.rig.servo.integral_rate, g.bandwidth)
    assert g.kd == 0.0 and wi < w
    eig = np.linalg.eigvals(rigid_servo_matrix(model, g))
    near = [int(np.argmin(np.abs(eig - target))) for target in (-w, -wi)]
    for i, target in zip(near, (-w, -wi), strict=True):
        assert abs(eig[i] - target) < 1e-9 * np.max(np.abs(eig))  # simple poles: to round-off
    rest = np.delete(eig, near)
    # their sum is -(p_e + omega_s) with p_e >= 2 omega_s: each real part <= -1.5 omega_s
    assert np.all(rest.real <= -1.5 * w * (1 - 1e-9))
    s = sampled_servo_eigenvalues(model, g, ts)
    assert np.max(s.real) < 0.0 and (-s.real / np.abs(s)).min() > 0.5


def test_servo_tends_to_the_rigid_design_as_the_armature_inductance_vanishes() -> None:
    """L_a -> 0: K_p, K_i, K_d of J_v (s + omega_s)^2 (s + omega_i), the design the armature pole refines."""
    rig = load_rig()
    g = design_servo(FsmsModel(rig.with_values(motor={"inductance": 1e-9}), 1), rig.control.sample_time)
    w, wi, j_v, b_v = g.bandwidth, rig.servo.integral_rate, g.j_v, g.b_v
    # The relative corrections are O((2 omega_s + omega_i) L_a / R_a) = 1e-7 here.
    assert g.kp == pytest.approx(j_v * (w**2 + 2 * w * wi), rel=1e-6)
    assert g.ki == pytest.approx(j_v * w**2 * wi, rel=1e-6)
    assert g.kd == pytest.approx(j_v * (2 * w + wi) - b_v, rel=1e-6)


@pytest.mark.parametrize(("values", "method", "duration"), [(SLOW_ARMATURE, "lqr", 6.0), (DIRECT_DRIVE, "imsc", 40.0)],
                         ids=["slow-armature", "direct-drive"])
def test_realistic_loop_realises_the_design_with_these_motors(values: dict[str, dict], method: str,
                                                              duration: float) -> None:
    """End to end, two modes: the sampled loop with motor, servo, sensors and Kalman filter damps the pluck.

    Before the servo placed the armature's pole, both runs ended with the servo limit-cycling at
    the supply voltage: slow armature, the joint spun 60 rad and the decay fit gave zeta = -0.04;
    direct drive, zeta = -0.08 (the joint oscillating at 1 rad/s with 24 V bang-bang).
    """
    model = FsmsModel(rig_of(values), 2)
    design = tune(model, method, 0.05)
    # The motor and servo against the design on the design's own beam (P = n): spillover is not the subject.
    r = simulate(SimulationSpec(model, law_from_design(design), duration=duration, plant_modes=model.n))
    m = closed_loop_metrics(r, design_damping=linear_first_mode(model, design.K)[0])  # the first mode's
    assert r.status is Status.OK and r.saturation["voltage"] == 0
    # The realistic loop realises the linear design to a few % (measured -2.4 % and -0.1 %): the
    # servo's lag and the estimator; 10 % allowed.
    assert abs(m["damping_difference_rel"]) < 0.1
    assert m["peak_joint_rad"] < 0.5


#: A light joint (M_rr = 1.2e-3 kg m^2) with a strong Coulomb friction (0.097 N m, 1.6 V of
#: armature voltage) on a slow 1.2 m beam: without a friction feed-forward the PID built the
#: 1.6 V from a ~0.1 rad tracking error at every reversal and the 0.05 design realised 0.029.
COULOMB_JOINT: dict[str, dict] = {
    "beam": {"length": 1.196, "youngs_modulus": 7.21e10, "width": 0.0421, "thickness": 0.00204,
             "mass_per_length": 0.241, "damping_ratio": 0.029},
    "link": {"mass": 0.302, "length": 0.1055, "inertia": 1.46e-4, "viscous_friction": 0.042, "hub_mass": 0.0197,
             "coulomb_friction": 0.0967},
    "motor": {"resistance": 1.025, "inductance": 0.0096, "torque_constant": 0.0309, "back_emf_constant": 0.0309,
              "rotor_inertia": 3.95e-5, "gear_ratio": 2.033, "voltage_limit": 24.0},
    "control": {"sample_time": 0.0104},
}


def test_servo_feeds_the_coulomb_friction_forward() -> None:
    """k_c = R_a tau_c/(n_m K_t); in the realistic loop the 0.05 design then holds after a 20 mm pluck."""
    rig = rig_of(COULOMB_JOINT)
    model = FsmsModel(rig, 1)
    g = design_servo(model, rig.control.sample_time)
    m = rig.motor
    assert g.kc == pytest.approx(m.resistance * rig.link.coulomb_friction / (m.gear_ratio * m.torque_constant),
                                 rel=1e-14)
    assert design_servo(FsmsModel(load_rig(), 1), 1e-3).kc == 0.0  # unitau has no Coulomb friction
    design = tune(model, "imsc", 0.05)
    r = simulate(SimulationSpec(model, law_from_design(design), duration=25.0, plant_modes=model.n))
    met = closed_loop_metrics(r, design_damping=0.05)
    assert r.status is Status.OK
    # measured +0.9 % (was -42 %); the friction makes the decay slightly non-exponential: 10 % allowed
    assert abs(met["damping_difference_rel"]) < 0.1


# --------------------------------------------------------------------------- modal
#: A heavy point-mass link (J_r = 0, 4.7 kg at 0.37 m) on a slender 2.6 m beam with strong
#: joint friction: with the joint free, B_r couples the first mode to the link so hard that
#: it is overdamped, and ``modal --joint free`` refused ("found 0 oscillatory modes").
OVERDAMPED_FREE: dict[str, dict] = {
    "beam": {"length": 2.60, "youngs_modulus": 6.80e10, "width": 0.01485, "thickness": 0.00394,
             "mass_per_length": 0.1753, "damping_ratio": [0.0325, 0.0182, 0.0039], "density": 2700.0},
    "link": {"mass": 4.674, "length": 0.7307, "inertia": 0.0, "viscous_friction": 0.0778, "hub_mass": 0.0,
             "coulomb_friction": 0.0354},
    "motor": {"resistance": 1.25, "inductance": 6.6e-4, "torque_constant": 0.0149, "back_emf_constant": 0.0149,
              "rotor_inertia": 2.49e-6, "gear_ratio": 1.64, "voltage_limit": 9.55},
    "control": {"sample_time": 0.0065},
}


@pytest.mark.parametrize("n", [1, 3])
def test_free_joint_modal_analysis_reports_an_overdamped_mode(n: int) -> None:
    """The first free-joint mode is overdamped: reported with zeta >= 1, its two real eigenvalues real roots."""
    model = FsmsModel(rig_of(OVERDAMPED_FREE), n)
    res = modal_analysis(model, "free", 0.0)
    assert res.n == n and res.damping_ratios[0] > 1.0 and np.all(res.damping_ratios[1:] < 1.0)
    eigs = np.linalg.eigvals(np.asarray(linearize(model, 0.0, "free").A))
    w, z = res.frequencies_rad_s[0], res.damping_ratios[0]
    pair = w * (-z + np.array([1.0, -1.0]) * np.sqrt(z * z - 1.0))  # the overdamped pair it stands for
    for lam in pair:  # both are eigenvalues of A (to the eigensolver's round-off)
        assert np.min(np.abs(eigs - lam)) < 1e-9 * np.max(np.abs(eigs))
    # the joint pair: the rigid-body zero (q_r is cyclic) and the friction pole, both real
    assert np.all(res.rigid_eigenvalues.imag == 0) and np.min(np.abs(res.rigid_eigenvalues)) < 1e-9
    # the friction does it: without it the same mode is an oscillatory pair (the beam's B_f, sized for the
    # locked tip mass, still damps the lighter free-joint beam more: zeta = 0.21 measured)
    smooth = modal_analysis(FsmsModel(model.rig.with_values(link={"viscous_friction": 0.0}), n), "free", 0.0)
    assert smooth.damping_ratios[0] < 0.5
    np.testing.assert_allclose(smooth.undamped_rad_s, res.undamped_rad_s, rtol=1e-12)  # B_r is not a stiffness


# --------------------------------------------------------------------------- audit
#: A near direct drive (gear 1.1, 0.24 N m stall at 10 V) on a 41 rad/s beam with a 0.38 kg
#: link: after the default 20 mm pluck the beam's reaction is ~13 times what the motor can
#: give, so every law lost the joint (3.5 rad, past the potentiometer) with no audit warning.
WEAK_DIRECT_DRIVE: dict[str, dict] = {
    "beam": {"length": 0.549, "youngs_modulus": 7.15e10, "width": 0.0351, "thickness": 0.00603,
             "mass_per_length": 0.568, "damping_ratio": [0.0278, 0.0399]},
    "link": {"mass": 0.378, "length": 0.510, "inertia": 0.0107, "viscous_friction": 0.0015, "hub_mass": 0.0},
    "motor": {"resistance": 1.91, "inductance": 7.6e-4, "torque_constant": 0.0395, "back_emf_constant": 0.0395,
              "rotor_inertia": 1.0e-5, "gear_ratio": 1.12, "voltage_limit": 10.34},
    "control": {"sample_time": 0.00517},
}


def findings_of(rig: Rig, key: str) -> list[Finding]:
    return [f for f in audit(rig) if f.key == key]


def test_audit_flags_a_supply_the_amplifier_cannot_reach() -> None:
    """48 V behind a 2.4 V/V amplifier and a +-10 V converter: 24 V reach the motor, and the audit says so."""
    rig = load_rig().with_values(motor={"voltage_limit": 48.0})
    (f,) = findings_of(rig, "motor.amplifier_gain")
    assert f.level == "warning" and f.values["amplifier_reach_v"] == pytest.approx(24.0, rel=1e-15)
    assert f.values["matching_gain_v_per_v"] == pytest.approx(4.8, rel=1e-15)
    assert not findings_of(rig.with_values(motor={"amplifier_gain": 4.8}), "motor.amplifier_gain")
    # the motor figures use the 24 V: the stall torque is n_m K_t 24 V / R_a
    (motor,) = [f for f in findings_of(rig, "motor") if "peak_joint_accel_rad_s2" in f.values]
    m = rig.motor
    assert motor.values["peak_joint_torque_n_m"] == pytest.approx(m.gear_ratio * m.torque_constant * 24.0
                                                                  / m.resistance, rel=1e-14)


def test_audit_warns_when_the_motor_cannot_hold_the_joint() -> None:
    """The pluck's reaction m_r L_r/2 w_1^2 d against the stall torque; the servo's bandwidth against w_1."""
    rig = rig_of(WEAK_DIRECT_DRIVE)
    (hold,) = [f for f in findings_of(rig, "motor") if "reaction_torque_n_m" in f.values]
    w1 = cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, 1)[0]
    link, m = rig.link, rig.motor
    reaction = link.mass * link.length / 2 * w1**2 * rig.disturbance.pluck_deflection
    stall = m.gear_ratio * m.torque_constant * m.voltage_limit / m.resistance
    assert hold.level == "warning"
    assert hold.values["reaction_torque_n_m"] == pytest.approx(reaction, rel=1e-12)
    assert hold.values["peak_joint_torque_n_m"] == pytest.approx(stall, rel=1e-12) and reaction > 10 * stall
    servo = findings_of(rig, "servo.bandwidth")
    ratio = next(f for f in servo if "ratio" in f.values)
    assert ratio.level == "warning" and ratio.values["ratio"] < 2.0  # 58 rad/s (0.3/Ts) on a 41 rad/s beam
    # the same motor through a 100:1 gear gives 89 times the stall torque (21 N m): it holds the joint
    geared = rig.with_values(motor={"gear_ratio": 100.0})
    assert not [f for f in findings_of(geared, "motor") if "reaction_torque_n_m" in f.values]


def test_audit_warns_of_quantisation_dither_on_a_heavy_joint() -> None:
    """K_p of a 100 rad/s servo on a heavy joint times the 1.5 mrad potentiometer step, against the drive."""
    rig = load_rig().with_values(link={"mass": 3.7, "length": 0.51, "inertia": 0.08})
    (f,) = [f for f in findings_of(rig, "servo.bandwidth") if "dither_v" in f.values]
    step = 20.0 / 4096 / rig.sensors.pot_gain
    g = design_servo(FsmsModel(rig, 1), rig.control.sample_time)
    assert f.level == "warning" and f.values["pot_step_rad"] == pytest.approx(step, rel=1e-14)
    assert f.values["dither_v"] == pytest.approx(g.kp * step, rel=1e-14) and f.values["dither_v"] > 2.4
    assert not [f for f in findings_of(load_rig(), "servo.bandwidth") if "dither_v" in f.values]  # 0.46 V


# --------------------------------------------------------------------------- estimator
#: Perfect sensors: no analog noise and 24-bit converters (both valid values).  The Kalman
#: filter's Riccati equation, solved with the raw measurement covariances (1e-21..1e-13),
#: returned a "stabilising" solution whose filter had spectral radius 980, and simulate refused.
QUIET_SENSORS: dict[str, dict] = {
    "sensors": {"adc_bits": 24, "dac_bits": 24, "pot_noise": 0.0, "tach_noise": 0.0, "strain_noise": 0.0,
                "accel_noise": 0.0},
}


def test_kalman_filter_with_quiet_sensors() -> None:
    """The steady-state Kalman filter exists and is stable; its P solves the (whitened) filter DARE."""
    model = FsmsModel(load_rig().with_values(**QUIET_SENSORS), 1)
    sensors = SensorSuite(model)
    ts = model.rig.control.sample_time
    est = kalman_estimator(model, sensors, ts)
    assert est.spectral_radius < 1.0
    km = kalman_model(model, sensors)
    aug = np.zeros((km.A.shape[0] + 4, km.A.shape[0] + 4))
    nx = km.A.shape[0]
    aug[:nx, :nx] = km.A
    aug[:nx, nx:] = np.column_stack([km.input_column("ddq_r"), km.B])
    e = sla.expm(aug * ts)
    phi, gam_w = e[:nx, :nx], e[:nx, nx + 1:]
    q = gam_w @ np.diag(process_variances(model)) @ gam_w.T
    c_w = km.C / np.sqrt(sensors.measurement_variance)[:, None]
    p = est.info["covariance"]
    pc = phi @ p @ c_w.T
    res = phi @ p @ phi.T - pc @ np.linalg.solve(np.eye(c_w.shape[0]) + c_w @ p @ c_w.T, pc.T) + q - p
    # a backward-stable DARE solve: residual of a few eps times the size of the terms
    assert np.abs(res).max() < 1e-9 * max(np.abs(p).max(), np.abs(q).max())
    design = tune(model, "imsc", 0.05)
    r = simulate(SimulationSpec(model, law_from_design(design), duration=5.0, plant_modes=model.n))
    m = closed_loop_metrics(r, design_damping=0.05)
    assert r.status is Status.OK and abs(m["damping_difference_rel"]) < 0.05  # near-ideal sensors: 5 %
