"""Running a simulation: choose the loop and the backend, build (or reuse) its function, run, assemble."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_step_count
from ..controller import VibrationLaw, is_symbolic
from ..errors import ConfigError, InputError
from ..progress import progress_bar
from ..status import Status
from .cache import cached, law_structure_key
from .codegen import LoopRunner, compile_enabled, compile_function
from .cvodes import run_cvodes
from .loops import IdealContinuousLoop, IdealSampledLoop, RealisticLoop, _Loop, law_parameters
from .result import SimulationResult, assemble
from .spec import SimulationSpec

Array = NDArray[np.float64]
#: Plant substeps per call of a compiled or VM run (about 0.3 s of compiled work at 3 us each):
#: the progress bar moves and a Ctrl-C is answered between calls.
CHUNK_SUBSTEPS = 100_000


def build_loop(spec: SimulationSpec) -> _Loop:
    """The loop of a spec: realistic, ideal continuous (RK4, CasADi laws) or ideal sampled.

    Parameters
    ----------
    spec : SimulationSpec
        What to simulate.

    Returns
    -------
    RealisticLoop or IdealContinuousLoop or IdealSampledLoop
        The loop, not yet run (its sample function is built on first use).
    """
    if not spec.ideal:
        return RealisticLoop(spec)
    if spec.continuous and is_symbolic(spec.law) and spec.backend != "python":
        return IdealContinuousLoop(spec)
    return IdealSampledLoop(spec)


def check_work(spec: SimulationSpec, loop: _Loop | None = None, *, duration_key: str = "duration",
               sample_time_key: str = "sample_time", error: type[ConfigError | InputError] = ConfigError) -> int:
    """Refuse a run beyond the work caps before anything runs; the plant substeps it will take.

    The samples are capped when the spec is built (:data:`~fsms_design.checks.MAX_SAMPLES`);
    here the loop's substeps per sample (:data:`~fsms_design.checks.MAX_SUBSTEPS`) and in all
    (:data:`~fsms_design.checks.MAX_STEPS`).  The generated code is bounded separately
    (:data:`~fsms_design.sim.codegen.MAX_SOURCE_BYTES`: a larger function runs in the VM).
    The error names ``duration_key`` or ``sample_time_key`` (flags on the command line).

    Parameters
    ----------
    spec : SimulationSpec
        What to simulate.
    loop : optional
        The spec's loop if already built (:func:`build_loop`).
    duration_key, sample_time_key : str, optional
        The names the error gives the duration and the sample time.
    error : type, optional
        :class:`~fsms_design.errors.ConfigError` (a description) or
        :class:`~fsms_design.errors.InputError` (a flag).

    Returns
    -------
    int
        The plant substeps the run will take (0 for the adaptive CVODES path).

    Raises
    ------
    ConfigError or InputError
        Too many substeps per sample or in all, naming the key to change and what fits.
    """
    if _uses_cvodes(spec):
        return 0  # adaptive steps, bounded by CVODES' own step limit per sample
    loop = build_loop(spec) if loop is None else loop
    return check_step_count(float(spec.duration), float(spec.sample_time), loop.substeps(), loop.substep_reason(),
                            duration_key=duration_key, sample_time_key=sample_time_key, error=error)


def simulate(spec: SimulationSpec, *, progress: bool | Callable[[int], object] = False) -> SimulationResult:
    """Run a closed-loop simulation.

    Parameters
    ----------
    spec
        What to simulate (:class:`~fsms_design.sim.spec.SimulationSpec`).
    progress
        Show a progress bar of the samples on stderr (the command line sets it on a terminal), or a
        callable called with the number of samples done since its last call.

    Returns
    -------
    SimulationResult
        Labelled samples up to the end or to the first bad sample, with the
        :class:`~fsms_design.status.Status`.

    Raises
    ------
    InputError
        A ``compiled`` or ``casadi`` backend asked for a law without a CasADi form.
    ConfigError
        The run needs more plant substeps than the caps allow (:func:`check_work`).
    """
    started = time.perf_counter()
    if _uses_cvodes(spec):
        data, names, units, status, message, info = run_cvodes(spec)
        info["run_s"] = time.perf_counter() - started
        return assemble(spec, data, names, units, status, message, "cvodes", info)
    loop = build_loop(spec)
    check_work(spec, loop)
    info = _loop_info(loop)
    backend = _backend(spec)
    p = np.r_[law_parameters(spec.law), spec.disturbance.amplitude]
    status: Status | None = None
    message = ""
    with progress_bar(spec.n_samples, "simulate", "sample", enabled=bool(progress) and not callable(progress)) as bar:
        update = progress if callable(progress) else bar.update
        if backend == "python":
            rows, status, message = _run_python(loop, spec.law, p, info, update)
        else:
            rows, backend = _run_function(loop, spec.law, p, backend, info, update)
    info["wall_s"] = time.perf_counter() - started
    return assemble(spec, rows, loop.out_names, loop.out_units, status, message, backend, info,
                    effort=loop.reports_effort)


def _chunk(loop: _Loop) -> int:
    """Samples per call of a compiled or VM run: about :data:`CHUNK_SUBSTEPS` substeps (progress, Ctrl-C)."""
    return max(1, CHUNK_SUBSTEPS // max(1, loop.substeps()))


def _uses_cvodes(spec: SimulationSpec) -> bool:
    """Whether the spec asks for the continuous ideal loop integrated by CVODES."""
    return (spec.ideal and spec.continuous and is_symbolic(spec.law) and spec.backend != "python"
            and spec.ideal_integrator == "cvodes")


def _backend(spec: SimulationSpec) -> str:
    """The backend to use: ``auto`` resolved (compiled for CasADi laws unless ``FSMS_DESIGN_COMPILE=0``, then
    CasADi's VM; python for the others), impossible requests refused."""
    symbolic = is_symbolic(spec.law)
    backend = spec.backend
    if backend == "auto":  # resolved here, so a library loaded earlier in this process is not reused when switched off
        backend = ("compiled" if compile_enabled() else "casadi") if symbolic else "python"
    if backend in ("compiled", "casadi") and not symbolic:
        raise InputError(f"backend = {backend!r}: the law {type(spec.law).__name__} has no CasADi form; use 'python'")
    return backend


def _loop_info(loop: _Loop) -> dict[str, Any]:
    """The loop's numbers for the result's ``info``: substeps, sample time, integrator, servo, estimator."""
    info: dict[str, Any] = {"substeps": loop.substeps(), "sample_time_s": loop.ts}
    if isinstance(loop, IdealContinuousLoop):
        info["integrator"] = "rk4"
    if isinstance(loop, RealisticLoop):
        info["servo"] = {**loop.servo.to_json(), "sample_time_s": loop.ts_servo}
        info["estimator_spectral_radius"] = loop.estimator.spectral_radius
    return info


def _run_python(loop: _Loop, law: VibrationLaw, p: Array, info: dict[str, Any],
                progress: Callable[[int], object] | None = None) -> tuple[Array, Status | None, str]:
    """The plain Python sample loop over the (cached) split functions; build and run times go to ``info``."""
    t0 = time.perf_counter()
    functions, info["function_cache"] = cached(("split", loop.structure_key()), lambda: loop.split_functions)
    info["build_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    rows, status, message = loop.run_python(law, p, functions, progress)
    info["run_s"] = time.perf_counter() - t1
    return rows, status, message


def _run_function(loop: _Loop, law: VibrationLaw, p: Array, backend: str, info: dict[str, Any],
                  progress: Callable[[int], object] | None = None) -> tuple[Array, str]:
    """The whole sample function, compiled or in CasADi's VM (cached); the rows and the backend that ran."""
    t0 = time.perf_counter()
    law_key = law_structure_key(law)
    key = None if law_key is None else ("full", loop.structure_key(), law_key, backend)

    def build() -> LoopRunner:
        f = loop.full(law)
        if backend != "compiled":
            return LoopRunner(f, "casadi", "requested")
        return compile_function(f, insist=loop.spec.backend == "compiled")  # asked for by name: not the env's call

    runner, info["function_cache"] = cached(key, build, lambda r: r.backend == backend)
    info["compile_note"] = runner.note if info["function_cache"] != "hit" else \
        f"built earlier in this process ({runner.note or runner.backend})"
    info["build_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    rows = runner.run(loop.carry0(), loop.inputs(), p, _chunk(loop), progress)
    info["run_s"] = time.perf_counter() - t1
    return rows, runner.backend
