"""The compiled fast path: a sample function as C, a C loop over the samples, a cache of libraries on disk.

A sample function ``F(c, in, p) -> (c', out)`` (:mod:`~fsms_design.sim.loops`) is
code-generated to C by CasADi, a C loop over the samples is appended, and the file is
compiled with the system C compiler into a shared library (``casadi.external`` loads ``F``,
``ctypes`` the loop: a ``mapaccum`` over the external costs ~5 µs per sample in call
overhead, the C loop ~0.5 µs in all for n = 3).  The library is cached under
``$FSMS_CACHE`` (default ``~/.cache/fsms-design``, :func:`cache_dir`) by a hash of its
source; the law's gains and the disturbance amplitude are inputs ``p``, so a new gain or
seed needs no new compilation.  Without a working compiler the same ``F`` runs in CasADi's
virtual machine (``mapaccum`` in chunks of :data:`VM_CHUNK`), and so does a function whose
source would be too large to compile in reasonable time (:data:`MAX_SOURCE_BYTES`, estimated
before generating it from the instruction count).  :class:`LoopRunner` runs either, in
chunks of samples, so a long run reports progress and a Ctrl-C stops it within a chunk.

The compiler runs in a process group of its own under a time limit
(:data:`COMPILE_TIMEOUT_S`); the group is killed on a timeout, on an interruption and when
the Python process dies, and the build folder (the C file, the unfinished library) is
removed on any failure, so a killed run leaves neither a compiler nor a partial library.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..io import cleanup_on_sigterm
from .cache import LIBRARIES

Array = NDArray[np.float64]
#: Name of every sample function (renamed ``fsms_<hash>`` in its library).
FUNCTION_NAME = "fsms_sample"


def cache_dir() -> Path:
    """Where compiled sample functions are kept.

    Returns
    -------
    Path
        ``$FSMS_CACHE``, or ``~/.cache/fsms-design``.
    """
    env = os.environ.get("FSMS_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "fsms-design"


#: Environment variable that switches the compiled fast path off (``0``, ``false``, ``no``, ``off``):
#: every sample function then runs in CasADi's VM, and no compiler is started.
COMPILE_ENV = "FSMS_DESIGN_COMPILE"
#: Called with the library's path just before a compilation starts (the top-level API announces
#: it on stderr; the command line and the study workers add none, their output stays clean).
COMPILE_HOOKS: list[Callable[[Path], object]] = []


def compile_enabled() -> bool:
    """Whether the compiled fast path is allowed.

    Returns
    -------
    bool
        ``False`` when :data:`COMPILE_ENV` is ``0``, ``false``, ``no`` or ``off`` (any case).
    """
    return os.environ.get(COMPILE_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def _compiler() -> str | None:
    cc = os.environ.get("CC", "gcc")
    return shutil.which(cc) or shutil.which("cc")


#: ``-O3 -march=native``: the sample loop is straight-line floating-point code, which the wider
#: registers of this CPU vectorise; ``-ffp-contract=off`` keeps every product rounded as in the
#: CasADi VM and the Python path (fused multiply-adds would differ from them by ~1e-10 after a
#: few hundred samples).  The library is then tied to this CPU's instruction set,
#: so :func:`_cpu_signature` is part of its cache name: a cache shared by other machines (an NFS
#: home) builds their own instead of loading one that would fault.
_CFLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fPIC", "-shared")
#: Largest C source compiled [bytes]; a larger function runs in CasADi's VM.  ``gcc -O2`` takes
#: superlinear time on the long straight-line function CasADi writes: measured on a loaded
#: two-core machine, 0.36 MB took 5.5 s, 1.3 MB 23 s, 3.0 MB 155 s.  The simulator's loops stay
#: below the cap (their substeps are folded into a loop, :mod:`~fsms_design.sim.fold`).
MAX_SOURCE_BYTES = 1_000_000
#: Bytes of C per instruction of an SX function and the fixed part of a source, for
#: :func:`source_size_estimate` (measured: 20-27 bytes per instruction, 6 kB of header and helpers).
BYTES_PER_INSTRUCTION = 27
SOURCE_HEADER_BYTES = 8_000
#: Longest compilation [s]: the compiler's process group is killed after it and the run falls
#: back to the VM (a source below :data:`MAX_SOURCE_BYTES` compiles in well under a minute).
COMPILE_TIMEOUT_S = 120.0
#: Samples per ``mapaccum`` call in the CasADi virtual-machine fallback (CasADi builds a
#: nested accumulation whose construction time grows quickly with its length).
VM_CHUNK = 1000

# The driver text is part of the library hash: it is kept byte for byte as it was when the
# simulator was one module, so libraries compiled before stay valid.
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

    def run(self, c0: Array, inputs: Array, p: Array, chunk: int | None = None,
            progress: Callable[[int], object] | None = None) -> Array:
        """Outputs ``(N, n_out)`` of the run from carry ``c0`` with inputs ``(N, n_in)``.

        The samples run in chunks of ``chunk`` (default all at once compiled, :data:`VM_CHUNK`
        in the VM); ``progress(samples)`` is called after each.  The carry passes exactly from
        one chunk to the next, so the chunking does not change the result.
        """
        n = inputs.shape[0]
        out = np.zeros((n, self.function.size1_out(1)))
        step = max(1, int(chunk)) if chunk else (max(n, 1) if self._loop is not None else VM_CHUNK)
        if self._loop is None:
            step = min(step, VM_CHUNK)
        c = np.ascontiguousarray(c0, float)
        for k in range(0, n, step):
            block = np.ascontiguousarray(inputs[k : k + step], float)
            c = self._run_block(c, block, p, out[k : k + block.shape[0]])
            if progress is not None:
                progress(block.shape[0])
        return out

    def _run_block(self, c: Array, block: Array, p: Array, out: Array) -> Array:
        """Samples ``block`` from carry ``c`` into ``out`` (a view); the carry after them."""
        if self._loop is not None:  # ``out`` is a block of rows of a C-ordered array: contiguous
            c_final = np.zeros(self.function.size1_in(0))
            code = self._loop(c, block, np.ascontiguousarray(p, float), out, c_final, block.shape[0])
            if code != 0:
                raise RuntimeError(f"compiled sample loop returned {code}")
            return c_final
        cs, res = self.function.mapaccum(block.shape[0])(c, block.T, p)
        out[:] = res.full().T
        return np.ascontiguousarray(cs.full()[:, -1])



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


def source_size_estimate(f: ca.Function) -> int:
    """Bytes of C that CasADi would generate for ``f``, estimated without generating it.

    CasADi writes one C statement per instruction of an SX function (an operation, a
    constant, an input or output element), about 20-27 bytes each (measured on the
    simulator's loops with 1-12 modes: 21 bytes per instruction at 17 000 instructions,
    26 at 600 000, the variable names growing with the work vector); the functions ``f``
    calls (the folded substep loops, :mod:`~fsms_design.sim.fold`) are counted once each
    with theirs.  The estimate takes :data:`BYTES_PER_INSTRUCTION` plus a fixed header.
    """
    seen: dict[str, int] = {}

    def count(g: ca.Function) -> None:
        if g.name() in seen:
            return
        seen[g.name()] = int(g.n_instructions())
        for name in g.get_function():
            count(g.get_function(name))

    count(f)
    return SOURCE_HEADER_BYTES + BYTES_PER_INSTRUCTION * sum(seen.values())


@lru_cache(maxsize=1)
def _cpu_signature() -> str:
    """The CPU the ``-march=native`` code is built for: model name and instruction-set flags (Linux),
    else what :mod:`platform` knows."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return f"{platform.machine()} {platform.processor()}"
    keep = [ln for ln in text.splitlines() if ln.split(":")[0].strip() in ("model name", "flags", "Features")]
    return "\n".join(sorted(set(keep)))


