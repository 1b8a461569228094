"""The rig's TOML schema: one frozen, validated dataclass per section and the :class:`Rig` of them all.

Every field carries its check, unit and documentation as metadata (:func:`fsms_design.checks.setting`);
:mod:`fsms_design.config.loading` reads files and presets into these classes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from ..checks import (
    MAX_DURATION,
    MAX_MODES,
    MODE_COUNT,
    NONNEGATIVE,
    POSITIVE,
    RATIO,
    SAMPLE_TIME,
    Check,
    Choice,
    Items,
    setting,
)
from ..checks import check_fields as check_fields  # the mechanism, re-exported for the descriptions
from ..checks import check_modes as check_modes
from ..errors import ConfigError
from ..frozen import FrozenMap

PRESETS = ("unitau", "paper-table1")
DEFAULT_PRESET = "unitau"

#: Largest tip-mass ratio mu = (m_r + m_m) / (rho L).  The locked beam's mass matrix M_ff has a
#: condition number of about 3e8 mu with 12 modes: at 1e4 the modes are as accurate as at mu = 1,
#: at 1e8 the highest loses its accuracy and at 1e12 M_ff is numerically indefinite.
MAX_TIP_MASS_RATIO = 1.0e4
#: Range of the first locked beam mode [rad/s] (0.0016 Hz to 160 Hz): the flexible, slow
#: structures the workbench is for.  Above it the 12-mode model reaches ~4e5 rad/s and the design's
#: frequency-response polynomials (degree 52 in s) leave the float range (python-control's margins
#: overflow); below it the modes are too slow to be controllable (the designs' Riccati and
#: controllability tests fail at 1e-3 rad/s and under).
FIRST_MODE = Check(low=1.0e-2, high=1.0e3)
#: Narrowest MPC joint stops [rad]: 1 mrad, below the 1.5 mrad step of a 12-bit one-turn
#: potentiometer (narrower stops cannot be measured) and far above the limits at which the
#: normalised joint weight ((q_r - q_r0) / limit)^2 makes the scaled MPC problem singular.
MIN_JOINT_LIMIT = 1.0e-3
JOINT_LIMIT = Check(low=MIN_JOINT_LIMIT, high=math.pi / 2, high_open=True)
#: MPC prediction horizon [samples].
HORIZON = Check(low=1, high=2000, integer=True)


# --------------------------------------------------------------------------- sections
# Ranges.  Every key has a physical range about two decades beyond the rigs the workbench is
# for (a desk-top flexure of a few cm to a space-station arm of 17 m; motors of a few watts to
# tens of kilowatts).  Together the ranges keep every derived quantity finite and far inside the
# float range: EI in [1e-16, 2e12] N m^2, the beam mass rho L in [1e-8, 1e6] kg, K_ff ~ EI (n pi)^4/L^3
# below 1e25 N/m, J_r below 2e10 kg m^2; with the tip-mass ratio (MAX_TIP_MASS_RATIO) and the first
# mode (FIRST_MODE) checked on the whole rig, the 12 locked frequencies lie in [1e-2, 1e8] rad/s.
LENGTH = Check(1.0e-2, 1.0e2)
YOUNGS_MODULUS = Check(1.0e6, 2.0e12)
SECTION = Check(1.0e-5, 1.0)
MASS = Check(1.0e-6, 1.0e5)
BANDWIDTH = Check(1.0e-2, 1.0e6)
NOISE = Check(0.0, 1.0e3)
GAIN = Check(1.0e-6, 1.0e6)


@dataclass(frozen=True)
class Beam:
    """The flexible Ma-M: a uniform cantilevered Euler–Bernoulli beam."""

    length: float = setting("m", LENGTH, "L_f, free length of the beam")
    youngs_modulus: float = setting("Pa", YOUNGS_MODULUS, "E, Young's modulus (rubber to diamond)")
    width: float = setting("m", SECTION, "section width (bending is across the thickness)")
    thickness: float = setting("m", SECTION, "section thickness, in the bending direction")
    mass_per_length: float = setting("kg/m", Check(1.0e-6, 1.0e4), "rho, mass per unit length")
    damping_ratio: tuple[float, ...] = setting(
        "1", Items(RATIO, high=MAX_MODES, scalar=True), "open-loop modal damping ratio, one number or one per mode"
    )
    area_moment: float | None = setting(
        "m^4", Check(1.0e-22, 1.0), "I, second moment of area (default width*thickness^3/12)", optional=True
    )
    density: float = setting(
        "kg/m^3", Check(1.0, 1.0e5), "material density, used only by the parameter audit", default=2700.0
    )

    @property
    def I(self) -> float:  # noqa: E743, N802 - the paper's symbol
        """Second moment of area in use [m^4]: ``area_moment``, else ``width*thickness^3/12``."""
        if self.area_moment is not None:
            return self.area_moment
        return self.width * self.thickness**3 / 12.0

    @property
    def EI(self) -> float:  # noqa: N802 - the paper's symbol
        """Bending stiffness ``E I`` [N m^2]."""
        return self.youngs_modulus * self.I

    def damping_ratios(self, n: int) -> tuple[float, ...]:
        """Modal damping ratios for ``n`` modes.

        A single number applies to every mode; a list must give at least ``n`` values.

        Parameters
        ----------
        n : int
            Number of assumed modes.

        Returns
        -------
        tuple of float
            ``n`` open-loop damping ratios, mode 1 first.

        Raises
        ------
        ConfigError
            When a list gives fewer than ``n`` values.
        """
        z = self.damping_ratio
        if len(z) == 1:
            return z * n
        if len(z) < n:
            raise ConfigError(
                "beam.damping_ratio", list(z), f"at least {n} values for {n} modes (or one number)"
            )
        return z[:n]


@dataclass(frozen=True)
class Link:
    """The rigid Mi-M link and its joint."""

    mass: float = setting("kg", MASS, "m_r, link mass incl. motor, gear and sensors")
    length: float = setting("m", Check(1.0e-3, 1.0e2), "L_r, link length (centre of mass at L_r/2)")
    inertia: float = setting("kg m^2", Check(0.0, 1.0e8), "link inertia about its centre of mass")
    viscous_friction: float = setting("N m s/rad", Check(0.0, 1.0e6), "B_r, joint viscous friction")
    hub_mass: float = setting("kg", Check(0.0, 1.0e5), "m_m, mass at the beam tip not turning with the link")
    coulomb_friction: float = setting(
        "N m", Check(0.0, 1.0e6), "joint Coulomb friction torque", default=0.0
    )


@dataclass(frozen=True)
class Motor:
    """DC permanent-magnet motor, gear and linear power amplifier."""

    resistance: float = setting("ohm", Check(1.0e-3, 1.0e3), "R_a, armature resistance")
    inductance: float = setting("H", Check(1.0e-10, 1.0), "L_a, armature inductance")
    torque_constant: float = setting("N m/A", Check(1.0e-4, 1.0e2), "K_t, torque constant")
    back_emf_constant: float = setting("V s/rad", Check(1.0e-4, 1.0e2), "K_e, back-emf constant")
    rotor_inertia: float = setting("kg m^2", Check(0.0, 1.0e2), "rotor inertia on the motor shaft")
    gear_ratio: float = setting("1", Check(1.0e-2, 1.0e4), "n_m, motor turns per joint turn")
    voltage_limit: float = setting("V", Check(0.1, 1.0e4), "amplifier output voltage limit")
    current_limit: float | None = setting(
        "A", Check(1.0e-3, 1.0e4), "amplifier current limit (absent: none)", optional=True
    )
    amplifier_gain: float = setting(
        "V/V", Check(1.0e-3, 1.0e4), "linear power amplifier voltage gain (DA converter volts in)", default=2.4
    )


@dataclass(frozen=True)
class Model:
    """Model options."""

    modes: int = setting("1", MODE_COUNT, "number of assumed modes n", default=1)


@dataclass(frozen=True)
class Control:
    """Digital controller options."""

    sample_time: float = setting("s", SAMPLE_TIME, "controller sample time Ts", default=1.0e-3)


# Sections of the realistic closed loop (plant, sensors, servo, estimator, simulation).
# Every default is the unitau preset's value; the presets list the reasons.
FRACTION = Check(low=0.0, high=2.0)
BITS = Check(low=1, high=24, integer=True)
GAUGE_INDEX = Check(low=1, high=3, integer=True)


@dataclass(frozen=True)
class Sensors:
    """The rig's sensors and converters (Section 4 of the paper)."""

    pot_gain: float = setting("V/rad", GAIN, "one-turn joint potentiometer gain", default=3.183098861837907)
    pot_noise: float = setting("V", NOISE, "potentiometer noise (rms per sample)", default=2.0e-3)
    tach_belt_ratio: float = setting("1", Check(1.0e-2, 1.0e3), "n_r, tachometer turns per joint turn (5:1 belt)",
                                     default=5.0)
    tach_gain: float = setting("V s/rad", GAIN, "DC tachometer gain on its own shaft", default=0.2)
    tach_bandwidth: float = setting("Hz", BANDWIDTH, "tachometer ripple filter (first order)", default=100.0)
    tach_noise: float = setting("V", NOISE, "tachometer noise and ripple (rms per sample)", default=5.0e-3)
    gauge_factor: float = setting("1", Check(1.0e-2, 1.0e3), "strain-gauge factor", default=2.1)
    bridge_excitation: float = setting("V", Check(1.0e-3, 1.0e3), "half-bridge excitation voltage", default=5.0)
    strain_amplifier_gain: float = setting("V/V", GAIN, "bridge amplifier gain", default=2000.0)
    strain_bandwidth: float = setting("Hz", BANDWIDTH, "bridge amplifier bandwidth (first order)", default=100.0)
    strain_noise: float = setting("V", NOISE, "bridge amplifier output noise (rms per sample)", default=2.0e-3)
    accel_gain: float = setting(
        "V/m", GAIN, "tip accelerometer chain (charge amp + double integrator) per metre", default=200.0
    )
    accel_highpass: float = setting("Hz", Check(1.0e-4, 1.0e4), "charge-amplifier high-pass corner", default=0.1)
    accel_integrator_corner: float = setting("Hz", Check(1.0e-4, 1.0e4), "corner of each leaky integrator", default=0.1)
    accel_noise: float = setting("V", NOISE, "accelerometer chain output noise (rms per sample)", default=5.0e-3)
    adc_bits: int = setting("bit", BITS, "AD converter resolution", default=12)
    adc_range: float = setting("V", Check(1.0e-3, 1.0e3), "AD converter input range +/-", default=10.0)
    dac_bits: int = setting("bit", BITS, "DA converter resolution", default=12)
    dac_range: float = setting("V", Check(1.0e-3, 1.0e3), "DA converter output range +/-", default=10.0)
    antialias_order: tuple[int, ...] = setting(
        "1", Items(Check(low=0, high=4, integer=True), high=6, scalar=True),
        "anti-alias filter: identical real poles, one number for every channel or one per channel "
        "(pot, tach, strain_1..3, accel; 0: none)", default=(1, 1, 2, 2, 2, 2),
    )
    antialias_corner: tuple[float, ...] | None = setting(
        "Hz", Items(BANDWIDTH, high=6, scalar=True),
        "anti-alias -3 dB frequency, one or one per channel (absent: antialias_corner_ratio x the channel's Nyquist)",
        optional=True,
    )
    antialias_corner_ratio: tuple[float, ...] = setting(
        "1", Items(Check(low=0.0, high=1.0, low_open=True), high=6, scalar=True),
        "anti-alias -3 dB frequency as a fraction of the Nyquist frequency of the channel's sampling, one or one "
        "per channel", default=(0.4,),
    )

    def __post_init__(self) -> None:
        for key in ("antialias_order", "antialias_corner", "antialias_corner_ratio"):
            v = getattr(self, key)
            if v is not None and len(v) not in (1, 6):
                raise ConfigError(f"sensors.{key}", list(v), "one value, or six (pot, tach, strain_1..3, accel)")


