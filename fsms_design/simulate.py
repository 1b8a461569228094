"""Sampled-data nonlinear closed-loop simulation of the FSMS rig, with a compiled fast path.

Realistic loop (``ideal=False``), every sample ``t_k = k Ts``:

1. the sensors (:mod:`~fsms_design.sensors`) are read: analog channel voltages plus
   seeded noise, AD conversion;
2. the estimator (:mod:`~fsms_design.estimator`) updates ``x̂_k``;
3. the vibration law gives the joint-acceleration demand (limited to
   ``servo.acceleration_limit``), the reference generator adds the joint doublet (if any)
   and the PID servo (:mod:`~fsms_design.controller`) computes the motor voltage;
4. DA conversion, amplifier saturation, zero-order hold;
5. the plant (:mod:`~fsms_design.plant`: mechanics of Eq. 14, motor, friction, tip force,
   analog sensor filters) is integrated over the sample with ``S`` substeps of
   exponential RK4 (exact on the stiff electrical pole and the filter poles).

Ideal loop (``ideal=True``): ideal sensors (``x̂ = x``) and a perfect acceleration servo
(``model.f_accel_dynamics``).  With a law that has a CasADi form the closed loop is
continuous in time: the law is evaluated at every stage of a fixed-step RK4 (compiled
like the realistic loop; the step resolves the fastest closed-loop eigenvalue, its error is
measured in the tests against DOP853 at rtol 1e-13) or, with ``ideal_integrator="cvodes"``,
integrated by CVODES (tolerances below).  Any other law (and the ``python`` backend) is
sampled with a zero-order hold on its demand.

One sample of either loop is a single CasADi SX function ``F(carry, input, p) ->
(carry', output)``; the seeded sensor noise of every sample is generated beforehand and
passed as an input matrix.  Laws with a CasADi form (:class:`~fsms_design.controller.LinearLaw`,
:class:`~fsms_design.controller.Eq28Law`) are part of ``F``.  ``F`` is code-generated to C,
a C loop over the samples is appended, and the file is compiled with the system C
compiler into a shared library (``casadi.external`` loads ``F``, ``ctypes`` the loop: a
``mapaccum`` over the external costs ~5 µs per sample in call overhead, the C loop
~0.5 µs in all for n = 3).  The library is cached under ``$FSMS_CACHE`` (default
``~/.cache/fsms-design``) by a hash of its source; the law's gains and the disturbance
amplitude are inputs ``p``, so a new gain or seed needs no new compilation.  Without a
working compiler the same ``F`` runs in CasADi's virtual machine (``mapaccum`` in chunks).
Any other law runs in a plain Python loop over the *same* function split at the law
(``F_pre``, ``F_post``), so both paths integrate, sense and estimate identically.

Building ``F`` (the SX graph, its C source and its hash) costs about as much as running
40 s of the ideal loop, so the built runners are kept in memory (:func:`function_cache_info`,
:func:`clear_function_cache`, at most :data:`FUNCTION_CACHE_SIZE`, least recently used
dropped) under a key of everything the graph depends on: the loop kind, the rig and ``n``,
``Ts``, the substeps, the disturbance's kind, width and start, ``q_r0``, the estimator
(realistic loop), the backend and the law's *structure* (:func:`law_structure_key`).  The
numbers that are inputs of ``F`` — the law's gains, the disturbance amplitude, the noise
(seed), the initial state — are not part of the key, so a new gain, amplitude or seed reuses
the built function and gives bit-identical results to a fresh build.  A law without a known
structure is built every time.  The CVODES loop and the split functions of the Python loop
are cached the same way.

A run never returns NaN silently: afterwards the outputs are scanned for non-finite
values, divergence (``|w_tip| > max_tip_deflection_ratio · L_f`` or
``|dq_r| > max_joint_rate``) and a singular ``M_rf`` (Eq. 28); the result stops at the
first bad sample with that :class:`Status` and keeps everything before it.
"""

from __future__ import annotations

import hashlib
import io as _io
import math
import os
import shutil
import subprocess
import tempfile
import threading
import time
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .controller import (
    Eq28Law,
    LinearLaw,
    SingularLawError,
    VibrationLaw,
    design_servo,
    is_symbolic,
    reference_step,
    servo_step,
    zero_law,
)
from .errors import InputError
from .estimator import ESTIMATORS, LinearEstimator, build_estimator
from .frozen import FrozenMap
from .io import write_atomic, write_text_atomic
from .model import FsmsModel, state_names, state_units
from .numerics import ExponentialRK4, substep_count
from .plant import DisturbanceSpec, Plant, disturbance_signals, initial_mechanical_state
from .sensors import CHANNELS, SensorSuite
from .status import Status

