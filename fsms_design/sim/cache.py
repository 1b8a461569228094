"""The simulator's in-memory caches: a bounded LRU mapping, the built sample functions, the loaded libraries.

Building a sample function (the SX graph, its C source and its hash) costs about as much
as running 40 s of the ideal loop, so the built runners are kept in memory
(:func:`function_cache_info`, :func:`clear_function_cache`, at most
:data:`FUNCTION_CACHE_SIZE`, least recently used dropped) under a key of everything the
graph depends on: the loop kind, the rig and ``n``, ``Ts``, the substeps, the disturbance's
kind, width and start, ``q_r0``, the estimator (realistic loop), the backend and the law's
*structure* (:func:`law_structure_key`).  The numbers that are inputs of the function — the
law's gains, the disturbance amplitude, the noise (seed), the initial state — are not part
of the key, so a new gain, amplitude or seed reuses the built function and gives
bit-identical results to a fresh build.  A law without a known structure is built every
time.  The CVODES problem and the split functions of the Python loop are cached the same
way.  Loaded shared libraries are kept by the hash of their source
(:data:`LIBRARIES`, :func:`~fsms_design.sim.codegen.compile_function`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

from ..controller import Eq28Law, LinearLaw

#: Most built sample functions (and CVODES / split-function sets) kept in memory.
FUNCTION_CACHE_SIZE = 32
#: Most loaded shared libraries kept by :func:`~fsms_design.sim.codegen.compile_function` (by source hash).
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


#: Structure key -> built runner or function set (sample functions, CVODES problems, split functions).
FUNCTIONS = LruCache(FUNCTION_CACHE_SIZE)
#: Source hash -> runner of a loaded shared library.
LIBRARIES = LruCache(LIBRARY_CACHE_SIZE)


def function_cache_info() -> dict[str, int]:
    """Size, bound, hits and misses of the in-memory cache of built sample functions."""
    return FUNCTIONS.info()


def clear_function_cache() -> None:
    """Forget every built sample function and loaded library (the on-disk cache stays)."""
    FUNCTIONS.clear()
    LIBRARIES.clear()


def cached(key: Hashable | None, build: Callable[[], Any],
           keep: Callable[[Any], bool] = lambda _v: True) -> tuple[Any, str]:
    """``build()`` or its earlier value under ``key``, and ``"hit"``, ``"miss"`` or ``"off"`` (no key).

    A built value is stored only if ``keep(value)`` (a compilation fallback is not, so the
    next call tries to compile again).
    """
    if key is None:
        return build(), "off"
    value = FUNCTIONS.get(key)
    if value is not None:
        return value, "hit"
    value = build()
    if keep(value):
        FUNCTIONS.put(key, value)
    return value, "miss"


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