@dataclass(frozen=True)
class Servo:
    """The sampled PID position servo of the joint (the paper's servo, Section 3.2)."""

    bandwidth: float = setting("rad/s", BANDWIDTH, "position-loop bandwidth (double closed-loop pole)", default=100.0)
    integral_rate: float = setting("rad/s", BANDWIDTH, "closed-loop pole of the integral action", default=3.0)
    max_bandwidth_sampling: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True), "cap on bandwidth * Ts", default=0.3
    )
    velocity_feedforward: float = setting(
        "1", FRACTION, "velocity feed-forward, fraction of the model value", default=1.0
    )
    acceleration_feedforward: float = setting(
        "1", FRACTION, "acceleration feed-forward, fraction of the model value", default=1.0
    )
    acceleration_limit: float = setting("rad/s^2", Check(1.0e-3, 1.0e8), "limit on the joint acceleration demand",
                                        default=100.0)
    sample_time: float | None = setting(
        "s", SAMPLE_TIME, "servo sample time, Ts/k (absent: the controller's Ts)", optional=True
    )


@dataclass(frozen=True)
class Disturbance:
    """Default sizes and timing of the excitations."""

    pluck_deflection: float = setting("m", Check(-1.0e2, 1.0e2), "initial tip deflection of a pluck", default=0.02)
    doublet_amplitude: float = setting("rad", Check(-math.pi, math.pi), "joint-reference doublet amplitude",
                                       default=0.05)
    tip_force: float = setting("N", Check(-1.0e6, 1.0e6), "tip-force doublet amplitude", default=1.0)
    pulse_width: float = setting("s", Check(1.0e-4, 1.0e3), "width of each half of a doublet", default=0.2)
    start: float = setting("s", Check(0.0, MAX_DURATION), "start time of a doublet", default=0.1)