Array = NDArray[np.float64]
BACKENDS: tuple[str, ...] = ("auto", "compiled", "casadi", "python")
IDEAL_INTEGRATORS: tuple[str, ...] = ("rk4", "cvodes")
#: CVODES tolerances of the continuous ideal loop: relative 1e-10, absolute 1e-12 (the
#: modal coordinates are ~1e-3 m, the joint ~1e-2 rad); the tests check the result
#: against an independent DOP853 solution to 1e-7.
CVODES_OPTIONS: dict[str, Any] = {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 200000,
                                  "linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}
#: Samples per CVODES call in the continuous ideal loop (a failure keeps earlier chunks).
CVODES_CHUNK = 1000
MAX_DURATION = 3600.0
_FUNCTION_NAME = "fsms_sample"
_UNIT_SUFFIX = {"s": "s", "rad": "rad", "rad/s": "rad_s", "rad/s^2": "rad_s2", "m": "m", "m/s": "m_s",
                "m/s^2": "m_s2", "A": "a", "V": "v", "N": "n", "m/m": "m_m", "1": "1"}


# --------------------------------------------------------------------------- description
@dataclass(frozen=True, eq=False)
class SimulationSpec:
    """What to simulate.

    Parameters
    ----------
    model
        The FSMS model (rig and mode count).
    law
        The vibration law; ``None`` means none (the servo holds the joint).
    estimator
        One of :data:`~fsms_design.estimator.ESTIMATORS` (realistic loop only).
    disturbance
        The excitation (resolved against the rig's ``[disturbance]`` values).
    duration
        Simulated time [s]; the samples are ``t_k = k Ts`` for ``t_k <= duration``.
    sample_time
        ``Ts`` [s]; default ``rig.control.sample_time``.
    ideal
        Ideal sensors and a perfect acceleration servo.
    continuous
        With ``ideal`` and a law with a CasADi form: continuous-time closed loop (else sampled).
    ideal_integrator
        Continuous ideal loop: ``"rk4"`` (compiled fixed step) or ``"cvodes"`` (adaptive).
    seed
        Seed of the sensor noise.
    q_r0
        Initial joint angle and reference [rad].
    backend
        ``auto`` (compiled if possible), ``compiled``, ``casadi`` (CasADi virtual machine) or
        ``python`` (the plain sample loop; the ideal loop is then sampled with a zero-order hold).
    """

    model: FsmsModel
    law: VibrationLaw | None = None
    estimator: str = "kalman"
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    duration: float = 10.0
    sample_time: float | None = None
    ideal: bool = False
    continuous: bool = True
    ideal_integrator: str = "rk4"
    seed: int = 0
    q_r0: float = 0.0
    backend: str = "auto"

    def __post_init__(self) -> None:
        n = self.model.n
        if self.law is None:
            object.__setattr__(self, "law", zero_law(n))
        if int(getattr(self.law, "n_states", -1)) != 2 * n + 2:
            raise InputError(f"law with n_states = {getattr(self.law, 'n_states', None)!r}: expected {2 * n + 2}")
        if self.estimator not in ESTIMATORS:
            raise InputError(f"estimator = {self.estimator!r}: expected one of {list(ESTIMATORS)}")
        ts = self.model.rig.control.sample_time if self.sample_time is None else self.sample_time
        if not (isinstance(ts, int | float) and math.isfinite(ts) and 0 < ts <= 1.0):
            raise InputError(f"sample time = {ts!r}: expected a number in (0, 1] [s]")
        object.__setattr__(self, "sample_time", float(ts))
        d = self.duration
        if not (isinstance(d, int | float) and math.isfinite(d) and ts <= d <= MAX_DURATION):
            raise InputError(f"duration = {d!r}: expected a number in [{ts:g}, {MAX_DURATION:g}] [s]")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise InputError(f"seed = {self.seed!r}: expected an integer >= 0")
        if not math.isfinite(float(self.q_r0)):
            raise InputError(f"q_r0 = {self.q_r0!r}: expected a finite joint angle [rad]")
        if self.backend not in BACKENDS:
            raise InputError(f"backend = {self.backend!r}: expected one of {list(BACKENDS)}")
        if self.ideal_integrator not in IDEAL_INTEGRATORS:
            raise InputError(f"ideal integrator = {self.ideal_integrator!r}: expected one of {list(IDEAL_INTEGRATORS)}")
        object.__setattr__(self, "disturbance", self.disturbance.resolved(self.model))

    @property
    def n_samples(self) -> int:
        """Number of samples ``floor(duration / Ts) + 1``."""
        return math.floor(self.duration / self.sample_time + 1e-9) + 1


# --------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class SimulationResult:
    """An immutable simulation result.

    Attributes
    ----------
    status, message
        How the run ended, in words.
    data
        ``(n_time, n_channel)`` read-only array; column 0 is the time ``t`` [s].
    channels, units
        Column names and units.
    saturation
        Counts of samples (substeps for the current limit) at a limit.
    backend
        ``compiled``, ``casadi``, ``python`` or ``cvodes``.
    info
        Numbers of the run: substeps, servo gains, estimator, wall times [s].
    """

    status: Status
    message: str
    data: Array
    channels: tuple[str, ...]
    units: tuple[str, ...]
    saturation: Mapping[str, int]
    backend: str
    sample_time: float
    ideal: bool
    law: str
    estimator: str | None
    disturbance: DisturbanceSpec
    seed: int
    info: Mapping[str, Any]

    def __post_init__(self) -> None:
        arr = np.array(self.data, dtype=float)
        arr.setflags(write=False)
        object.__setattr__(self, "data", arr)
        # FrozenMap, not MappingProxyType: results must pickle (study workers return them).
        object.__setattr__(self, "saturation", FrozenMap(self.saturation))
        object.__setattr__(self, "info", FrozenMap(
            {k: FrozenMap(v) if isinstance(v, Mapping) else v for k, v in self.info.items()}))

    @property
    def t(self) -> Array:
        """Sample times [s]."""
        return self.data[:, 0]

    @property
    def n_time(self) -> int:
        """Number of samples kept."""
        return self.data.shape[0]

    @property
    def ok(self) -> bool:
        """Whether the run completed without a problem."""
        return self.status is Status.OK

    def column(self, name: str) -> Array:
        """The column ``name`` (read-only view)."""
        try:
            return self.data[:, self.channels.index(name)]
        except ValueError:
            raise KeyError(f"no channel {name!r}; channels: {list(self.channels)}") from None

    def has(self, name: str) -> bool:
        """Whether a channel exists."""
        return name in self.channels

    @property
    def column_names(self) -> tuple[str, ...]:
        """Channel names with a unit suffix, e.g. ``t_s``, ``tip_deflection_m``, ``voltage_v``."""
        return tuple(f"{c}_{_UNIT_SUFFIX.get(u, u.replace('/', '_'))}" for c, u in zip(self.channels, self.units,
                                                                                     strict=True))

    def to_csv(self) -> str:
        """CSV text: a header of :attr:`column_names`, one row per sample (17 significant digits)."""
        buf = _io.StringIO()
        np.savetxt(buf, self.data, delimiter=",", header=",".join(self.column_names), comments="", fmt="%.17g")
        return buf.getvalue()

    def write(self, out_dir: str | Path, stem: str = "simulation") -> dict[str, str]:
        """Write ``<stem>.csv`` and ``<stem>.npz`` atomically; returns their paths."""
        out = Path(out_dir)
        csv = write_text_atomic(out / f"{stem}.csv", self.to_csv())

        def npz(fh: Any) -> None:
            np.savez(fh, data=self.data, columns=np.array(self.column_names), channels=np.array(self.channels),
                     units=np.array(self.units), status=np.array(self.status.value))

        nz = write_atomic(out / f"{stem}.npz", npz)
        return {"csv": str(csv), "npz": str(nz)}


# --------------------------------------------------------------------------- compilation
def cache_dir() -> Path:
    """Where compiled sample functions are kept: ``$FSMS_CACHE`` or ``~/.cache/fsms-design``."""
    env = os.environ.get("FSMS_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "fsms-design"


def _compiler() -> str | None:
    cc = os.environ.get("CC", "gcc")
    return shutil.which(cc) or shutil.which("cc")


_CFLAGS = ("-O2", "-fPIC", "-shared")
#: Samples per ``mapaccum`` call in the CasADi virtual-machine fallback (CasADi builds a
#: nested accumulation whose construction time grows quickly with its length).
VM_CHUNK = 1000

_DRIVER = """
#include <string.h>
/* Sample loop added by fsms_design.simulate: run NAME over n samples. */
CASADI_SYMBOL_EXPORT int NAME_run(const casadi_real* c0, const casadi_real* inputs, const casadi_real* p,
                                  casadi_real* out, casadi_real* c_final, long long n) {
  casadi_real c[NC], cn[NC];
  casadi_real w[SZW];
  casadi_int iw[SZIW];
  const casadi_real* arg[SZARG];
  casadi_real* res[SZRES];
  long long k;
  memcpy(c, c0, NC * sizeof(casadi_real));
  for (k = 0; k < n; ++k) {
    arg[0] = c; arg[1] = inputs + k * NIN; arg[2] = p;
    res[0] = cn; res[1] = out + k * NOUT;
    if (NAME(arg, res, iw, w, 0)) return 1;
    memcpy(c, cn, NC * sizeof(casadi_real));
  }
  memcpy(c_final, c, NC * sizeof(casadi_real));
  return 0;
}
"""


#: Most built sample functions (and CVODES / split-function sets) kept in memory.
FUNCTION_CACHE_SIZE = 32
#: Most loaded shared libraries kept by :func:`compile_function` (by source hash).
LIBRARY_CACHE_SIZE = 64


class LruCache:
    """A bounded, thread-safe least-recently-used mapping with hit and miss counts.

    Parameters
    ----------
    maxsize
        Most entries kept (>= 1); putting one more drops the least recently used.
    """

    def __init__(self, maxsize: int) -> None:
        if int(maxsize) < 1:
            raise ValueError(f"maxsize = {maxsize!r}: expected >= 1")
        self.maxsize = int(maxsize)
        self._data: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable) -> Any:
        """The value under ``key`` (now the most recent) or ``None``."""
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                self.hits += 1
                return self._data[key]
            self.misses += 1
            return None

    def put(self, key: Hashable, value: Any) -> None:
        """Store ``value`` under ``key``, dropping the least recently used beyond :attr:`maxsize`."""
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def clear(self) -> None:
        """Drop every entry and reset the counts."""
        with self._lock:
            self._data.clear()
            self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: object) -> bool:
        return key in self._data

    def info(self) -> dict[str, int]:
        """``size``, ``maxsize``, ``hits``, ``misses``."""
        return {"size": len(self._data), "maxsize": self.maxsize, "hits": self.hits, "misses": self.misses}


