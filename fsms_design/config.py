"""Rig configuration: the TOML schema of DESIGN.md loaded into frozen, validated dataclasses.

A configuration is a preset shipped with the package (``unitau``, ``paper-table1``) or a
TOML file.  A file overrides any subset of a preset: it starts from ``unitau`` unless it
names another with a top-level ``base = "paper-table1"``.

Every value is checked when the dataclasses are built: unknown keys, wrong types,
NaN/inf and non-physical values raise :class:`~fsms_design.errors.ConfigError`, whose
one-line message names the key, the value and the valid range.

Preset files mark each value the paper does not give in an ``[assumptions]`` table
(``"section.key" = "reason"``); a value a user file overrides is no longer an assumption.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .frozen import FrozenMap

MAX_MODES = 12
PRESETS = ("unitau", "paper-table1")
DEFAULT_PRESET = "unitau"


# --------------------------------------------------------------------------- checks
@dataclass(frozen=True)
class Check:
    """A range check for one numeric key.

    Parameters
    ----------
    low, high
        Bounds; ``None`` means unbounded.
    low_open, high_open
        Whether the bound itself is excluded.
    integer
        Whether the value must be a whole number.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        """Say in words what is valid, e.g. ``a number > 0``."""
        kind = "an integer" if self.integer else "a finite number"
        lo = None if self.low is None else ("> " if self.low_open else ">= ") + _fmt(self.low)
        hi = None if self.high is None else ("< " if self.high_open else "<= ") + _fmt(self.high)
        if lo and hi:
            lb = "(" if self.low_open else "["
            hb = ")" if self.high_open else "]"
            return f"{kind} in {lb}{_fmt(self.low)}, {_fmt(self.high)}{hb}"
        return " ".join(p for p in (kind, lo or hi) if p)

    def ok(self, v: float) -> bool:
        """Whether ``v`` lies in the range."""
        if self.low is not None and (v <= self.low if self.low_open else v < self.low):
            return False
        if self.high is not None and (v >= self.high if self.high_open else v > self.high):
            return False
        return True


