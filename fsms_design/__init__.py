"""fsms-design: optimisation-based vibration-control design for flexible-structure-mounted manipulators."""

from __future__ import annotations

__version__ = "0.1.0"

from .config import Rig, load_rig
from .errors import ConfigError, DesignError, FsmsError, InputError

__all__ = ["ConfigError", "DesignError", "FsmsError", "InputError", "Rig", "__version__", "load_rig"]
