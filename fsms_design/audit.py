"""Parameter audit: the consistency checks a careful engineer makes before trusting a rig file.

Each finding is a warning (something is probably wrong or risky) or a note (a number
worth knowing, in plain words).  Nothing here changes the rig.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from .config import Rig
from .modes import cantilever_tip_mass_frequencies
from .plant import drive_voltage, truth_plant_modes

GRAVITY = 9.80665  # [m/s^2], standard gravity, only for the plain-words sag figure
#: Relative mismatch above which a derived quantity is flagged (well above rounding in
#: data sheets, well below the factor-10 errors this check exists to catch).
MISMATCH = 0.05
#: Samples per period of the first mode below which sampled control gets hard.
MIN_SAMPLES_PER_PERIOD = 10.0
#: Servo bandwidth over the first locked mode below which the servo-held joint is not nearly
#: locked (unitau: 6.5; at 2 the drawn rigs' realistic open loops had 2-3 times the configured
#: beam damping, at 1 up to 50 times).
MIN_SERVO_RATIO = 5.0
#: Share of the drive voltage by which the potentiometer's quantisation step, through K_p,
#: may dither the motor (unitau: 2 %).
MAX_DITHER = 0.1
#: Share of the peak joint torque the beam's reaction to the default pluck may take (the
#: servo needs the rest to hold the joint and to damp).
MAX_HOLD_SHARE = 0.5


@dataclass(frozen=True)
class Finding:
    """One audit finding.

    Attributes
    ----------
    level
        ``"warning"`` or ``"note"``.
    key
        The configuration key concerned (``section.key``) or a topic.
    message
        Plain-words explanation with numbers.
    values
        The numbers behind the message (SI units, named with a unit suffix).
    """

    level: Literal["warning", "note"]
    key: str
    message: str
    values: dict[str, Any] = field(default_factory=dict)


def audit(rig: Rig, modes: int | None = None) -> list[Finding]:
    """Run every check on ``rig`` for ``modes`` assumed modes (default ``rig.model.modes``).

    Returns
    -------
    list of Finding
        Warnings first, then notes.
    """
    n = modes or rig.model.modes
    out: list[Finding] = []
    out += _check_area_moment(rig)
    out += _check_mass_per_length(rig)
    out += _check_frequencies_and_sampling(rig, n)
    out += _check_static(rig)
    out += _check_drive(rig)
    out += _check_motor(rig)
    out += _check_servo(rig)
    out += _check_damping(rig, n)
    return sorted(out, key=lambda f: f.level != "warning")


def _check_area_moment(rig: Rig) -> list[Finding]:
    b = rig.beam
    section = b.width * b.thickness**3 / 12.0
    ratio = b.I / section
    vals = {"area_moment_m4": b.I, "section_area_moment_m4": section, "ratio": ratio}
    if abs(ratio - 1.0) > MISMATCH:
        other = b.thickness * b.width**3 / 12.0
        hint = ""
        if abs(b.I / other - 1.0) < MISMATCH:
            hint = " (it equals thickness*width^3/12: bending about the wrong axis?)"
        elif abs(round(ratio) - ratio) < MISMATCH * ratio and round(ratio) in (10, 100, 1000):
            hint = f" (a factor of {round(ratio)}: a misplaced decimal point?)"
        elif abs(round(1 / ratio) - 1 / ratio) < MISMATCH / ratio and round(1 / ratio) in (10, 100, 1000):
            hint = f" (a factor of 1/{round(1 / ratio)}: a misplaced decimal point?)"
        return [Finding("warning", "beam.area_moment",
                        f"area_moment = {b.I:.4g} m^4 is {ratio:.3g} times width*thickness^3/12 = "
                        f"{section:.4g} m^4 of the listed {b.width * 1e3:.4g} mm x {b.thickness * 1e3:.4g} mm "
                        f"section{hint}", vals)]
    return [Finding("note", "beam.area_moment",
                    f"area_moment = {b.I:.4g} m^4 agrees with width*thickness^3/12 ({ratio:.4f})", vals)]


def _check_mass_per_length(rig: Rig) -> list[Finding]:
    b = rig.beam
    solid = b.density * b.width * b.thickness
    ratio = b.mass_per_length / solid
    vals = {"mass_per_length_kg_m": b.mass_per_length, "density_x_area_kg_m": solid, "ratio": ratio}
    msg = (f"mass_per_length = {b.mass_per_length:.4g} kg/m is {100 * (ratio - 1):+.1f} % against "
           f"density*width*thickness = {b.density:.4g}*{b.width:.4g}*{b.thickness:.4g} = {solid:.4g} kg/m")
    level = "warning" if abs(ratio - 1.0) > MISMATCH else "note"
    if level == "warning":
        msg += " (plausible for holes, an alloy or a rounded section; check the data)"
    return [Finding(level, "beam.mass_per_length", msg, vals)]


def _first_modes(rig: Rig, count: int) -> np.ndarray:
    return cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, count)


def _check_frequencies_and_sampling(rig: Rig, n: int) -> list[Finding]:
    ts = rig.control.sample_time
    nyquist = np.pi / ts
    count = max(n + 1, 4)
    w = _first_modes(rig, count)
    while w[-1] < nyquist and count < 40:
        count *= 2
        w = _first_modes(rig, count)
    below = int(np.sum(w < nyquist))
    out = [Finding("note", "beam",
                   f"first beam mode (joint locked, exact): {w[0]:.4g} rad/s = {w[0] / 2 / np.pi:.4g} Hz, "
                   f"period {2 * np.pi / w[0]:.4g} s; second {w[1]:.4g} rad/s = {w[1] / 2 / np.pi:.4g} Hz",
                   {"first_mode_rad_s": w[0], "second_mode_rad_s": w[1]})]
    per = 2 * np.pi / (w[0] * ts)
    vals = {"sample_time_s": ts, "nyquist_rad_s": nyquist, "samples_per_period": per,
            "modes_below_nyquist": below, "modes": n}
    if per < MIN_SAMPLES_PER_PERIOD:
        out.append(Finding("warning", "control.sample_time",
                           f"sample time {ts * 1e3:.4g} ms gives only {per:.3g} samples per period of the "
                           f"first mode ({w[0]:.4g} rad/s); at least {MIN_SAMPLES_PER_PERIOD:g} are advisable",
                           vals))
    if n < below:
        out.append(Finding("warning", "model.modes",
                           f"{n} mode(s) modelled but {below} beam modes lie below the Nyquist frequency "
                           f"{nyquist:.4g} rad/s of Ts = {ts * 1e3:.4g} ms; the unmodelled ones "
                           f"({', '.join(f'{x:.4g}' for x in w[n:below][:4])} rad/s) can be excited "
                           "(spillover)", vals))
    elif w[n - 1] > nyquist:
        out.append(Finding("warning", "model.modes",
                           f"mode {n} ({w[n - 1]:.4g} rad/s) lies above the Nyquist frequency {nyquist:.4g} rad/s "
                           f"of Ts = {ts * 1e3:.4g} ms: it cannot be controlled by this sampled loop", vals))
    else:
        out.append(Finding("note", "model.modes",
                           f"{n} mode(s) cover every beam mode below the Nyquist frequency {nyquist:.4g} rad/s",
                           vals))
    out.append(_truth_plant_finding(rig, n, ts))
    return out


def _truth_plant_finding(rig: Rig, n: int, ts: float) -> Finding:
    """The default truth plant of the closed-loop checks (docs/model.rst item 8), a warning when its cap binds."""
    order = truth_plant_modes(rig, n, ts)
    return Finding("warning" if order.capped else "note", "plant_modes",
                   f"closed loops are checked on a {order.describe()}; the design knows {n}", order.to_json())


def _check_static(rig: Rig) -> list[Finding]:
    b = rig.beam
    per_newton = b.length**3 / (3 * b.EI)
    sag = (rig.tip_mass * GRAVITY * b.length**3 / (3 * b.EI)
           + b.mass_per_length * GRAVITY * b.length**4 / (8 * b.EI))
    return [Finding("note", "beam",
                    f"a 1 N tip force deflects the tip by {per_newton * 1e3:.3g} mm (EI = {b.EI:.4g} N m^2); "
                    f"if the beam bent under gravity the tip mass and beam weight would sag it "
                    f"{sag * 1e3:.3g} mm (the model is gravity-free, motion in the horizontal plane)",
                    {"tip_compliance_m_per_n": per_newton, "gravity_sag_m": sag})]


def _peak_torque(rig: Rig) -> float:
    """Stall torque at the joint with the drive voltage (and the current limit) [N m]."""
    m = rig.motor
    stall = m.gear_ratio * m.torque_constant * drive_voltage(rig) / m.resistance
    if m.current_limit is not None:
        stall = min(stall, m.gear_ratio * m.torque_constant * m.current_limit)
    return stall


def _check_drive(rig: Rig) -> list[Finding]:
    """The amplifier's reach through the DA converter against the supply."""
    m, s = rig.motor, rig.sensors
    reach = m.amplifier_gain * s.dac_range
    vals = {"amplifier_reach_v": reach, "voltage_limit_v": m.voltage_limit,
            "matching_gain_v_per_v": m.voltage_limit / s.dac_range}
    if reach < (1.0 - MISMATCH) * m.voltage_limit:
        return [Finding("warning", "motor.amplifier_gain",
                        f"amplifier_gain*dac_range = {m.amplifier_gain:.4g}*{s.dac_range:.4g} = {reach:.4g} V: the "
                        f"motor gets at most {reach:.4g} V of the {m.voltage_limit:.4g} V supply (the servo, the "
                        f"MPC limits and the motor figures use {reach:.4g} V); amplifier_gain = "
                        f"{m.voltage_limit / s.dac_range:.4g} V/V would reach it", vals)]
    if reach > (1.0 + MISMATCH) * m.voltage_limit:
        return [Finding("note", "motor.amplifier_gain",
                        f"the {m.voltage_limit:.4g} V supply clips the amplifier: only +/-"
                        f"{m.voltage_limit / m.amplifier_gain:.4g} V ({100 * m.voltage_limit / reach:.3g} %) of the DA "
                        f"converter's +/-{s.dac_range:.4g} V range drive the motor", vals)]
    return []


