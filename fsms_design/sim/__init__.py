"""Sampled-data nonlinear closed-loop simulation of the FSMS rig, with a compiled fast path.

:func:`simulate` runs a :class:`SimulationSpec` and returns a :class:`SimulationResult`:

- the **realistic loop** (``ideal=False``): sensors with seeded noise and AD conversion, the
  estimator, the vibration law, the reference generator, the PID servo, DA conversion, the
  amplifier and the plant (motor, friction, tip force, analog filters), every sample;
- the **ideal loop** (``ideal=True``): ideal sensors and a perfect acceleration servo.  With a
  law that has a CasADi form the closed loop is continuous in time (fixed-step RK4, compiled,
  or CVODES with ``ideal_integrator="cvodes"``); any other law, such as an MPC controller, is
  sampled with its demand held, from the disturbance's or an explicit ``initial_state``.

The package, one stage per module:

- :mod:`.spec` — :class:`SimulationSpec`, what to simulate, checked when built;
- :mod:`.loops` — the loops, each sample one CasADi function ``F(carry, input, p)``;
- :mod:`.codegen` — ``F`` as C with a C sample loop, compiled and cached on disk
  (:func:`compile_function`, :class:`LoopRunner`; CasADi's VM without a compiler);
- :mod:`.cache` — the in-memory caches of built functions and loaded libraries;
- :mod:`.cvodes` — the continuous ideal loop integrated by CVODES;
- :mod:`.fold` — the substeps of a sample as a loop in the generated code (bounded code size);
- :mod:`.result` — :class:`SimulationResult`, its CSV/NPZ output, the divergence scan;
- :mod:`.run` — :func:`simulate`, :func:`build_loop` and :func:`check_work` (the work caps);
- :mod:`.verdict` — the run's verdict from its end, its measurement and the loop prediction.

Every run is bounded before it starts: at most :data:`~fsms_design.checks.MAX_SAMPLES`
samples (checked when the spec is built), :data:`~fsms_design.checks.MAX_SUBSTEPS` plant
substeps per sample and :data:`~fsms_design.checks.MAX_STEPS` in all (:func:`check_work`);
a sample function whose C source would exceed :data:`~fsms_design.sim.codegen.MAX_SOURCE_BYTES`
runs in CasADi's VM instead of being compiled.
"""

from __future__ import annotations

from .cache import (
    FUNCTION_CACHE_SIZE,
    LIBRARY_CACHE_SIZE,
    LruCache,
    clear_function_cache,
    function_cache_info,
    law_structure_key,
)
from .codegen import LoopRunner, cache_dir, compile_function
from .cvodes import CVODES_CHUNK, CVODES_OPTIONS
from .loops import IdealContinuousLoop, IdealSampledLoop, RealisticLoop, ideal_sample_step, servo_rate
from .result import EFFORT_CHANNELS, SimulationResult
from .run import build_loop, check_work, simulate
from .spec import BACKENDS, IDEAL_INTEGRATORS, MAX_DURATION, SimulationSpec

__all__ = [
    "BACKENDS", "CVODES_CHUNK", "CVODES_OPTIONS", "EFFORT_CHANNELS", "FUNCTION_CACHE_SIZE", "IDEAL_INTEGRATORS",
    "LIBRARY_CACHE_SIZE", "MAX_DURATION", "IdealContinuousLoop", "IdealSampledLoop", "LoopRunner", "LruCache",
    "RealisticLoop", "SimulationResult", "SimulationSpec", "build_loop", "cache_dir", "check_work",
    "clear_function_cache",
    "compile_function", "function_cache_info", "ideal_sample_step", "law_structure_key", "servo_rate", "simulate",
]
