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

# Re-exported without ``__all__``: the reference documents each class once, on its own module's page.
from .loading import build_rig as build_rig
from .loading import build_section as build_section
from .loading import load_rig as load_rig
from .schema import DEFAULT_PRESET as DEFAULT_PRESET
from .schema import FIRST_MODE as FIRST_MODE
from .schema import HORIZON as HORIZON
from .schema import JOINT_LIMIT as JOINT_LIMIT
from .schema import MAX_MODES as MAX_MODES
from .schema import MAX_TIP_MASS_RATIO as MAX_TIP_MASS_RATIO
from .schema import MIN_JOINT_LIMIT as MIN_JOINT_LIMIT
from .schema import PRESETS as PRESETS
from .schema import SECTIONS as SECTIONS
from .schema import Beam as Beam
from .schema import Check as Check
from .schema import Control as Control
from .schema import Disturbance as Disturbance
from .schema import Estimator as Estimator
from .schema import Link as Link
from .schema import Model as Model
from .schema import Motor as Motor
from .schema import Mpc as Mpc
from .schema import Rig as Rig
from .schema import Sensors as Sensors
from .schema import Servo as Servo
from .schema import Simulation as Simulation
from .schema import check_fields as check_fields
from .schema import check_modes as check_modes
from .schema import first_mode_estimate as first_mode_estimate
from .schema import setting as setting