@dataclass(frozen=True)
class Estimator:
    """Modal-coordinate estimators of the digital controller."""

    accel_process_noise: float = setting(
        "rad/s^2", GAIN, "Kalman: rms joint-acceleration error of the servo per sample", default=2.0
    )
    force_process_noise: float = setting("N", GAIN, "Kalman: rms unknown tip force per sample", default=0.05)
    chain_process_noise: float = setting(
        "m/s^2", GAIN, "Kalman: rms acceleration seen by the accelerometer chain alone, per sample", default=0.05
    )
    derivative_bandwidth: float = setting(
        "rad/s", BANDWIDTH, "static/least-squares: bandwidth of the modal-rate derivative", default=100.0
    )
    static_gauge: int = setting("1", GAUGE_INDEX, "static estimator: gauge used (1..3 = L/4, L/2, 3L/4)", default=1)


@dataclass(frozen=True)
class Simulation:
    """Numerical options of the closed-loop simulation."""

    max_step: float = setting("s", Check(1.0e-7, 1.0), "largest plant integration substep", default=5.0e-4)
    step_frequency_ratio: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True), "substep * highest modal frequency at most", default=0.5
    )
    ideal_step_frequency_ratio: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True),
        "continuous ideal loop: RK4 substep * fastest closed-loop eigenvalue at most", default=0.1,
    )
    coulomb_velocity: float = setting("rad/s", Check(1.0e-9, 1.0e3), "Coulomb friction smoothing velocity (tanh)",
                                      default=1.0e-3)
    singular_cos: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True, high_open=True),
        "|cos q_r| below which M_rf counts as singular (Eq. 28)", default=0.05,
    )
    max_tip_deflection_ratio: float = setting(
        "1", Check(0.0, 1.0e3, low_open=True), "|w_tip| / L_f above which a run counts as diverged", default=0.5
    )
    max_joint_rate: float = setting("rad/s", Check(0.0, 1.0e6, low_open=True),
                                    "|dq_r| above which a run counts as diverged", default=100.0)


