"""Result cache: case outcomes stored under a hash of what determines them.

A case's key hashes its function's qualified name, its parameters (rigs as their full
``rig.to_dict()`` plus name and assumptions), its seed, the package version
(:func:`code_version`) and the *sources the case depends on* (:func:`case_sources`): the
case function's module and every module of the package it imports, transitively (an AST
scan of ``import`` and ``from ... import``, relative and inside functions included), plus
the package data those modules read (the presets).  So re-running an unchanged study reads
every outcome back, changing a rig, a study value or a line of code a case runs recomputes
that case, and editing what no case imports (report templates, the CLI, benchmarks) or a
kind the case is not part of recomputes nothing.  Failed outcomes are never stored.

Entries are pickles under ``<cache>/cases/<key[:2]>/<key>.pkl``, written atomically;
an unreadable entry counts as a miss.  The cache is local and trusted (it holds only
what this package wrote).
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import inspect
import json
import math
import pickle
import sys
from collections.abc import Callable, Mapping
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..config import Rig
from ..io import write_atomic
from .core import Case, CaseOutcome

_PACKAGE = Path(__file__).resolve().parents[1]
_NAME = "fsms_design"
#: Bump when the layout of cache entries changes.
CACHE_FORMAT = 1
#: Package data a module reads without importing it (``importlib.resources``): module -> globs.
DATA_READ_BY: Mapping[str, tuple[str, ...]] = {f"{_NAME}.config.loading": ("presets/*.toml",)}


def code_version() -> str:
    """The package version: the part of the code every case key shares (a release recomputes every case).

    What else a case's result depends on is hashed per case (:func:`case_sources`).
    """
    return __version__


@lru_cache(maxsize=1)
def package_digest() -> str:
    """``<package version>+<sha256 of the package's .py and .toml files>`` (first 16 hex digits).

    The whole package, for the reports' provenance and freshness (a template edit re-renders a
    report from cached cases); case keys use :func:`case_sources` instead.
    """
    files = [p for p in _PACKAGE.rglob("*") if p.suffix in (".py", ".toml") and "__pycache__" not in p.parts]
    return f"{__version__}+{_digest_files(_PACKAGE, sorted(files))}"


def case_sources(func: Callable[..., Any]) -> str:
    """Hash (16 hex digits) of the sources the case function ``func``'s result depends on.

    Its module's file and those of :func:`module_closure` (read from the package at
    ``_PACKAGE``), with the package data they read (:data:`DATA_READ_BY`).
    """
    return _sources_digest(func.__module__, str(_PACKAGE))


@cache
def _sources_digest(module: str, root: str) -> str:
    base = Path(root)
    files = set(module_closure(module, base).values())
    if _module_file(module, base) is None:  # a case function outside the package (a test's toy kind)
        files.add(_outside_file(module))
    return _digest_files(base, sorted(files))


def _outside_file(module: str) -> Path:
    """The source file of an imported module that is not part of the package."""
    return Path(inspect.getfile(sys.modules[module])).resolve()


def module_closure(module: str, root: Path) -> dict[str, Path]:
    """Package modules ``module`` imports, transitively: module name -> file (and the data files read).

    Follows every ``import`` and ``from ... import`` anywhere in a module (functions too),
    absolute or relative, that names a module of the package rooted at ``root``; a package's
    ``__init__`` counts only where a name is taken from it (``from ..design import tune``), not
    for a submodule below it (``from . import kinds``).  Data files of
    :data:`DATA_READ_BY` are added under their relative path.
    """
    todo = [module] if _module_file(module, root) else _imports(module, _outside_file(module), root)
    out: dict[str, Path] = {}
    while todo:
        name = todo.pop()
        path = _module_file(name, root)
        if name in out or path is None:
            continue
        out[name] = path
        todo += _imports(name, path, root)
    for name in [m for m in out if m in DATA_READ_BY]:
        for pattern in DATA_READ_BY[name]:
            out.update({p.relative_to(root).as_posix(): p for p in sorted(root.glob(pattern))})
    return out


def _module_file(name: str, root: Path) -> Path | None:
    """The file of package module ``name`` under ``root`` (``None``: not a module of the package)."""
    parts = name.split(".")
    if parts[0] != _NAME:
        return None
    base = root.joinpath(*parts[1:])
    for cand in (base.with_suffix(".py") if len(parts) > 1 else None, base / "__init__.py"):
        if cand is not None and cand.is_file():
            return cand
    return None


def _imports(name: str, path: Path, root: Path) -> list[str]:
    """Package modules named by the imports of module ``name`` (file ``path``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_bytes(), str(path))):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            target = ".".join([*base, *([node.module] if node.module else [])])
            subs = [f"{target}.{a.name}" for a in node.names if _module_file(f"{target}.{a.name}", root)]
            found += subs + ([target] if len(subs) < len(node.names) else [])  # names from target's own code
    return [m for m in found if m.split(".")[0] == _NAME]


def _digest_files(root: Path, files: list[Path]) -> str:
    h = hashlib.sha256()
    for p in files:
        rel = p.relative_to(root).as_posix() if p.is_relative_to(root) else p.name
        h.update(rel.encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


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
    """Cache key of ``case`` run with ``seed`` by this version of the code it runs."""
    return digest({"format": CACHE_FORMAT, "code": code_version(), "sources": case_sources(case.func),
                   "func": case.func, "params": case.params, "seed": seed})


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