def _check_servo(rig: Rig) -> list[Finding]:
    """The joint servo the realistic loop designs: bandwidth against the beam, dither, holding torque."""
    from .controller import design_servo
    from .model import FsmsModel

    model = FsmsModel(rig, 1)
    ts = rig.servo.sample_time if rig.servo.sample_time is not None else rig.control.sample_time
    g = design_servo(model, ts)
    w1 = float(_first_modes(rig, 1)[0])
    out: list[Finding] = []
    caps = []
    if g.bandwidth < rig.servo.bandwidth * (1 - 1e-12):
        if g.bandwidth >= rig.servo.max_bandwidth_sampling / ts * (1 - 1e-12):
            caps.append(f"servo.max_bandwidth_sampling/Ts = {rig.servo.max_bandwidth_sampling / ts:.4g} rad/s")
        else:
            caps.append(f"the armature (L_a/R_a = {1e3 * rig.motor.inductance / rig.motor.resistance:.3g} ms)")
    vals = {"servo_bandwidth_rad_s": g.bandwidth, "beam_mode_1_rad_s": w1, "ratio": g.bandwidth / w1}
    used = f"servo bandwidth {g.bandwidth:.4g} rad/s" + (f" (capped by {caps[0]})" if caps else "")
    if g.bandwidth < MIN_SERVO_RATIO * w1:
        out.append(Finding("warning", "servo.bandwidth",
                           f"{used} is only {g.bandwidth / w1:.3g} times the first mode ({w1:.4g} rad/s): the "
                           f"servo-held joint is not nearly locked, so in the realistic loop the servo's compliance "
                           f"changes the beam's damping (at least {MIN_SERVO_RATIO:g} times is advisable)", vals))
    else:
        out.append(Finding("note", "servo.bandwidth", f"{used}, {g.bandwidth / w1:.3g} times the first mode", vals))
    sen = rig.sensors
    step = 2.0 * sen.adc_range / 2**sen.adc_bits / sen.pot_gain  # potentiometer step [rad]
    dither = g.kp * step
    v_max = drive_voltage(rig)
    if dither > MAX_DITHER * v_max:
        out.append(Finding("warning", "servo.bandwidth",
                           f"the potentiometer's {1e3 * step:.3g} mrad step times K_p = {g.kp:.4g} V/rad dithers the "
                           f"motor by {dither:.3g} V, {100 * dither / v_max:.3g} % of the {v_max:.4g} V drive (a "
                           f"heavy joint, M_rr = {model.M_rr:.4g} kg m^2, needs a lower servo bandwidth or a finer "
                           "sensor)", {"dither_v": dither, "pot_step_rad": step, "kp_v_per_rad": g.kp}))
    hold = model.coupling * w1**2 * abs(rig.disturbance.pluck_deflection)
    peak = _peak_torque(rig)
    if hold > MAX_HOLD_SHARE * peak:
        out.append(Finding("warning", "motor",
                           f"after the default pluck ({1e3 * rig.disturbance.pluck_deflection:.3g} mm) the beam's "
                           f"reaction on the joint reaches ~m_r L_r/2 w_1^2 d = {hold:.3g} N m, "
                           f"{100 * hold / peak:.3g} % of the motor's {peak:.3g} N m peak torque: the servo cannot "
                           "hold the joint (the link is thrown about)",
                           {"reaction_torque_n_m": hold, "peak_joint_torque_n_m": peak}))
    return out