def law_structure_key(law: object) -> Hashable | None:
    """What a law's CasADi form depends on besides its :meth:`parameters` (``None``: unknown).

    :class:`~fsms_design.controller.LinearLaw`: its size.  :class:`~fsms_design.controller.Eq28Law`:
    its model (rig and ``n``: ``φ(L)``, ``m_r L_r/2``) and the singular threshold.  Any other
    law may provide a method ``structure_key()`` returning a hashable value that changes
    whenever its ``symbolic`` graph changes for the same parameters; without one the
    simulator builds its sample function every time.  Subclasses are not trusted to share
    their base's graph, so only the exact classes are recognised.
    """
    own = getattr(law, "structure_key", None)
    if callable(own):
        return ("custom", type(law).__module__, type(law).__qualname__, own())
    if type(law) is LinearLaw:
        return ("LinearLaw", law.n_states)
    if type(law) is Eq28Law:
        return ("Eq28Law", law.model.rig, law.model.n, law.singular_cos)
    return None


class LoopRunner:
    """Runs a sample function ``F(c, in, p) -> (c', out)`` over all samples.

    ``backend`` is ``"compiled"`` (the generated C sample function and a C sample loop in one
    shared library: ``casadi.external`` for the function, ``ctypes`` for the loop) or
    ``"casadi"`` (the function in CasADi's virtual machine, ``mapaccum`` in chunks).
    """

    def __init__(self, function: ca.Function, backend: str, note: str, loop: Any = None) -> None:
        self.function = function
        self.backend = backend
        self.note = note
        self._loop = loop

    def run(self, c0: Array, inputs: Array, p: Array) -> Array:
        """Outputs ``(N, n_out)`` of the run from carry ``c0`` with inputs ``(N, n_in)``."""
        n = inputs.shape[0]
        n_out = self.function.size1_out(1)
        if self._loop is not None:
            out = np.zeros((n, n_out))
            c_final = np.zeros(self.function.size1_in(0))
            code = self._loop(np.ascontiguousarray(c0, float), np.ascontiguousarray(inputs, float),
                              np.ascontiguousarray(p, float), out, c_final, n)
            if code != 0:
                raise RuntimeError(f"compiled sample loop returned {code}")
            return out
        parts, c = [], np.asarray(c0, float)
        for k in range(0, n, VM_CHUNK):
            block = inputs[k : k + VM_CHUNK]
            cs, out = self.function.mapaccum(block.shape[0])(c, block.T, p)
            c = cs.full()[:, -1]
            parts.append(out.full().T)
        return np.vstack(parts) if parts else np.zeros((0, n_out))


_LOADED = LruCache(LIBRARY_CACHE_SIZE)  # source hash -> runner of a loaded library
_FUNCTIONS = LruCache(FUNCTION_CACHE_SIZE)  # structure key -> built runner / function set


def function_cache_info() -> dict[str, int]:
    """Size, bound, hits and misses of the in-memory cache of built sample functions."""
    return _FUNCTIONS.info()


def clear_function_cache() -> None:
    """Forget every built sample function and loaded library (the on-disk cache stays)."""
    _FUNCTIONS.clear()
    _LOADED.clear()


def _driver_source(f: ca.Function, name: str) -> str:
    sizes = {"NAME": name, "NC": f.size1_in(0), "NIN": f.size1_in(1), "NOUT": f.size1_out(1),
             "SZW": max(1, f.sz_w()), "SZIW": max(1, f.sz_iw()), "SZARG": max(3, f.sz_arg()),
             "SZRES": max(2, f.sz_res())}
    text = _DRIVER
    for key in sorted(sizes, key=len, reverse=True):
        text = text.replace(key, str(sizes[key]))
    return text


def _load(name: str, so: Path) -> LoopRunner:
    import ctypes

    ext = ca.external(name, str(so))
    lib = ctypes.CDLL(str(so))
    loop = getattr(lib, f"{name}_run")
    vec = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    loop.argtypes = [vec, vec, vec, vec, vec, ctypes.c_longlong]
    loop.restype = ctypes.c_int
    return LoopRunner(ext, "compiled", "", loop)