@dataclass(frozen=True)
class Mpc:
    """Model predictive control settings: the one definition (``settings`` of :class:`fsms_design.mpc.MpcDescription`).

    Absent optional keys are derived by the MPC description: rate and acceleration limits
    from the motor, the effort weight from ``damping_target``, the reference deflection as
    1 % of the beam length.
    """

    horizon: int = setting("1", HORIZON, "prediction horizon N [samples]", default=50)
    sample_time: float = setting("s", Check(low=0.0, high=1.0, low_open=True), "MPC sample time (rounded up to a "
                            "multiple of the loop's)", default=0.01)
    joint_limit: float = setting("rad", JOINT_LIMIT,
                            "joint stops |q_r| <= limit (soft)", default=math.pi / 4)
    rate_limit: float | None = setting("rad/s", POSITIVE, "joint rate limit (soft; absent: half the usable rate)",
                                  optional=True)
    accel_limit: float | None = setting("rad/s^2", POSITIVE, "joint acceleration limit (hard; absent: from the motor)",
                                   optional=True)
    torque_margin: float = setting("1", Check(low=0.0, high=1.0, high_open=True), "torque reserve fraction",
                              default=0.1)
    tip_limit: float | None = setting("m", POSITIVE, "tip deflection limit (soft; absent: none)", optional=True)
    beam_weight: float = setting("1", NONNEGATIVE, "weight on beam energy E/E_ref", default=1.0)
    joint_weight: float = setting("1", NONNEGATIVE, "weight on ((q_r-q_r0)/joint_limit)^2", default=1.0)
    rate_weight: float = setting("1", NONNEGATIVE, "weight on (dq_r/rate_limit)^2", default=0.1)
    effort_weight: float | None = setting("1", POSITIVE, "weight on (u/accel_limit)^2 (absent: from damping_target)",
                                     optional=True)
    damping_target: float = setting("1", Check(low=0.0, high=1.0, low_open=True, high_open=True),
                               "first-mode damping of the unconstrained LQR that sets the effort weight",
                               default=0.1)
    deflection_scale: float | None = setting("m", POSITIVE, "reference tip deflection of the energy scale "
                                        "(absent: 1 % of the beam length)", optional=True)
    slack_l1: float = setting("1", POSITIVE, "L1 exact-penalty weight on slacks, per unit of max(1, V)", default=10.0)
    slack_l2: float = setting("1", NONNEGATIVE, "quadratic weight on slacks", default=100.0)
    solver: str = setting("", Choice(("auto", "dense", "osqp")), "QP solver of the linear and LTV MPC: 'dense' "
                          "(condensed, DAQP), 'osqp' (sparse) or 'auto' (dense while N <= 200)", default="auto")


