"""fsms-design: optimisation-based vibration-control design for flexible-structure-mounted manipulators.

The top-level API (:mod:`fsms_design.api`), loaded on first use so that the command line
starts without python-control and the simulator::

    import fsms_design as fd
    rig = fd.load_rig("unitau", link={"mass": 0.5})
    model = fd.Model(rig, modes=2)
    design = fd.tune(model, "lqr", zeta=0.05)
    sim = fd.simulate(design, duration=10.0)
    fig = sim.plot()
"""

from __future__ import annotations

__version__ = "0.1.0"

import importlib
from typing import Any

from .config import Rig
from .errors import ConfigError, DesignError, FsmsError, InputError

#: Names served by :mod:`fsms_design.api` (imported when one is first used).
_API = ("CONTROLLERS", "DESIGN_CONTROLLERS", "Design", "Model", "Simulation", "StudyOutcome", "list_studies",
        "load_rig", "predict", "run_study", "simulate", "tune")

__all__ = ["ConfigError", "DesignError", "FsmsError", "InputError", "Rig", "__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        value = getattr(importlib.import_module(".api", __name__), name)
        globals()[name] = value  # later look-ups are plain attribute reads
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
