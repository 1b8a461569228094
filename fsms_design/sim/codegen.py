"""The compiled fast path: a sample function as C, a C loop over the samples, a cache of libraries on disk.

A sample function ``F(c, in, p) -> (c', out)`` (:mod:`~fsms_design.sim.loops`) is
code-generated to C by CasADi, a C loop over the samples is appended, and the file is
compiled with the system C compiler into a shared library (``casadi.external`` loads ``F``,
``ctypes`` the loop: a ``mapaccum`` over the external costs ~5 µs per sample in call
overhead, the C loop ~0.5 µs in all for n = 3).  The library is cached under
``$FSMS_CACHE`` (default ``~/.cache/fsms-design``, :func:`cache_dir`) by a hash of its
source; the law's gains and the disturbance amplitude are inputs ``p``, so a new gain or
seed needs no new compilation.  Without a working compiler the same ``F`` runs in CasADi's
virtual machine (``mapaccum`` in chunks of :data:`VM_CHUNK`).  :class:`LoopRunner` runs
either.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..io import write_text_atomic
from .cache import LIBRARIES

Array = NDArray[np.float64]
#: Name of every sample function (renamed ``fsms_<hash>`` in its library).
FUNCTION_NAME = "fsms_sample"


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
    src = _generated_source(f)
    digest = hashlib.sha256((src + _DRIVER + " ".join(_CFLAGS) + ca.__version__).encode()).hexdigest()[:20]
    name = f"fsms_{digest}"
    loaded = LIBRARIES.get(name)
    if loaded is not None:
        return LoopRunner(loaded.function, loaded.backend, "loaded earlier in this process", loaded._loop)
    so = cache_dir() / f"{name}.so"
    note = f"cached {so}"
    try:
        if not so.exists():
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


def _compile_library(cc: str, src: str, so: Path) -> str:
    """Write ``src`` next to ``so`` and compile it to ``so`` atomically; a failure in words ("" if none)."""
    c_file = write_text_atomic(so.with_suffix(".c"), src)
    fd, tmp_so = tempfile.mkstemp(prefix=f".{so.stem}.", suffix=".so", dir=so.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *_CFLAGS, "-o", tmp_so, str(c_file), "-lm"], capture_output=True,
                              text=True, timeout=600, check=False)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["?"])[0]
            return f"C compiler failed: {first}"
        os.replace(tmp_so, so)
    finally:
        Path(tmp_so).unlink(missing_ok=True)
    return ""