def _check_motor(rig: Rig) -> list[Finding]:
    m = rig.motor
    stall = _peak_torque(rig)
    m_rr = 0.25 * rig.link.mass * rig.link.length**2 + rig.joint_inertia
    tau_e = m.inductance / m.resistance
    speed = drive_voltage(rig) / (m.back_emf_constant * m.gear_ratio)
    out = [Finding("note", "motor",
                   f"peak joint torque {stall:.3g} N m -> joint acceleration up to {stall / m_rr:.4g} rad/s^2 "
                   f"(M_rr = {m_rr:.4g} kg m^2); no-load joint speed {speed:.3g} rad/s; electrical time "
                   f"constant {tau_e * 1e3:.3g} ms",
                   {"peak_joint_torque_n_m": stall, "peak_joint_accel_rad_s2": stall / m_rr,
                    "no_load_speed_rad_s": speed, "electrical_time_constant_s": tau_e})]
    if abs(m.torque_constant / m.back_emf_constant - 1.0) > MISMATCH:
        out.append(Finding("warning", "motor.back_emf_constant",
                           f"K_t = {m.torque_constant:.4g} N m/A but K_e = {m.back_emf_constant:.4g} V s/rad; "
                           "in SI units they are equal for a DC motor", {}))
    return out


def _check_damping(rig: Rig, n: int) -> list[Finding]:
    z = rig.beam.damping_ratio
    out = []
    if len(z) > 1 and len(z) < n:
        out.append(Finding("warning", "beam.damping_ratio",
                           f"{len(z)} damping ratios given for {n} modes; the model will refuse to build",
                           {"given": len(z), "modes": n}))
    w1 = _first_modes(rig, 1)[0]
    if z[0] > 0:
        t2 = np.log(50.0) / (z[0] * w1)
        out.append(Finding("note", "beam.damping_ratio",
                           f"open-loop first-mode envelope falls to 2 % in {t2:.3g} s "
                           f"(zeta = {z[0]:.3g}; the paper reports a decay of ~40 s)",
                           {"decay_to_2pct_s": t2}))
    else:
        out.append(Finding("note", "beam.damping_ratio", "undamped beam (zeta = 0)", {}))
    return out


def findings_json(rig: Rig, findings: list[Finding]) -> dict[str, Any]:
    """The ``check-params --json`` object."""
    return {
        "config": rig.name,
        "warnings": [asdict(f) for f in findings if f.level == "warning"],
        "notes": [asdict(f) for f in findings if f.level == "note"],
        "assumptions": dict(rig.assumptions),
    }
