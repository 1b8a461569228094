"""Result cache: case outcomes stored under a hash of what determines them.

A case's key hashes its function's qualified name, its parameters (rigs as their full
``rig.to_dict()`` plus name and assumptions), its seed and the *code version*: the
package version and a hash of every source file of the package.  So re-running an
unchanged study reads every outcome back, while changing a rig, a study value or any
line of the package recomputes what it touches.  Failed outcomes are never stored.

Entries are pickles under ``<cache>/cases/<key[:2]>/<key>.pkl``, written atomically;
an unreadable entry counts as a miss.  The cache is local and trusted (it holds only
what this package wrote).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pickle
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..config import Rig
from ..io import write_atomic
from .core import Case, CaseOutcome

_PACKAGE = Path(__file__).resolve().parents[1]
#: Bump when the layout of cache entries changes.
CACHE_FORMAT = 1


@lru_cache(maxsize=1)
def code_version() -> str:
    """``<package version>+<sha256 of the package's .py and .toml files>`` (first 16 hex digits)."""
    h = hashlib.sha256()
    for p in sorted(_PACKAGE.rglob("*")):
        if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts:
            h.update(p.relative_to(_PACKAGE).as_posix().encode())
            h.update(b"\0")
            h.update(p.read_bytes())
            h.update(b"\0")
    return f"{__version__}+{h.hexdigest()[:16]}"


def canonical(obj: Any) -> Any:
    """A JSON-able, order-independent form of ``obj`` for hashing.

    Rigs become their full parameter dict with name and assumptions; dataclasses their
    fields; arrays their shape and values; floats are written with ``repr`` precision
    (``-0.0`` and ``0.0`` hash alike); functions their qualified name.
    """
    if isinstance(obj, Rig):
        return {"__rig__": canonical(obj.to_dict()), "name": obj.name,
                "assumptions": canonical(dict(obj.assumptions))}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__dataclass__": type(obj).__qualname__,
                **{f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, dict) or hasattr(obj, "items"):
        return {str(k): canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, list | tuple):
        return [canonical(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return {"__array__": list(obj.shape), "values": canonical(obj.ravel().tolist())}
    if isinstance(obj, np.generic):
        return canonical(obj.item())
    if isinstance(obj, float):
        if math.isnan(obj) or math.isinf(obj):
            return repr(obj)
        return repr(obj + 0.0)
    if isinstance(obj, Path):
        return str(obj)
    if callable(obj):
        return f"{obj.__module__}.{obj.__qualname__}"
    return obj


def digest(obj: Any) -> str:
    """sha256 hex digest of :func:`canonical` ``(obj)``."""
    text = json.dumps(canonical(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def case_key(case: Case, seed: int) -> str:
    """Cache key of ``case`` run with ``seed`` by this code version."""
    return digest({"format": CACHE_FORMAT, "code": code_version(), "func": case.func,
                   "params": case.params, "seed": seed})


def case_seed(study_seed: int, key: str) -> int:
    """The seed of case ``key``: 63 bits of sha256 of ``"<study seed>:<key>"``.

    It depends only on the study seed and the case key, not on the order or number of
    cases, so a case reproduces on its own.
    """
    return int.from_bytes(hashlib.sha256(f"{study_seed}:{key}".encode()).digest()[:8], "big") >> 1


class CaseCache:
    """Case outcomes on disk under ``root`` (``None``: no cache)."""

    def __init__(self, root: str | Path | None) -> None:
        self.root = None if root is None else Path(root)

    def _path(self, key: str) -> Path:
        assert self.root is not None
        return self.root / "cases" / key[:2] / f"{key}.pkl"

    def get(self, key: str) -> CaseOutcome | None:
        """The stored outcome for ``key`` (marked cached), or ``None``."""
        if self.root is None:
            return None
        try:
            with open(self._path(key), "rb") as fh:
                out = pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError, ValueError):
            return None
        if not isinstance(out, CaseOutcome) or not out.ok:
            return None
        return dataclasses.replace(out, cached=True)

    def put(self, key: str, outcome: CaseOutcome) -> None:
        """Store a successful outcome (failures are not cached)."""
        if self.root is None or not outcome.ok:
            return
        data = pickle.dumps(dataclasses.replace(outcome, cached=False), protocol=pickle.HIGHEST_PROTOCOL)
        write_atomic(self._path(key), lambda fh: fh.write(data))
