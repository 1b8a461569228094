"""Rig configuration: the TOML schema (docs: configuration schema) loaded into frozen, validated dataclasses.

A configuration is a preset shipped with the package (``unitau``, ``paper-table1``) or a
TOML file.  A file overrides any subset of a preset: it starts from ``unitau`` unless it
names another with a top-level ``base = "paper-table1"``.

Every value is checked when the dataclasses are built (by :mod:`fsms_design.checks`): unknown
keys, wrong types, NaN/inf and values outside each key's physical range raise
:class:`~fsms_design.errors.ConfigError`, whose one-line message names the key, the value and
the valid range.  The ranges keep every derived quantity finite; what needs more than one key
(damping ratios per mode, the tip-mass ratio, the first locked mode) is checked on the whole rig.

Preset files mark each value the paper does not give in an ``[assumptions]`` table
(``"section.key" = "reason"``); a value a user file overrides is no longer an assumption.
"""

from __future__ import annotations

from .loading import build_rig, build_section, load_rig
from .schema import (
    DEFAULT_PRESET,
    FIRST_MODE,
    HORIZON,
    JOINT_LIMIT,
    MAX_MODES,
    MAX_TIP_MASS_RATIO,
    MIN_JOINT_LIMIT,
    PRESETS,
    SECTIONS,
    Beam,
    Check,
    Control,
    Disturbance,
    Estimator,
    Link,
    Model,
    Motor,
    Mpc,
    Rig,
    Sensors,
    Servo,
    Simulation,
    check_fields,
    check_modes,
    first_mode_estimate,
    setting,
)

__all__ = [
    "DEFAULT_PRESET", "FIRST_MODE", "HORIZON", "JOINT_LIMIT", "MAX_MODES", "MAX_TIP_MASS_RATIO", "MIN_JOINT_LIMIT",
    "PRESETS", "SECTIONS", "Beam", "Check", "Control", "Disturbance", "Estimator", "Link", "Model", "Motor", "Mpc",
    "Rig", "Sensors", "Servo", "Simulation", "build_rig", "build_section", "check_fields", "check_modes",
    "first_mode_estimate", "load_rig", "setting",
]