def compile_function(f: ca.Function, *, insist: bool = False) -> LoopRunner:
    """Compile a sample function and its loop to a cached shared library and load it.

    The C source is generated by CasADi, the function renamed ``fsms_<hash of the source>``
    and the sample loop appended; the library lives in :func:`cache_dir` under that name,
    so an identical function is compiled once per machine.  It falls back to CasADi's
    virtual machine (the runner's ``note`` says why) when there is no working compiler,
    when the source would exceed :data:`MAX_SOURCE_BYTES` (estimated before generating it,
    :func:`source_size_estimate`), when the compiler fails or runs longer than
    :data:`COMPILE_TIMEOUT_S`, or when loading fails.

    The compiler runs in a build folder of its own inside the cache (:func:`_compile_library`):
    processes compiling the same library at the same time (study workers) cannot load a
    half-written file, since ``<name>.so`` appears only by an atomic rename of a complete
    library (the last rename wins with identical content), and nothing of a failed, timed
    out or interrupted compilation is left behind.

    ``insist``: compile even when :func:`compile_enabled` says no (an explicit request, e.g.
    ``backend="compiled"``, outranks the environment's default).
    """
    if not (insist or compile_enabled()):
        return LoopRunner(f, "casadi", f"compilation switched off ({COMPILE_ENV}={os.environ[COMPILE_ENV]})")
    cc = _compiler()
    if cc is None:
        return LoopRunner(f, "casadi", "no C compiler found")
    size = source_size_estimate(f)
    if size > MAX_SOURCE_BYTES:
        return LoopRunner(f, "casadi", f"not compiled: the C source would be about {size / 1e6:.1f} MB "
                                       f"(at most {MAX_SOURCE_BYTES / 1e6:g} MB compile in reasonable time); "
                                       "running in the CasADi VM")
    src = _generated_source(f)
    digest = hashlib.sha256((src + _DRIVER + " ".join(_CFLAGS) + ca.__version__ + _cpu_signature()).encode()
                            ).hexdigest()[:20]
    name = f"fsms_{digest}"
    loaded = LIBRARIES.get(name)
    if loaded is not None:
        return LoopRunner(loaded.function, loaded.backend, "loaded earlier in this process", loaded._loop)
    so = cache_dir() / f"{name}.so"
    note = f"cached {so}"
    try:
        if not so.exists():
            for hook in tuple(COMPILE_HOOKS):
                hook(so)
            failure = _compile_library(cc, src.replace(f.name(), name) + _driver_source(f, name), so)
            if failure:
                return LoopRunner(f, "casadi", failure)
            note = f"compiled {so}"
        runner = _load(name, so)
    except (OSError, RuntimeError, AttributeError, subprocess.SubprocessError) as exc:
        return LoopRunner(f, "casadi", f"compilation unavailable ({type(exc).__name__}: {exc})")
    LIBRARIES.put(name, runner)
    return LoopRunner(runner.function, runner.backend, note, runner._loop)