def _fmt(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Choice:
    """A check for a key whose value is one of a few names (a string setting)."""

    options: tuple[str, ...]

    def describe(self) -> str:
        """Say in words what is valid, e.g. ``one of 'a', 'b'``."""
        return "one of " + ", ".join(repr(o) for o in self.options)

    def ok(self, v: str) -> bool:
        """Whether ``v`` is one of the options."""
        return v in self.options


POSITIVE = Check(low=0.0, low_open=True)
NONNEGATIVE = Check(low=0.0)
RATIO = Check(low=0.0, high=1.0, high_open=True)
MODE_COUNT = Check(low=1, high=MAX_MODES, integer=True)


def setting(unit: str, check: Check | Choice, doc: str, *, default: Any = None, optional: bool = False) -> Any:
    """A dataclass field with its unit, range check and description (the metadata every check reads).

    Used by the rig sections here and by any other frozen description whose numbers a user
    sets (design options, simulation specs, MPC settings); :func:`check_fields` validates them.
    """
    meta = {"unit": unit, "check": check, "doc": doc, "optional": optional}
    if optional or default is not None:
        return field(default=default, metadata=meta)
    return field(metadata=meta)


def check_fields(obj: Any, prefix: str = "") -> None:
    """Check every field of a dataclass instance that carries :func:`setting` metadata.

    ``None`` passes for optional fields; everything else goes through :func:`check_value`, so
    the error names ``<prefix><field>``, the value and the valid range with its unit.
    Integer fields are stored back as ``int``, numbers as ``float`` (the instance may be frozen).
    """
    for f in fields(obj):
        meta = f.metadata
        if "check" not in meta:
            continue
        v = getattr(obj, f.name)
        if v is None and meta["optional"]:
            continue
        object.__setattr__(obj, f.name, check_value(f"{prefix}{f.name}", v, meta["check"], meta["unit"]))


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class Beam:
    """The flexible Ma-M: a uniform cantilevered Euler–Bernoulli beam."""

    length: float = setting("m", POSITIVE, "L_f, free length of the beam")
    youngs_modulus: float = setting("Pa", POSITIVE, "E, Young's modulus")
    width: float = setting("m", POSITIVE, "section width (bending is across the thickness)")
    thickness: float = setting("m", POSITIVE, "section thickness, in the bending direction")
    mass_per_length: float = setting("kg/m", POSITIVE, "rho, mass per unit length")
    damping_ratio: tuple[float, ...] = setting(
        "1", RATIO, "open-loop modal damping ratio, one number or one per mode"
    )
    area_moment: float | None = setting(
        "m^4", POSITIVE, "I, second moment of area (default width*thickness^3/12)", optional=True
    )
    density: float = setting(
        "kg/m^3", POSITIVE, "material density, used only by the parameter audit", default=2700.0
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

    mass: float = setting("kg", POSITIVE, "m_r, link mass incl. motor, gear and sensors")
    length: float = setting("m", POSITIVE, "L_r, link length (centre of mass at L_r/2)")
    inertia: float = setting("kg m^2", NONNEGATIVE, "link inertia about its centre of mass")
    viscous_friction: float = setting("N m s/rad", NONNEGATIVE, "B_r, joint viscous friction")
    hub_mass: float = setting("kg", NONNEGATIVE, "m_m, mass at the beam tip not turning with the link")
    coulomb_friction: float = setting(
        "N m", NONNEGATIVE, "joint Coulomb friction torque", default=0.0
    )


@dataclass(frozen=True)
class Motor:
    """DC permanent-magnet motor, gear and linear power amplifier."""

    resistance: float = setting("ohm", POSITIVE, "R_a, armature resistance")
    inductance: float = setting("H", POSITIVE, "L_a, armature inductance")
    torque_constant: float = setting("N m/A", POSITIVE, "K_t, torque constant")
    back_emf_constant: float = setting("V s/rad", POSITIVE, "K_e, back-emf constant")
    rotor_inertia: float = setting("kg m^2", NONNEGATIVE, "rotor inertia on the motor shaft")
    gear_ratio: float = setting("1", POSITIVE, "n_m, motor turns per joint turn")
    voltage_limit: float = setting("V", POSITIVE, "amplifier output voltage limit")
    current_limit: float | None = setting(
        "A", POSITIVE, "amplifier current limit (absent: none)", optional=True
    )
    amplifier_gain: float = setting(
        "V/V", POSITIVE, "linear power amplifier voltage gain (DA converter volts in)", default=2.4
    )


@dataclass(frozen=True)
class Model:
    """Model options."""

    modes: int = setting("1", MODE_COUNT, "number of assumed modes n", default=1)


@dataclass(frozen=True)
class Control:
    """Digital controller options."""

    sample_time: float = setting("s", POSITIVE, "controller sample time Ts", default=1.0e-3)


# Sections of the realistic closed loop (plant, sensors, servo, estimator, simulation).
# Every default is the unitau preset's value; the presets list the reasons.
FRACTION = Check(low=0.0, high=2.0)
BITS = Check(low=1, high=24, integer=True)
GAUGE_INDEX = Check(low=1, high=3, integer=True)


@dataclass(frozen=True)
class Sensors:
    """The rig's sensors and converters (Section 4 of the paper)."""

    pot_gain: float = setting("V/rad", POSITIVE, "one-turn joint potentiometer gain", default=3.183098861837907)
    pot_noise: float = setting("V", NONNEGATIVE, "potentiometer noise (rms per sample)", default=2.0e-3)
    tach_belt_ratio: float = setting("1", POSITIVE, "n_r, tachometer turns per joint turn (5:1 belt)", default=5.0)
    tach_gain: float = setting("V s/rad", POSITIVE, "DC tachometer gain on its own shaft", default=0.2)
    tach_bandwidth: float = setting("Hz", POSITIVE, "tachometer ripple filter (first order)", default=100.0)
    tach_noise: float = setting("V", NONNEGATIVE, "tachometer noise and ripple (rms per sample)", default=5.0e-3)
    gauge_factor: float = setting("1", POSITIVE, "strain-gauge factor", default=2.1)
    bridge_excitation: float = setting("V", POSITIVE, "half-bridge excitation voltage", default=5.0)
    strain_amplifier_gain: float = setting("V/V", POSITIVE, "bridge amplifier gain", default=2000.0)
    strain_bandwidth: float = setting("Hz", POSITIVE, "bridge amplifier bandwidth (first order)", default=100.0)
    strain_noise: float = setting("V", NONNEGATIVE, "bridge amplifier output noise (rms per sample)", default=2.0e-3)
    accel_gain: float = setting(
        "V/m", POSITIVE, "tip accelerometer chain (charge amp + double integrator) per metre", default=200.0
    )
    accel_highpass: float = setting("Hz", POSITIVE, "charge-amplifier high-pass corner", default=0.1)
    accel_integrator_corner: float = setting("Hz", POSITIVE, "corner of each leaky integrator", default=0.1)
    accel_noise: float = setting("V", NONNEGATIVE, "accelerometer chain output noise (rms per sample)", default=5.0e-3)
    adc_bits: int = setting("bit", BITS, "AD converter resolution", default=12)
    adc_range: float = setting("V", POSITIVE, "AD converter input range +/-", default=10.0)
    dac_bits: int = setting("bit", BITS, "DA converter resolution", default=12)
    dac_range: float = setting("V", POSITIVE, "DA converter output range +/-", default=10.0)
    antialias_order: int = setting(
        "1", Check(low=0, high=4, integer=True),
        "anti-alias filter of every channel: number of identical real poles (0: none)", default=2,
    )
    antialias_corner: float | None = setting(
        "Hz", POSITIVE, "anti-alias -3 dB frequency (absent: antialias_corner_ratio x the channel's Nyquist)",
        optional=True,
    )
    antialias_corner_ratio: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True),
        "anti-alias -3 dB frequency as a fraction of the Nyquist frequency of the channel's sampling",
        default=0.4,
    )