def compile_function(f: ca.Function) -> LoopRunner:
    """Compile a sample function and its loop to a cached shared library and load it.

    The C source is generated by CasADi, the function renamed ``fsms_<hash of the source>``
    and the sample loop appended; the library lives in :func:`cache_dir` under that name,
    so an identical function is compiled once per machine.  Processes compiling the same
    library at the same time (study workers) cannot load a half-written file: the C source
    is written atomically and the compiler writes to a unique temporary name in the same
    folder, renamed over ``<name>.so`` (``os.replace``, atomic) only once complete; the
    last rename wins with identical content.  Without a working C compiler
    (or if loading fails) the function runs in CasADi's virtual machine instead and the
    runner's ``note`` says why.
    """
    cc = _compiler()
    if cc is None:
        return LoopRunner(f, "casadi", "no C compiler found")
    with tempfile.TemporaryDirectory(prefix="fsms-cg-") as tmp:
        cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
        cg.add(f)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{f.name()}.c").read_text()
    digest = hashlib.sha256((src + _DRIVER + " ".join(_CFLAGS) + ca.__version__).encode()).hexdigest()[:20]
    name = f"fsms_{digest}"
    loaded = _LOADED.get(name)
    if loaded is not None:
        return LoopRunner(loaded.function, loaded.backend, "loaded earlier in this process", loaded._loop)
    src = src.replace(f.name(), name) + _driver_source(f, name)
    folder = cache_dir()
    so = folder / f"{name}.so"
    note = f"cached {so}"
    try:
        if not so.exists():
            c_file = write_text_atomic(folder / f"{name}.c", src)
            fd, tmp_so = tempfile.mkstemp(prefix=f".{name}.", suffix=".so", dir=folder)
            os.close(fd)
            try:
                proc = subprocess.run([cc, *_CFLAGS, "-o", tmp_so, str(c_file), "-lm"], capture_output=True,
                                      text=True, timeout=600, check=False)
                if proc.returncode != 0:
                    first = (proc.stderr.strip().splitlines() or ["?"])[0]
                    return LoopRunner(f, "casadi", f"C compiler failed: {first}")
                os.replace(tmp_so, so)
            finally:
                Path(tmp_so).unlink(missing_ok=True)
            note = f"compiled {so}"
        runner = _load(name, so)
    except (OSError, RuntimeError, AttributeError, subprocess.SubprocessError) as exc:
        return LoopRunner(f, "casadi", f"compilation unavailable ({type(exc).__name__}: {exc})")
    _LOADED.put(name, runner)
    return LoopRunner(runner.function, runner.backend, note, runner._loop)


# --------------------------------------------------------------------------- loops
@dataclass(frozen=True)
class _Signal:
    """Named slices of a flat vector."""

    names: tuple[str, ...]
    sizes: tuple[int, ...]

    @property
    def size(self) -> int:
        return sum(self.sizes)

    def split(self, v: Any) -> dict[str, Any]:
        out, i = {}, 0
        for nm, sz in zip(self.names, self.sizes, strict=True):
            out[nm] = v[i : i + sz]
            i += sz
        return out


def _law_parameters(law: VibrationLaw) -> Array:
    get = getattr(law, "parameters", None)
    return np.asarray(get(), float).ravel() if callable(get) else np.zeros(0)