def _generated_source(f: ca.Function) -> str:
    """CasADi's C source of ``f`` (no header)."""
    with tempfile.TemporaryDirectory(prefix="fsms-cg-") as tmp:
        cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
        cg.add(f)
        cg.generate(tmp + os.sep)
        return Path(tmp, f"{f.name()}.c").read_text()


# --------------------------------------------------------------------------- the compiler
#: A build folder in the cache: ``.build-<pid of the compiling process>-<random>``.
_BUILD_PREFIX = ".build-"

#: The compiler's process-group leader: a shell that kills its whole group (the compiler
#: driver, ``cc1``, ``as``, ``ld``) when it gets SIGTERM, which the kernel sends it when the
#: Python thread that started it dies, even by SIGKILL (``PR_SET_PDEATHSIG``, set below).
_GROUP_LEADER = 'trap "kill -KILL 0" TERM; "$@" & wait $!'


def _die_with_parent(parent: int) -> Callable[[], None]:
    """``preexec_fn`` of the compiler's group leader: SIGTERM when the parent dies (Linux), exit if it already has.

    ``prctl`` is looked up here, in the parent: the child between ``fork`` and ``exec`` only
    calls it (no import, no allocation).
    """
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # pragma: no cover - not Linux: the timeout still holds
        prctl = None

    def setup() -> None:
        if prctl is not None:
            prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # pragma: no cover - the parent died before prctl
            os._exit(1)
    return setup


def _run_compiler(cmd: list[str], timeout: float) -> tuple[int, str]:
    """Run ``cmd`` in a new session under ``timeout`` seconds; its return code and stderr.

    The whole process group is killed on a timeout and on any interruption of this call
    (``KeyboardInterrupt``, ``SystemExit`` from :func:`~fsms_design.io.cleanup_on_sigterm`), so no compiler outlives
    the run.  A timeout returns code ``-9`` and says so in the text.
    """
    proc = subprocess.Popen(["/bin/sh", "-c", _GROUP_LEADER, "sh", *cmd], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_die_with_parent(os.getpid()))
    try:
        _, err = proc.communicate(timeout=timeout)
        return proc.returncode, err
    except subprocess.TimeoutExpired:
        return -9, f"C compiler still running after {timeout:g} s (stopped)"
    finally:
        if proc.poll() is None:
            _kill_group(proc)


def _kill_group(proc: subprocess.Popen[str]) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def _remove_stale_builds(folder: Path) -> None:
    """Remove build folders whose compiling process is gone (killed before it could clean up)."""
    for build in folder.glob(_BUILD_PREFIX + "*"):
        try:
            pid = int(build.name[len(_BUILD_PREFIX):].split("-")[0])
            os.kill(pid, 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(build, ignore_errors=True)
        except PermissionError:  # alive, another user's
            continue


def _compile_library(cc: str, src: str, so: Path) -> str:
    """Compile ``src`` to ``so`` through a private build folder; a failure in words ("" if none).

    The C file and the library are written in ``.build-<pid>-<random>/`` beside ``so``; the
    complete library is renamed to ``so`` (atomic, same folder) and the build folder is
    removed on success, on failure and on interruption alike.  A build folder left by a
    process killed outright (SIGKILL) is removed by the next compilation.
    """
    folder = so.parent
    folder.mkdir(parents=True, exist_ok=True)
    _remove_stale_builds(folder)
    with cleanup_on_sigterm():  # a SIGTERM now stops the compiler and removes the build folder
        return _build(cc, src, so, Path(tempfile.mkdtemp(prefix=f"{_BUILD_PREFIX}{os.getpid()}-", dir=folder)))


def _build(cc: str, src: str, so: Path, build: Path) -> str:
    """Compile in ``build`` and rename the library to ``so``; ``build`` is removed whatever happens."""
    try:
        c_file, lib = build / f"{so.stem}.c", build / so.name
        c_file.write_text(src)
        code, err = _run_compiler([cc, *_CFLAGS, "-o", str(lib), str(c_file), "-lm"], COMPILE_TIMEOUT_S)
        if code != 0:
            first = (err.strip().splitlines() or ["?"])[0]
            return first if code == -9 else f"C compiler failed: {first}"
        if not lib.is_file() or lib.stat().st_size == 0:
            return "C compiler failed: it wrote no library"
        os.replace(lib, so)
    finally:
        shutil.rmtree(build, ignore_errors=True)
    return ""
