"""Loading a rig: presets and TOML files merged and validated into a :class:`~fsms_design.config.Rig`.

A file overrides any subset of a preset (``unitau`` unless it names another with a top-level
``base = "paper-table1"``); each key is checked by its field metadata and the whole rig by the
checks that need more than one key.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import MISSING, fields
from importlib import resources
from pathlib import Path
from typing import Any

from ..checks import check_fields as check_fields  # the mechanism, re-exported for the descriptions
from ..checks import check_modes as check_modes
from ..checks import (
    check_value,
    read_toml,
)
from ..errors import ConfigError
from ..frozen import FrozenMap
from .schema import (
    DEFAULT_PRESET,
    FIRST_MODE,
    MAX_TIP_MASS_RATIO,
    PRESETS,
    SECTIONS,
    Rig,
    _first_mode_error,
    first_mode_estimate,
)


def build_section(sec: str, cls: type, data: Mapping[str, Any]) -> Any:
    """Build the section dataclass ``cls`` from ``data``, checking every key by its field metadata.

    Parameters
    ----------
    sec : str
        The section's name, the prefix of every key in an error (``"beam"``).
    cls : type
        The section's dataclass (a value of :data:`SECTIONS`).
    data : mapping
        The section's table as read from TOML.

    Returns
    -------
    object
        An instance of ``cls``; keys absent from ``data`` take the dataclass defaults.

    Raises
    ------
    ConfigError
        On an unknown key, a missing required key, a wrong type or a value out of range.
    """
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
        kwargs[name] = check_value(key, data[name], f.metadata["check"], f.metadata["unit"])
    return cls(**kwargs)


def build_rig(
    data: Mapping[str, Any], *, name: str = "custom", assumptions: Mapping[str, str] | None = None
) -> Rig:
    """Build and validate a :class:`Rig` from a nested mapping (as read from TOML).

    Parameters
    ----------
    data : mapping
        ``section -> {key: value}``, every section of :data:`SECTIONS` optional.
    name : str, optional
        Where the rig came from (a preset name or a file path).
    assumptions : mapping, optional
        ``"section.key" -> reason`` of the values that are assumptions.

    Returns
    -------
    Rig
        The validated rig.

    Raises
    ------
    ConfigError
        On the first unknown key, wrong type or out-of-range value.
    """
    for sec in data:
        if sec not in SECTIONS:
            raise ConfigError(sec, data[sec], f"one of the sections {sorted(SECTIONS)} (unknown section)")
    parts = {sec: build_section(sec, cls, data.get(sec, {})) for sec, cls in SECTIONS.items()}
    rig = Rig(**parts, name=name, assumptions=FrozenMap(assumptions))
    _check_rig(rig)
    return rig


def _check_rig(rig: Rig) -> None:
    """The checks that need more than one key: damping ratios per mode, tip-mass ratio, first mode."""
    rig.beam.damping_ratios(rig.model.modes)  # a list must cover the modes the rig's model uses
    b = rig.beam
    beam_mass = b.mass_per_length * b.length
    mu = rig.tip_mass / beam_mass
    if mu > MAX_TIP_MASS_RATIO:
        key, value = ("link.mass", rig.link.mass) if rig.link.mass >= rig.link.hub_mass else \
            ("link.hub_mass", rig.link.hub_mass)
        raise ConfigError(key, value, f"a tip mass link.mass + link.hub_mass <= {MAX_TIP_MASS_RATIO:g} times the "
                                      f"beam's mass beam.mass_per_length * beam.length = {beam_mass:.4g} kg (tip-mass "
                                      f"ratio {mu:.3g}; beyond it the beam's mass matrix is too ill-conditioned)")
    w1 = first_mode_estimate(b, rig.tip_mass)
    if not FIRST_MODE.ok(w1):
        raise _first_mode_error(b, rig.tip_mass, w1)


def _preset_data(preset: str) -> tuple[dict[str, Any], dict[str, str]]:
    if preset not in PRESETS:
        raise ConfigError("config", preset, f"a preset name {list(PRESETS)} or an existing TOML file")
    text = resources.files("fsms_design.presets").joinpath(f"{preset}.toml").read_text("utf-8")
    data = read_toml(text, preset)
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

    Raises
    ------
    ConfigError
        On an unknown preset or a missing file, invalid TOML, an unknown key or a value
        out of range (one line naming the key, the value and what was expected).

    Examples
    --------
    >>> from fsms_design.config import load_rig
    >>> rig = load_rig("unitau", modes=2)
    >>> rig.model.modes, rig.link.mass
    (2, 0.45)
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
        user = read_toml(text, spec)
        base = user.pop("base", DEFAULT_PRESET)
        if not isinstance(base, str) or base not in PRESETS:
            raise ConfigError("base", base, f"one of the presets {list(PRESETS)}")
        if "assumptions" in user:
            raise ConfigError("assumptions", user["assumptions"],
                              "no [assumptions] table in a user file (it overrides a preset: `base = \"unitau\"` "
                              "and only the keys it changes; the preset's assumptions of the others are kept)")
        data, assumptions = _preset_data(base)
        data = copy.deepcopy(data)
        _merge(data, user, assumptions)
        name = str(path)
    if modes is not None:
        data.setdefault("model", {})["modes"] = modes
        assumptions.pop("model.modes", None)
    return build_rig(data, name=name, assumptions=assumptions)