@dataclass(frozen=True)
class Servo:
    """The sampled PID position servo of the joint (the paper's servo, Section 3.2)."""

    bandwidth: float = setting("rad/s", POSITIVE, "position-loop bandwidth (double closed-loop pole)", default=100.0)
    integral_rate: float = setting("rad/s", POSITIVE, "closed-loop pole of the integral action", default=3.0)
    max_bandwidth_sampling: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True), "cap on bandwidth * Ts", default=0.3
    )
    velocity_feedforward: float = setting(
        "1", FRACTION, "velocity feed-forward, fraction of the model value", default=1.0
    )
    acceleration_feedforward: float = setting(
        "1", FRACTION, "acceleration feed-forward, fraction of the model value", default=1.0
    )
    acceleration_limit: float = setting("rad/s^2", POSITIVE, "limit on the joint acceleration demand", default=100.0)
    sample_time: float | None = setting(
        "s", POSITIVE, "servo sample time, Ts/k (absent: the controller's Ts)", optional=True
    )


@dataclass(frozen=True)
class Disturbance:
    """Default sizes and timing of the excitations."""

    pluck_deflection: float = setting("m", Check(), "initial tip deflection of a pluck", default=0.02)
    doublet_amplitude: float = setting("rad", Check(), "joint-reference doublet amplitude", default=0.05)
    tip_force: float = setting("N", Check(), "tip-force doublet amplitude", default=1.0)
    pulse_width: float = setting("s", POSITIVE, "width of each half of a doublet", default=0.2)
    start: float = setting("s", NONNEGATIVE, "start time of a doublet", default=0.1)


@dataclass(frozen=True)
class Estimator:
    """Modal-coordinate estimators of the digital controller."""

    accel_process_noise: float = setting(
        "rad/s^2", POSITIVE, "Kalman: rms joint-acceleration error of the servo per sample", default=2.0
    )
    force_process_noise: float = setting("N", POSITIVE, "Kalman: rms unknown tip force per sample", default=0.05)
    chain_process_noise: float = setting(
        "m/s^2", POSITIVE, "Kalman: rms acceleration seen by the accelerometer chain alone, per sample", default=0.05
    )
    derivative_bandwidth: float = setting(
        "rad/s", POSITIVE, "static/least-squares: bandwidth of the modal-rate derivative", default=100.0
    )
    static_gauge: int = setting("1", GAUGE_INDEX, "static estimator: gauge used (1..3 = L/4, L/2, 3L/4)", default=1)


