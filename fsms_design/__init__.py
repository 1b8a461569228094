"""fsms-design: optimisation-based vibration-control design for flexible-structure-mounted manipulators.

The top-level API (:mod:`fsms_design.api`), loaded on first use so that the command line
starts without python-control and the simulator::

    import fsms_design as fd
    rig = fd.load_rig("unitau", link={"mass": 0.5})
    model = fd.Model(rig, modes=2)
    design = fd.tune(model, "lqr", zeta=0.05)
    sim = fd.simulate(design, duration=10.0)
    fig = sim.plot()

Module map
----------
Data flows one way, each stage a module (or package) named after it; no import runs back up.
Where to look for each concept (one place each):

=========================  ==========================================================================
``checks``                 the one validation mechanism (field metadata, ranges, work caps): "where are
                           the rig values checked"; :class:`~fsms_design.errors.InputError` is its error
``config/``                the rig: TOML schema as frozen dataclasses (``schema``), presets and files
                           (``loading``, :func:`~fsms_design.config.load_rig`)
``status``                 the one outcome vocabulary (``Status``, ``Verdict``) of every result
``numerics``               the ZOH, ETDRK4/RK4, the substep rule, the pluck shape, the Riccati solver
``modes``, ``model``       assumed modes (Eq. 2) and the nonlinear Lagrange model (Eqs. 3-20)
``linearize``, ``modal``   the labelled ``LinearModel``; modal analysis and *the* rule for "mode k"
``audit``                  the parameter audit (``check-params``)
``design/``                gain synthesis: imsc, place, lqr, lmi and the loop-aware optimiser
``mpc/``                   MPC: description from ``config.Mpc``, scaling, limits, weights, soft rows,
                           dense (DAQP) and sparse (OSQP) QPs, LTV and NMPC
``plant``, ``sensors``     the truth plant (more modes than the design) and the physical sensor chain
``estimator``              static, least-squares and Kalman estimators
``controller``             vibration laws (``u = -K x``, Eq. 28), reference generator, PID servo
``sim/``                   the sampled-data loop: spec, loops, code generation, caches, CVODES, result
``prediction``             the exact linear prediction of the whole sampled loop
``decay``                  a free decay measured: "where is ζ fitted from a decay"
``analysis``               the closed-loop metrics of a run (settling, peaks, saturation, damping)
``robustness``             Monte Carlo over the rig's uncertainty
``gains``                  gains files (``tune --out``) and their re-derivation (``regress``)
``studies/``, ``report/``  study runner, cache keys and kinds; HTML/PDF reports (``plots/``: figures)
``bench/``                 benchmarks against the peer tools
``api``                    the notebook-friendly API below; ``cli``, ``commands/`` the command line
``io``, ``frozen``         the one output writer; immutable containers of results
=========================  ==========================================================================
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
