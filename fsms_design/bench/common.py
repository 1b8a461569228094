"""Small helpers shared by the benchmark modules."""

from __future__ import annotations

from typing import Any

from ..config import Rig, load_rig


def resolve_rig(config: Any) -> Rig:
    """A :class:`~fsms_design.config.Rig` as given, else ``load_rig(config)`` (preset name, file or ``None``)."""
    return config if isinstance(config, Rig) else load_rig(config)
