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

from fsms_design.config import Rig, load_rig
from fsms_design.model import FsmsModel
from fsms_design.mpc import MpcDescription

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
    keep = 1.0 - d.torque_margin

    def spare(rate: float) -> float:
        """Torque left for acceleration at a joint rate [N m] (voltage-limited current)."""
        current = (mot.voltage_limit - mot.back_emf_constant * mot.gear_ratio * rate) / mot.resistance
        return keep * k_drive * current - link.viscous_friction * rate - link.coulomb_friction

    rate = d.rate_limit_value
    assert rate < 0.05 * mot.voltage_limit / (mot.back_emf_constant * mot.gear_ratio)  # friction dominates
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
    a, b = d.scaled_model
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
    lam = np.log(np.linalg.eigvals(a - b @ k).astype(complex)) / d.sample_time
    omega1, zeta1 = model.locked_modes[0][0], model.rig.beam.damping_ratios(2)[0]
    pole = lam[np.argmin(np.abs(lam - complex(-zeta1 * omega1, omega1)))]
    assert -pole.real / abs(pole) == pytest.approx(d.damping_target, abs=1e-6)
