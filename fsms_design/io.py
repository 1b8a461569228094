"""Output helpers: atomic file writes and JSON encoding of numpy values.

Files are written to a temporary file in the target folder and renamed into place, so
a failed or interrupted run never leaves a half-written output.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (and tuples) recursively to plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def dumps(obj: Any, indent: int | None = 2) -> str:
    """JSON text of ``obj``; non-finite floats are refused (they are not JSON)."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False)


def write_atomic(path: str | Path, writer: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` through ``writer(fileobj)`` into a temporary file, then rename it.

    Parameters
    ----------
    path
        Destination; its folder is created if needed.
    writer
        Called with a binary file object open for writing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write an object as indented JSON atomically."""
    return write_text_atomic(path, dumps(obj) + "\n")
