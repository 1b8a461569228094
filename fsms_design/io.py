"""Output helpers: atomic file writes and JSON encoding of numpy values.

Files are written to a temporary file in the target folder and renamed into place, so
a failed or interrupted run never leaves a half-written output.
"""

from __future__ import annotations

import json
import math
import os
import secrets
from collections.abc import Callable, Mapping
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


def finite_jsonable(obj: Any) -> Any:
    """A plain JSON copy of ``obj`` with non-finite floats as ``None`` (JSON has no inf/NaN).

    Like :func:`to_jsonable`, and any mapping (not only ``dict``) becomes a ``dict`` with
    string keys, complex numbers ``[re, im]``.
    """
    if isinstance(obj, Mapping):
        return {str(k): finite_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_jsonable(obj.tolist())
    if isinstance(obj, complex | np.complexfloating):
        return [finite_jsonable(float(obj.real)), finite_jsonable(float(obj.imag))]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def dumps(obj: Any, indent: int | None = 2) -> str:
    """JSON text of ``obj``; non-finite floats are refused (they are not JSON)."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False)


#: Flags of the temporary file: new (never an existing file or link), write-only, binary.
_TMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)


def _open_temp(path: Path) -> tuple[int, Path]:
    """A new ``.<name>.<random>.tmp`` beside ``path``, created with mode ``0o666`` less the umask.

    :func:`tempfile.mkstemp` would create it ``0o600`` (owner only), which the rename would
    carry over to the output; ``os.open`` lets the kernel apply the umask (or the folder's
    default ACL) as for any file a program creates.
    """
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(tmp, _TMP_FLAGS, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {path}")  # pragma: no cover - 2^32 names


def write_atomic(path: str | Path, writer: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` through ``writer(fileobj)`` into a temporary file, then rename it.

    The file gets the usual mode of a new file (``0o666`` less the umask).

    Parameters
    ----------
    path
        Destination; its folder is created if needed.
    writer
        Called with a binary file object open for writing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _open_temp(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write an object as indented JSON atomically."""
    return write_text_atomic(path, dumps(obj) + "\n")