class _Loop(ABC):
    """Common machinery of a sampled loop: pre (sense, estimate) and post (actuate, integrate)."""

    carry: _Signal
    aux: _Signal
    n_in: int
    out_names: tuple[str, ...]
    out_units: tuple[str, ...]
    flag_names: tuple[str, ...]

    def __init__(self, spec: SimulationSpec) -> None:
        self.spec = spec
        self.model = spec.model
        self.n = spec.model.n
        self.ts = float(spec.sample_time)
        self.plant = Plant(spec.model)
        self.dist = spec.disturbance
        self.n_par = _law_parameters(spec.law).size + 1  # law parameters + disturbance amplitude

    # provided by each loop ------------------------------------------------------
    @abstractmethod
    def pre(self, c: dict[str, Any], inp: Any) -> dict[str, Any]:
        """Symbolic part of a sample before the law: the estimate ``x_hat`` and auxiliaries."""

    @abstractmethod
    def post(self, c: dict[str, Any], inp: Any, pre: dict[str, Any], a: Any, sing: Any,
             amp: Any) -> tuple[Any, Any]:
        """Symbolic part after the law: next carry and the sample's output row."""

    @abstractmethod
    def carry0(self) -> Array:
        """Initial carried state (plant, sensors, estimator, servo)."""

    @abstractmethod
    def inputs(self) -> Array:
        """Per-sample input rows (time, noise, disturbance shape)."""

    def structure_key(self) -> tuple[Hashable, ...]:
        """Everything :meth:`full` (besides the law) and :attr:`split_functions` depend on.

        The rig and ``n`` (plant, sensors, servo, limits), ``Ts``, the substeps, the
        disturbance's shape (its amplitude is an input), ``q_r0`` and the parameter count.
        """
        d = self.dist
        return (type(self).__qualname__, self.model.rig, self.n, self.ts, self.substeps(), d.kind, d.width, d.start,
                float(self.spec.q_r0), self.n_par)

    # assembled -------------------------------------------------------------------
    def _syms(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        return ca.SX.sym("c", self.carry.size), ca.SX.sym("in", self.n_in), ca.SX.sym("p", self.n_par)

    def full(self, law: VibrationLaw) -> ca.Function:
        """``F(c, in, p) -> (c', out)`` with the law's CasADi form inside."""
        c, inp, p = self._syms()
        cd = self.carry.split(c)
        pre = self.pre(cd, inp)
        a, sing = law.symbolic(pre["x_hat"], inp[0], p[:-1])  # type: ignore[attr-defined]
        c_next, out = self.post(cd, inp, pre, a, sing, p[-1])
        return ca.Function(_FUNCTION_NAME, [c, inp, p], [c_next, out], ["c", "in", "p"], ["c_next", "out"])

    @cached_property
    def split_functions(self) -> tuple[ca.Function, ca.Function]:
        """``F_pre(c, in, p) -> (x_hat, aux)`` and ``F_post(c, in, aux, a, p) -> (c', out)``."""
        c, inp, p = self._syms()
        cd = self.carry.split(c)
        pre = self.pre(cd, inp)
        aux = ca.vertcat(*[pre[k] for k in self.aux.names])
        f_pre = ca.Function("fsms_pre", [c, inp, p], [pre["x_hat"], aux])
        aux_sym = ca.SX.sym("aux", self.aux.size)
        a = ca.SX.sym("a")
        c_next, out = self.post(cd, inp, self.aux.split(aux_sym), a, 0.0 * a, p[-1])
        f_post = ca.Function("fsms_post", [c, inp, aux_sym, a, p], [c_next, out])
        return f_pre, f_post

    def run_python(self, law: VibrationLaw, p: Array, functions: tuple[ca.Function, ca.Function] | None = None
                   ) -> tuple[Array, Status | None, str]:
        """The plain Python sample loop (the reference implementation).

        ``functions`` are :attr:`split_functions` built earlier for the same structure.
        """
        f_pre, f_post = self.split_functions if functions is None else functions
        inputs = self.inputs()
        c = self.carry0()
        rows: list[Array] = []
        law.reset()
        for k in range(inputs.shape[0]):
            inp = inputs[k]
            x_hat, aux = f_pre(c, inp, p)
            x_hat = np.asarray(x_hat, float).ravel()
            try:
                a = float(law.command(x_hat, float(inp[0])))
            except SingularLawError as exc:
                return np.array(rows).reshape(-1, len(self.out_names)), Status.SINGULAR, str(exc)
            except Exception as exc:  # a user law failing must not lose the run
                return (np.array(rows).reshape(-1, len(self.out_names)), Status.FAILED,
                        f"law raised {type(exc).__name__}: {exc} at t = {inp[0]:.6g} s")
            if not math.isfinite(a):
                return (np.array(rows).reshape(-1, len(self.out_names)), Status.FAILED,
                        f"law returned {a!r} at t = {inp[0]:.6g} s")
            c_next, out = f_post(c, inp, aux, a, p)
            c = np.asarray(c_next, float).ravel()
            rows.append(np.asarray(out, float).ravel())
        return np.array(rows).reshape(-1, len(self.out_names)), None, ""

    @abstractmethod
    def substeps(self) -> int:
        """Plant integration substeps per sample."""


class RealisticLoop(_Loop):
    """Sensors, ADC, estimator, law, reference generator, PID, DAC, amplifier, plant."""

    def __init__(self, spec: SimulationSpec) -> None:
        super().__init__(spec)
        self.sensors = SensorSuite(spec.model)
        self.estimator: LinearEstimator = build_estimator(spec.estimator, spec.model, self.sensors, self.ts,
                                                          spec.q_r0)
        self.ts_servo, self.m_servo = servo_rate(spec.model, self.ts)
        self.servo = design_servo(spec.model, self.ts_servo)
        n = self.n
        self.n_p = self.plant.n_states
        self.n_xi = self.n_p + self.sensors.n_analog
        self.lam = np.r_[self.plant.lam, self.sensors.lam]
        self.S = substep_count(spec.model, self.ts_servo)
        self.h = self.ts_servo / self.S
        self.etd = ExponentialRK4(tuple(self.lam), self.h)
        self.carry = _Signal(("xi", "s", "q_ref", "w_ref", "z_int", "u_prev", "first"),
                             (self.n_xi, self.estimator.n_states, 1, 1, 1, 1, 1))
        self.aux = _Signal(("x_hat", "s_new", "y", "volts", "clipped"),
                           (2 * n + 2, self.estimator.n_states, 6, 6, 6))
        self.n_in = 1 + len(CHANNELS) + 2 * (self.m_servo - 1)
        sn, su = state_names(n), state_units(n)
        self.flag_names = ("singular", "voltage", "dac", "acceleration", "current",
                           *(f"adc_{ch}" for ch in CHANNELS))
        self.out_names = (*sn, "current", "voltage", *(f"adc_{ch}" for ch in CHANNELS),
                          *(f"{s}_hat" for s in sn), "ddq_r_cmd", "ddq_r_ref", "q_r_ref", "dq_r_ref", "f_tip",
                          *(f"flag_{f}" for f in self.flag_names))
        self.out_units = (*su, "A", "V", *("V",) * 6, *su, "rad/s^2", "rad/s^2", "rad", "rad/s", "N",
                          *("1",) * len(self.flag_names))

    def substeps(self) -> int:
        return self.S * self.m_servo

    def structure_key(self) -> tuple[Hashable, ...]:
        """The common key plus the estimator kind and the servo rate."""
        return (*super().structure_key(), self.spec.estimator, self.ts_servo, self.m_servo)

    def carry0(self) -> Array:
        x0 = initial_mechanical_state(self.model, self.dist, self.spec.q_r0)
        xi = np.r_[x0, 0.0, self.sensors.analog_initial(x0)]
        return np.r_[xi, np.zeros(self.estimator.n_states), self.spec.q_r0, 0.0, 0.0, 0.0, 1.0]

    def inputs(self) -> Array:
        n_s = self.spec.n_samples
        rng = np.random.default_rng(int(self.spec.seed))
        noise = rng.standard_normal((n_s, len(CHANNELS))) * self.sensors.noise_std
        inner = rng.standard_normal((n_s, 2 * (self.m_servo - 1))) * np.tile(self.sensors.noise_std[:2],
                                                                              self.m_servo - 1)
        return np.column_stack([np.arange(n_s) * self.ts, noise, inner])

    def _signals(self, t: Any, amp: Any) -> dict[str, Any]:
        unit = DisturbanceSpec(self.dist.kind, 1.0, self.dist.width, self.dist.start)
        sig = disturbance_signals(unit, t)
        return {k: amp * v for k, v in sig.items()}

    def pre(self, c: dict[str, Any], inp: Any) -> dict[str, Any]:
        xi = c["xi"]
        n = self.n
        meas = self.sensors.sample(xi[: 2 * n + 2], xi[self.n_p :], inp[1 : 1 + len(CHANNELS)])
        s_new, x_hat = self.estimator.symbolic(c["s"], meas["y"], c["u_prev"], c["first"])
        return {"x_hat": x_hat, "s_new": s_new, "y": meas["y"], "volts": meas["volts"],
                "clipped": meas["clipped"]}

    def _integrate(self, xi: Any, t0: Any, voltage: Any, amp: Any) -> tuple[Any, Any]:
        n = self.n

        def analog(yp: Any, a_tip: Any, z: Any) -> Any:
            return self.sensors.analog_nonlinear(yp[n + 1], yp[1 : n + 1], a_tip, z)

        return self.plant.integrate(self.etd, xi, t0, voltage, lambda t: self._signals(t, amp)["f_tip"], self.S,
                                    analog)

    def _servo_reading(self, xi: Any, noise: Any) -> tuple[Any, Any]:
        """Potentiometer and tachometer read again inside the sample (multi-rate servo)."""
        g = self.sensors.gains
        v = ca.vertcat(g[0] * xi[0], g[1] * xi[self.n_p]) + noise
        reading, clipped = self.sensors.adc.convert(v)
        return reading / ca.DM(g[:2]), clipped

    def post(self, c: dict[str, Any], inp: Any, pre: dict[str, Any], a: Any, sing: Any,
             amp: Any) -> tuple[Any, Any]:
        n = self.n
        t = inp[0]
        lim = self.model.rig.servo.acceleration_limit
        a_lim = ca.fmin(ca.fmax(a, -lim), lim)
        k_amp = self.model.rig.motor.amplifier_gain
        ts = self.ts_servo
        xi, q_ref, w_ref, z_int = c["xi"], c["q_ref"], c["w_ref"], c["z_int"]
        y_servo, clip_servo = pre["y"][:2], 0.0 * pre["clipped"][:2]
        n_sat = n_dac = n_lim = 0.0
        for j in range(self.m_servo):
            tj = t + j * ts
            if j > 0:
                y_servo, clip = self._servo_reading(xi, inp[1 + len(CHANNELS) + 2 * (j - 1) :][:2])
                clip_servo = clip_servo + clip
            sig = self._signals(tj, amp)
            a_ref = a_lim + sig["ddq_d"]
            sv = servo_step(self.servo, ts, self.plant.max_voltage, q_ref=q_ref + sig["q_d"],
                            w_ref=w_ref + sig["dq_d"], a_ref=a_ref, q_meas=y_servo[0], w_meas=y_servo[1],
                            integrator=z_int)
            dac_v, dac_flag = self.sensors.dac.convert(sv.v_sat / k_amp)
            voltage = self.plant.amplifier(dac_v)
            if j == 0:
                first = {"voltage": voltage, "a_ref": a_ref, "q": q_ref + sig["q_d"], "w": w_ref + sig["dq_d"],
                         "f_tip": sig["f_tip"]}
            xi, limited = self._integrate(xi, tj, voltage, amp)
            q_ref, w_ref = reference_step(q_ref, w_ref, a_lim, ts)
            z_int = sv.integrator
            n_sat, n_dac, n_lim = n_sat + sv.saturated, n_dac + dac_flag, n_lim + limited
        c_next = ca.vertcat(xi, pre["s_new"], q_ref, w_ref, z_int, first["a_ref"], 0.0 * t)
        clipped = pre["clipped"] + ca.vertcat(clip_servo, ca.DM.zeros(len(CHANNELS) - 2))
        flags = ca.vertcat(sing, n_sat, n_dac, ca.fabs(a) > lim, n_lim, clipped)
        x0 = c["xi"]
        out = ca.vertcat(x0[: 2 * n + 2], x0[2 * n + 2], first["voltage"], pre["volts"], pre["x_hat"], a,
                         first["a_ref"], first["q"], first["w"], first["f_tip"], flags)
        return c_next, out


def servo_rate(model: FsmsModel, sample_time: float) -> tuple[float, int]:
    """Servo sample time and servo samples per controller sample (``servo.sample_time`` divides Ts)."""
    ts_s = model.rig.servo.sample_time
    if ts_s is None:
        return sample_time, 1
    m = round(sample_time / ts_s)
    if m < 1 or abs(m * ts_s - sample_time) > 1e-9 * sample_time:
        raise InputError(f"servo.sample_time = {ts_s!r}: expected Ts / k for an integer k >= 1 "
                         f"(Ts = {sample_time:g} s)")
    return float(ts_s), int(m)


class IdealSampledLoop(_Loop):
    """Ideal sensors, perfect acceleration servo, the demand held over each sample (RK4 substeps)."""

    def __init__(self, spec: SimulationSpec) -> None:
        super().__init__(spec)
        n = self.n
        self.S = substep_count(spec.model, self.ts)
        self.h = self.ts / self.S
        self.rk4 = ExponentialRK4(tuple(np.zeros(2 * n + 2)), self.h)
        self.carry = _Signal(("x",), (2 * n + 2,))
        self.aux = _Signal(("x_hat",), (2 * n + 2,))
        self.n_in = 1
        self.flag_names = ("singular",)
        sn, su = state_names(n), state_units(n)
        self.out_names = (*sn, "ddq_r_cmd", "ddq_r_ref", "f_tip", "flag_singular")
        self.out_units = (*su, "rad/s^2", "rad/s^2", "N", "1")

    def substeps(self) -> int:
        return self.S

    def carry0(self) -> Array:
        return initial_mechanical_state(self.model, self.dist, self.spec.q_r0)

    def inputs(self) -> Array:
        return (np.arange(self.spec.n_samples) * self.ts)[:, None]

    def _signals(self, t: Any, amp: Any) -> dict[str, Any]:
        unit = DisturbanceSpec(self.dist.kind, 1.0, self.dist.width, self.dist.start)
        return {k: amp * v for k, v in disturbance_signals(unit, t).items()}

    def pre(self, c: dict[str, Any], inp: Any) -> dict[str, Any]:
        return {"x_hat": c["x"]}

    def post(self, c: dict[str, Any], inp: Any, pre: dict[str, Any], a: Any, sing: Any,
             amp: Any) -> tuple[Any, Any]:
        n = self.n
        t = inp[0]

        def rhs(x: Any, tt: Any) -> Any:
            sig = self._signals(tt, amp)
            acc = a + sig["ddq_d"]
            return ca.vertcat(x[n + 1 :], acc, self.plant.accel_mechanics(x, acc, sig["f_tip"]))

        x = c["x"]
        for j in range(self.S):
            x = self.rk4.step(rhs, x, t + j * self.h)
        sig = self._signals(t, amp)
        out = ca.vertcat(c["x"], a, a + sig["ddq_d"], sig["f_tip"], sing)
        return x, out


class IdealContinuousLoop(IdealSampledLoop):
    """The ideal loop in continuous time: the law evaluated at every RK4 stage (CasADi laws only).

    The substep resolves the fastest eigenvalue of the linearised closed loop ``A − B K`` as
    well as the locked modes (``h |λ| <= simulation.ideal_step_frequency_ratio``, 0.1: RK4's
    relative frequency error ``(h|λ|)^4/120`` is then below 1e-6), so a high-gain law cannot
    make the fixed step unstable or inaccurate.
    """

    def __init__(self, spec: SimulationSpec) -> None:
        super().__init__(spec)
        n = self.n
        rates: list[float] = []
        gain = getattr(spec.law, "linear_gain", None)
        if callable(gain):
            from .linearize import linearize

            lm = linearize(spec.model, spec.q_r0, "design")
            k = np.asarray(gain(spec.q_r0), float).reshape(1, -1)
            rates = [float(np.max(np.abs(np.linalg.eigvals(lm.A - lm.B @ k))))]
        self.S = substep_count(spec.model, self.ts, rates, spec.model.rig.simulation.ideal_step_frequency_ratio)
        self.h = self.ts / self.S
        self.rk4 = ExponentialRK4(tuple(np.zeros(2 * n + 2)), self.h)

    def full(self, law: VibrationLaw) -> ca.Function:
        """``F(c, in, p) -> (c', out)``: RK4 substeps of the continuous closed loop."""
        n = self.n
        c, inp, p = self._syms()
        t, p_law, amp = inp[0], p[:-1], p[-1]

        def rhs(x: Any, tt: Any) -> Any:
            cmd, _ = law.symbolic(x, tt, p_law)  # type: ignore[attr-defined]
            sig = self._signals(tt, amp)
            acc = cmd + sig["ddq_d"]
            return ca.vertcat(x[n + 1 :], acc, self.plant.accel_mechanics(x, acc, sig["f_tip"]))

        x = c
        for j in range(self.S):
            x = self.rk4.step(rhs, x, t + j * self.h)
        cmd0, sing0 = law.symbolic(c, t, p_law)  # type: ignore[attr-defined]
        sig0 = self._signals(t, amp)
        out = ca.vertcat(c, cmd0, cmd0 + sig0["ddq_d"], sig0["f_tip"], sing0)
        return ca.Function(_FUNCTION_NAME, [c, inp, p], [x, out], ["c", "in", "p"], ["c_next", "out"])


# --------------------------------------------------------------------------- continuous ideal
@dataclass(frozen=True, eq=False)
class _CvodesFunctions:
    """The CVODES problem of the continuous ideal loop and its integrators by chunk length."""

    dae: dict[str, Any]
    outputs: ca.Function
    sample_time: float
    integrators: LruCache = field(default_factory=lambda: LruCache(8))

    def integrator(self, m: int) -> ca.Function:
        """The integrator over ``m`` samples (built once per length)."""
        f = self.integrators.get(m)
        if f is None:
            f = ca.integrator("ideal", "cvodes", self.dae, 0.0, self.sample_time * np.arange(1, m + 1),
                              CVODES_OPTIONS)
            self.integrators.put(m, f)
        return f


def _cvodes_functions(spec: SimulationSpec, n_law: int) -> _CvodesFunctions:
    """Build the CVODES right-hand side and the output function of a spec (law gains as parameters)."""
    model = spec.model
    n = model.n
    plant = Plant(model)
    x = ca.SX.sym("x", 2 * n + 2)
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", n_law + 2)  # law parameters, amplitude, time offset
    tt = t + p[-1]
    unit = DisturbanceSpec(spec.disturbance.kind, 1.0, spec.disturbance.width, spec.disturbance.start)
    sig = {k: p[-2] * v for k, v in disturbance_signals(unit, tt).items()}
    cmd, sing = spec.law.symbolic(x, tt, p[:-2])  # type: ignore[union-attr]
    acc = cmd + sig["ddq_d"]
    ode = ca.vertcat(x[n + 1 :], acc, plant.accel_mechanics(x, acc, sig["f_tip"]))
    outputs = ca.Function("ideal_out", [x, t, p], [ca.vertcat(cmd, acc, sig["f_tip"], sing)])
    return _CvodesFunctions({"x": x, "t": t, "p": p, "ode": ode}, outputs, float(spec.sample_time))


def _run_continuous(spec: SimulationSpec) -> tuple[Array, tuple[str, ...], tuple[str, ...], Status | None, str,
                                                     dict[str, Any]]:
    """The ideal loop in continuous time with CVODES, in chunks of :data:`CVODES_CHUNK` samples."""
    model = spec.model
    n = model.n
    law = spec.law
    p_law = _law_parameters(law)
    law_key = law_structure_key(law)
    d = spec.disturbance
    key = None if law_key is None else ("cvodes", model.rig, n, law_key, d.kind, d.width, d.start,
                                        spec.sample_time, p_law.size)
    fns, cache_state = _cached(key, lambda: _cvodes_functions(spec, p_law.size))
    outputs = fns.outputs
    ts = spec.sample_time
    n_s = spec.n_samples
    x0 = initial_mechanical_state(model, spec.disturbance, spec.q_r0)
    rows = [x0]
    status: Status | None = None
    message = ""
    k = 1
    par = np.r_[p_law, spec.disturbance.amplitude, 0.0]
    while k < n_s:
        m = min(CVODES_CHUNK, n_s - k)
        integrator = fns.integrator(m)
        par[-1] = (k - 1) * ts
        try:
            res = integrator(x0=rows[-1], p=par)
        except RuntimeError as exc:
            status, message = Status.FAILED, f"CVODES failed after t = {(k - 1) * ts:.6g} s: {str(exc)[:200]}"
            break
        xs = np.asarray(res["xf"], float).T
        rows.extend(list(xs))
        k += m
        if not np.all(np.isfinite(xs)) or _first_bad_state(model, xs) is not None:
            break
        flags = np.asarray(outputs.map(m)(xs.T, ts * np.arange(k - m, k), par), float)
        if np.any(flags[3] > 0.5):
            break
    states = np.array(rows)
    t_grid = np.arange(states.shape[0]) * ts
    par[-1] = 0.0
    extra = np.asarray(outputs.map(states.shape[0])(states.T, t_grid, par), float).T
    data = np.column_stack([states, extra])
    names = (*state_names(n), "ddq_r_cmd", "ddq_r_ref", "f_tip", "flag_singular")
    units = (*state_units(n), "rad/s^2", "rad/s^2", "N", "1")
    return data, names, units, status, message, {"integrator": "cvodes", "function_cache": cache_state,
                                                 **CVODES_OPTIONS}


def _first_bad_state(model: FsmsModel, xs: Array) -> int | None:
    """First row of mechanical states that is non-finite or beyond the divergence limits."""
    sim = model.rig.simulation
    n = model.n
    bad = ~np.all(np.isfinite(xs), axis=1)
    with np.errstate(invalid="ignore"):
        bad |= np.abs(xs[:, 1 : n + 1] @ model.tip) > sim.max_tip_deflection_ratio * model.rig.beam.length
        bad |= np.abs(xs[:, n + 1]) > sim.max_joint_rate
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


# --------------------------------------------------------------------------- checks and assembly
def _scan(model: FsmsModel, data: Array, names: tuple[str, ...], ts: float) -> tuple[int | None, Status, str]:
    """First bad sample, its status and a message (``None`` if the run is clean)."""
    n = model.n
    sim = model.rig.simulation
    finite = np.all(np.isfinite(data), axis=1)
    candidates: list[tuple[int, Status, str]] = []
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        cols = [names[j] for j in np.flatnonzero(~np.isfinite(data[k]))][:3]
        candidates.append((k, Status.DIVERGED, f"non-finite {', '.join(cols)} at t = {k * ts:.6g} s"))
    xs = data[:, : 2 * n + 2]
    k_state = _first_bad_state(model, np.where(np.isfinite(xs), xs, 0.0))
    if k_state is not None:
        w = float(xs[k_state, 1 : n + 1] @ model.tip)
        candidates.append((k_state, Status.DIVERGED,
                           f"diverged at t = {k_state * ts:.6g} s: tip deflection {w:.4g} m, joint rate "
                           f"{xs[k_state, n + 1]:.4g} rad/s (limits {sim.max_tip_deflection_ratio:g} L_f, "
                           f"{sim.max_joint_rate:g} rad/s)"))
    if "flag_singular" in names:
        sing = np.flatnonzero(data[:, names.index("flag_singular")] > 0.5)
        if sing.size:
            k = int(sing[0])
            candidates.append((k, Status.SINGULAR,
                               f"M_rf singular (|cos q_r_hat| < {sim.singular_cos:g}) at t = {k * ts:.6g} s, "
                               f"q_r = {data[k, 0]:.4g} rad"))
    if not candidates:
        return None, Status.OK, ""
    return min(candidates, key=lambda c: c[0])


def _assemble(spec: SimulationSpec, rows: Array, names: tuple[str, ...], units: tuple[str, ...],
              status: Status | None, message: str, backend: str, info: dict[str, Any]) -> SimulationResult:
    model = spec.model
    n = model.n
    ts = spec.sample_time
    k_bad, scan_status, scan_msg = _scan(model, rows, names, ts)
    if k_bad is not None:
        rows = rows[:k_bad]
        status, message = scan_status, scan_msg
    elif status is None:
        status = Status.OK
        message = f"completed {rows.shape[0]} samples ({(rows.shape[0] - 1) * ts:.6g} s)"
    flag_cols = [j for j, nm in enumerate(names) if nm.startswith("flag_")]
    saturation = {names[j][5:]: int(np.sum(rows[:, j])) for j in flag_cols if names[j] != "flag_singular"}
    keep = [j for j in range(len(names)) if j not in flag_cols]
    t = np.arange(rows.shape[0]) * ts
    tip = rows[:, 1 : n + 1] @ model.tip if rows.size else np.zeros(0)
    data = np.column_stack([t, rows[:, keep[: 2 * n + 2]], tip, rows[:, keep[2 * n + 2 :]]]) if rows.size else \
        np.zeros((0, len(keep) + 2))
    ch = ("t", *(names[j] for j in keep[: 2 * n + 2]), "tip_deflection", *(names[j] for j in keep[2 * n + 2 :]))
    un = ("s", *(units[j] for j in keep[: 2 * n + 2]), "m", *(units[j] for j in keep[2 * n + 2 :]))
    law = spec.law
    return SimulationResult(
        status=status, message=message, data=data, channels=ch, units=un, saturation=saturation,
        backend=backend, sample_time=ts, ideal=spec.ideal, law=str(getattr(law, "name", type(law).__name__)),
        estimator=None if spec.ideal else spec.estimator, disturbance=spec.disturbance, seed=int(spec.seed),
        info={"requested_samples": spec.n_samples, "n_modes": n, **info},
    )


def _cached(key: Hashable | None, build: Callable[[], Any],
            keep: Callable[[Any], bool] = lambda _v: True) -> tuple[Any, str]:
    """``build()`` or its earlier value under ``key``, and ``"hit"``, ``"miss"`` or ``"off"`` (no key).

    A built value is stored only if ``keep(value)`` (a compilation fallback is not, so the
    next call tries to compile again).
    """
    if key is None:
        return build(), "off"
    value = _FUNCTIONS.get(key)
    if value is not None:
        return value, "hit"
    value = build()
    if keep(value):
        _FUNCTIONS.put(key, value)
    return value, "miss"


def build_loop(spec: SimulationSpec) -> _Loop:
    """The loop of a spec: realistic, ideal continuous (RK4, CasADi laws) or ideal sampled."""
    if not spec.ideal:
        return RealisticLoop(spec)
    if spec.continuous and is_symbolic(spec.law) and spec.backend != "python":
        return IdealContinuousLoop(spec)
    return IdealSampledLoop(spec)


def simulate(spec: SimulationSpec) -> SimulationResult:
    """Run a closed-loop simulation.

    Parameters
    ----------
    spec
        What to simulate (:class:`SimulationSpec`).

    Returns
    -------
    SimulationResult
        Labelled samples up to the end or to the first bad sample, with the :class:`Status`.
    """
    law = spec.law
    symbolic = is_symbolic(law)
    started = time.perf_counter()
    if spec.ideal and spec.continuous and symbolic and spec.backend != "python" and spec.ideal_integrator == "cvodes":
        data, names, units, status, message, info = _run_continuous(spec)
        info["run_s"] = time.perf_counter() - started
        return _assemble(spec, data, names, units, status, message, "cvodes", info)
    loop = build_loop(spec)
    p = np.r_[_law_parameters(law), spec.disturbance.amplitude]
    info: dict[str, Any] = {"substeps": loop.substeps(), "sample_time_s": loop.ts}
    if isinstance(loop, IdealContinuousLoop):
        info["integrator"] = "rk4"
    if isinstance(loop, RealisticLoop):
        info["servo"] = {**loop.servo.to_json(), "sample_time_s": loop.ts_servo}
        info["estimator_spectral_radius"] = loop.estimator.spectral_radius
    backend = spec.backend
    if backend == "auto":
        backend = "compiled" if symbolic else "python"
    if backend in ("compiled", "casadi") and not symbolic:
        raise InputError(f"backend = {backend!r}: the law {type(law).__name__} has no CasADi form; use 'python'")
    status: Status | None = None
    message = ""
    if backend == "python":
        t0 = time.perf_counter()
        functions, info["function_cache"] = _cached(("split", loop.structure_key()), lambda: loop.split_functions)
        info["build_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        rows, status, message = loop.run_python(law, p, functions)
        info["run_s"] = time.perf_counter() - t1
    else:
        t0 = time.perf_counter()
        law_key = law_structure_key(law)
        key = None if law_key is None else ("full", loop.structure_key(), law_key, backend)

        def build() -> LoopRunner:
            f = loop.full(law)
            return compile_function(f) if backend == "compiled" else LoopRunner(f, "casadi", "requested")

        runner, info["function_cache"] = _cached(key, build, lambda r: r.backend == backend)
        backend = runner.backend
        info["compile_note"] = runner.note if info["function_cache"] != "hit" else \
            f"built earlier in this process ({runner.note or backend})"
        info["build_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        rows = runner.run(loop.carry0(), loop.inputs(), p)
        info["run_s"] = time.perf_counter() - t1
    info["wall_s"] = time.perf_counter() - started
    return _assemble(spec, rows, loop.out_names, loop.out_units, status, message, backend, info)