@dataclass(frozen=True)
class Simulation:
    """Numerical options of the closed-loop simulation."""

    max_step: float = setting("s", POSITIVE, "largest plant integration substep", default=5.0e-4)
    step_frequency_ratio: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True), "substep * highest modal frequency at most", default=0.5
    )
    ideal_step_frequency_ratio: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True),
        "continuous ideal loop: RK4 substep * fastest closed-loop eigenvalue at most", default=0.1,
    )
    coulomb_velocity: float = setting("rad/s", POSITIVE, "Coulomb friction smoothing velocity (tanh)", default=1.0e-3)
    singular_cos: float = setting(
        "1", Check(low=0.0, high=1.0, low_open=True, high_open=True),
        "|cos q_r| below which M_rf counts as singular (Eq. 28)", default=0.05,
    )
    max_tip_deflection_ratio: float = setting(
        "1", POSITIVE, "|w_tip| / L_f above which a run counts as diverged", default=0.5
    )
    max_joint_rate: float = setting("rad/s", POSITIVE, "|dq_r| above which a run counts as diverged", default=100.0)


@dataclass(frozen=True)
class Mpc:
    """Model predictive control settings: the one definition (``settings`` of :class:`fsms_design.mpc.MpcDescription`).

    Absent optional keys are derived by the MPC description: rate and acceleration limits
    from the motor, the effort weight from ``damping_target``, the reference deflection as
    1 % of the beam length.
    """

    horizon: int = setting("1", Check(low=1, high=2000, integer=True), "prediction horizon N [samples]", default=50)
    sample_time: float = setting("s", Check(low=0.0, high=1.0, low_open=True), "MPC sample time (rounded up to a "
                            "multiple of the loop's)", default=0.01)
    joint_limit: float = setting("rad", Check(low=0.0, high=math.pi / 2, low_open=True, high_open=True),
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
        """Plain nested dict of every value that is set (TOML-able; a derived ``I`` is omitted)."""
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
        """One row per key: section, key, value, unit, description and assumption (or None)."""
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
        """A copy with some values replaced, validated like a file (e.g. ``link={"mass": 1}``)."""
        data = self.to_dict()
        assumptions = dict(self.assumptions)
        _merge(data, sections, assumptions)
        return build_rig(data, name=self.name, assumptions=assumptions)


# --------------------------------------------------------------------------- loading
def check_value(key: str, raw: Any, check: Check | Choice, unit: str) -> float | int | str:
    """Type- and range-check one scalar against a :class:`Check` (or a name against a :class:`Choice`).

    The one check every entry point uses.

    Raises
    ------
    ConfigError
        Naming ``key``, the value and what was expected (with the unit).
    """
    if isinstance(check, Choice):
        if not isinstance(raw, str) or not check.ok(raw):
            raise ConfigError(key, raw, check.describe())
        return raw
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise ConfigError(key, raw, f"{check.describe()} [{unit}]")
    if check.integer:
        if isinstance(raw, float) and not raw.is_integer():
            raise ConfigError(key, raw, f"{check.describe()} [{unit}]")
        v: float | int = int(raw)
    else:
        v = float(raw)
        if not math.isfinite(v):
            raise ConfigError(key, raw, f"{check.describe()} [{unit}]")
    if not check.ok(v):
        raise ConfigError(key, raw, f"{check.describe()} [{unit}]")
    return v


def build_section(sec: str, cls: type, data: Mapping[str, Any]) -> Any:
    """Build the section dataclass ``cls`` from ``data``, checking every key by its field metadata."""
    if not isinstance(data, Mapping):
        raise ConfigError(sec, data, f"a table [{sec}]")
    known = {f.name: f for f in fields(cls)}
    for k in data:
        if k not in known:
            raise ConfigError(f"{sec}.{k}", data[k], f"one of the keys {sorted(known)} (unknown key)")
    kwargs: dict[str, Any] = {}
    for name, f in known.items():
        key = f"{sec}.{name}"
        if name not in data:
            if f.metadata["optional"] or f.default is not MISSING:
                continue
            raise ConfigError(key, None, f"a value (required, {f.metadata['doc']})")
        raw = data[name]
        check: Check | Choice = f.metadata["check"]
        unit = f.metadata["unit"]
        if name == "damping_ratio":
            items = raw if isinstance(raw, list) else [raw]
            if not 1 <= len(items) <= MAX_MODES:
                raise ConfigError(key, raw, f"one number or a list of 1..{MAX_MODES} numbers in [0, 1)")
            kwargs[name] = tuple(float(check_value(key, x, check, unit)) for x in items)
        else:
            kwargs[name] = check_value(key, raw, check, unit)
    return cls(**kwargs)


def build_rig(
    data: Mapping[str, Any], *, name: str = "custom", assumptions: Mapping[str, str] | None = None
) -> Rig:
    """Build and validate a :class:`Rig` from a nested mapping (as read from TOML).

    Raises
    ------
    ConfigError
        On the first unknown key, wrong type or out-of-range value.
    """
    for sec in data:
        if sec not in SECTIONS:
            raise ConfigError(sec, data[sec], f"one of the sections {sorted(SECTIONS)} (unknown section)")
    parts = {sec: build_section(sec, cls, data.get(sec, {})) for sec, cls in SECTIONS.items()}
    return Rig(**parts, name=name, assumptions=FrozenMap(assumptions))


def _read_toml_text(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", source, f"valid TOML ({exc})") from None


def _preset_data(preset: str) -> tuple[dict[str, Any], dict[str, str]]:
    if preset not in PRESETS:
        raise ConfigError("config", preset, f"a preset name {list(PRESETS)} or an existing TOML file")
    text = resources.files("fsms_design.presets").joinpath(f"{preset}.toml").read_text("utf-8")
    data = _read_toml_text(text, preset)
    assumptions = data.pop("assumptions", {})
    return data, dict(assumptions)


def _merge(base: dict[str, Any], over: Mapping[str, Any], assumptions: dict[str, str]) -> None:
    for sec, vals in over.items():
        if sec not in SECTIONS:
            raise ConfigError(sec, vals, f"one of the sections {sorted(SECTIONS)} (unknown section)")
        if not isinstance(vals, Mapping):
            raise ConfigError(sec, vals, f"a table [{sec}]")
        tgt = base.setdefault(sec, {})
        for k, v in vals.items():
            tgt[k] = v
            assumptions.pop(f"{sec}.{k}", None)


def load_rig(spec: str | Path | None = None, *, modes: int | None = None) -> Rig:
    """Load a rig from a preset name or a TOML file.

    Parameters
    ----------
    spec
        ``None`` (the default preset), a preset name, or a path to a TOML file that
        overrides any subset of its ``base`` preset (default ``unitau``).
    modes
        If given, overrides ``model.modes`` (validated to 1..12).

    Returns
    -------
    Rig
        The validated rig, with the assumptions still in force.
    """
    spec = DEFAULT_PRESET if spec is None else str(spec)
    if spec in PRESETS:
        data, assumptions = _preset_data(spec)
        name = spec
    else:
        path = Path(spec)
        if not path.is_file():
            raise ConfigError("config", spec, f"a preset name {list(PRESETS)} or an existing TOML file")
        try:
            text = path.read_text("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError("config", spec, f"a readable UTF-8 TOML file ({exc})") from None
        user = _read_toml_text(text, spec)
        base = user.pop("base", DEFAULT_PRESET)
        if not isinstance(base, str) or base not in PRESETS:
            raise ConfigError("base", base, f"one of the presets {list(PRESETS)}")
        if "assumptions" in user:
            raise ConfigError("assumptions", user["assumptions"], "no [assumptions] table in a user file")
        data, assumptions = _preset_data(base)
        data = copy.deepcopy(data)
        _merge(data, user, assumptions)
        name = str(path)
    if modes is not None:
        data.setdefault("model", {})["modes"] = modes
        assumptions.pop("model.modes", None)
    return build_rig(data, name=name, assumptions=assumptions)


def check_modes(n: object, key: str = "modes") -> int:
    """Validate a mode count (1..12) given on the command line or in code."""
    return int(check_value(key, n, MODE_COUNT, "1"))