SECTIONS: dict[str, type] = {
    "beam": Beam,
    "link": Link,
    "motor": Motor,
    "model": Model,
    "control": Control,
    "sensors": Sensors,
    "servo": Servo,
    "disturbance": Disturbance,
    "estimator": Estimator,
    "simulation": Simulation,
    "mpc": Mpc,
}


@dataclass(frozen=True)
class Rig:
    """A complete, validated rig description.

    Attributes
    ----------
    name
        Where it came from: a preset name or a file path.
    assumptions
        ``"section.key" -> reason`` for every value the paper does not give and the
        user did not set.
    """

    beam: Beam
    link: Link
    motor: Motor
    model: Model = Model()
    control: Control = Control()
    sensors: Sensors = Sensors()
    servo: Servo = Servo()
    disturbance: Disturbance = Disturbance()
    estimator: Estimator = Estimator()
    simulation: Simulation = Simulation()
    mpc: Mpc = Mpc()
    name: str = "custom"
    assumptions: Mapping[str, str] = field(default_factory=FrozenMap, compare=False)

    @property
    def joint_inertia(self) -> float:
        """``J_r`` of Eq. 15: link inertia about its centre plus the reflected rotor inertia."""
        return self.link.inertia + self.motor.gear_ratio**2 * self.motor.rotor_inertia

    @property
    def tip_mass(self) -> float:
        """Point mass the beam carries with the joint locked, ``m_r + m_m`` [kg]."""
        return self.link.mass + self.link.hub_mass

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict of every value that is set (TOML-able; a derived ``I`` is omitted).

        Returns
        -------
        dict
            ``section -> {key: value}``, tuples as lists, ``None`` values left out;
            :func:`build_rig` of it gives this rig back.
        """
        out: dict[str, dict[str, Any]] = {}
        for sec, cls in SECTIONS.items():
            obj = getattr(self, sec)
            d = {}
            for f in fields(cls):
                v = getattr(obj, f.name)
                if v is None:
                    continue
                d[f.name] = list(v) if isinstance(v, tuple) else v
            out[sec] = d
        return out

    def describe(self) -> list[dict[str, Any]]:
        """One row per key: section, key, value, unit, description and assumption (or None).

        Returns
        -------
        list of dict
            Rows with ``key`` (``"section.name"``), ``value``, ``unit``, ``description`` and
            ``assumption`` (the preset's reason, or ``None`` for a value the paper gives or the
            user set); the derived ``beam.area_moment`` is filled in.
        """
        rows = []
        for sec, cls in SECTIONS.items():
            obj = getattr(self, sec)
            for f in fields(cls):
                v = getattr(obj, f.name)
                if sec == "beam" and f.name == "area_moment" and v is None:
                    v = obj.I
                rows.append(
                    {
                        "key": f"{sec}.{f.name}",
                        "value": list(v) if isinstance(v, tuple) else v,
                        "unit": f.metadata["unit"],
                        "description": f.metadata["doc"],
                        "assumption": self.assumptions.get(f"{sec}.{f.name}"),
                    }
                )
        return rows

    def with_values(self, **sections: Mapping[str, Any]) -> Rig:
        """A copy with some values replaced, validated like a file.

        Parameters
        ----------
        **sections : mapping
            Per section the keys to replace, e.g. ``link={"mass": 1.0}``; a replaced value is
            no longer an assumption.

        Returns
        -------
        Rig
            The new, validated rig (same ``name``).

        Raises
        ------
        ConfigError
            On an unknown section or key, or a value out of range.

        Examples
        --------
        >>> from fsms_design.config import load_rig
        >>> load_rig("unitau").with_values(link={"mass": 0.5}).link.mass
        0.5
        """
        from .loading import _merge, build_rig  # the loader builds on this module

        data = self.to_dict()
        assumptions = dict(self.assumptions)
        _merge(data, sections, assumptions)
        return build_rig(data, name=self.name, assumptions=assumptions)

    def __repr__(self) -> str:  # one line (the dataclass's would list every value of every section)
        b = self.beam
        return (f"Rig({self.name!r}: beam {b.length:g} m, tip mass {self.tip_mass:.4g} kg, first locked mode ~ "
                f"{first_mode_estimate(b, self.tip_mass):.3g} rad/s, model.modes {self.model.modes}, "
                f"Ts {self.control.sample_time:g} s)")


def first_mode_estimate(beam: Beam, tip_mass: float) -> float:
    """Rayleigh's estimate of the first locked mode [rad/s], ``w1^2 = 3 EI / (L^3 (M_tip + 0.2357 rho L))``.

    Within 1.5 % of the exact frequency for every tip-mass ratio (exact as mu -> inf), and cheap:
    a rig is built for every Monte Carlo sample.

    Parameters
    ----------
    beam : Beam
        The beam.
    tip_mass : float
        The point mass at the tip [kg], ``m_r + m_m`` with the joint locked.

    Returns
    -------
    float
        The estimated first natural frequency [rad/s].

    Examples
    --------
    >>> from fsms_design.config import load_rig, first_mode_estimate
    >>> rig = load_rig("unitau")
    >>> round(first_mode_estimate(rig.beam, rig.tip_mass), 1)  # exact: 15.3 rad/s (docs/model.rst item 2)
    15.3
    """
    return math.sqrt(3.0 * beam.EI / (beam.length**3 * (tip_mass + 0.2357 * beam.mass_per_length * beam.length)))


def _first_mode_error(beam: Beam, tip_mass: float, w1: float) -> ConfigError:
    """Name the Young's modulus (w1 ~ sqrt(E)) or else the length, with the range that puts w1 in range."""
    lo, hi = FIRST_MODE.low, FIRST_MODE.high
    why = f"its first locked mode, {w1:.3g} rad/s, must lie in [{lo:g}, {hi:g}] rad/s"
    e = beam.youngs_modulus
    e_lo, e_hi = max(YOUNGS_MODULUS.low, e * (lo / w1) ** 2), min(YOUNGS_MODULUS.high, e * (hi / w1) ** 2)
    if e_lo <= e_hi:
        return ConfigError("beam.youngs_modulus", beam.youngs_modulus,
                           f"a finite number in [{e_lo:.3g}, {e_hi:.3g}] [Pa] with this section and tip mass: {why}")

    def w_at(length: float) -> float:
        return first_mode_estimate(dataclasses.replace(beam, length=length), tip_mass)

    span = [LENGTH.low, LENGTH.high]  # w1 falls with the length: bisect (in log scale) for each end
    ends = []
    for target in (hi, lo):
        a, z = span
        for _ in range(60):
            mid = math.sqrt(a * z)
            a, z = (mid, z) if w_at(mid) > target else (a, mid)
        ends.append(z if target == hi else a)
    if w_at(ends[0]) <= hi and w_at(ends[1]) >= lo and ends[0] <= ends[1]:
        return ConfigError("beam.length", beam.length, f"a finite number in [{ends[0]:.3g}, {ends[1]:.3g}] [m] with "
                                                       f"this section and tip mass: {why}")
    return ConfigError("beam.youngs_modulus", beam.youngs_modulus,
                       f"a beam whose first locked mode ({w1:.3g} rad/s) lies in [{lo:g}, {hi:g}] rad/s (no Young's "
                       "modulus or length in range gives that: change the section or the tip mass)")
