"""Output helpers: the one writer of every output file, and JSON encoding of numpy values.

Every file the workbench writes goes through :func:`write_atomic` (one file) or
:class:`OutputSet` (the files of one run, which appear together or not at all):

- the target must be a regular file or a new path: a directory, a device (``/dev/full``),
  a FIFO or a symbolic link is refused, never replaced;
- the content is written to a temporary file in the target folder and renamed into place
  (``os.replace``, atomic on one file system), so a failed or interrupted run never leaves
  a half-written file; an :class:`OutputSet` writes *all* its files first and only then
  renames them, restoring the earlier versions if a rename fails;
- every operating-system error becomes one :class:`~fsms_design.errors.OutputError` line
  naming the path and the reason (the command line prints it and exits with status 2);
- a SIGTERM while the files are written and renamed ends the run through the same cleanups
  (:func:`cleanup_on_sigterm`): no temporary file is left, an earlier set stays whole.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import signal
import stat
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import OutputError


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


@contextmanager
def cleanup_on_sigterm() -> Iterator[None]:
    """Within the block, SIGTERM raises ``SystemExit(143)`` so the block's cleanups run; outside it, the default.

    For the short stretches that leave something behind when cut off: an output file being
    written and renamed (its temporary file), a compilation (the compiler's process group, its
    build folder).  Elsewhere SIGTERM keeps ending the process at once — a handler only runs
    between Python bytecodes, so it would wait out a long solver call.  Only in the main thread
    (signal handlers can only be set there); nested blocks keep the outer handler.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    try:
        previous = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # pragma: no cover - not the main interpreter
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def check_target(path: str | Path) -> Path:
    """Refuse an output path that exists and is not a regular file (``OutputError``, one line)."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise OutputError(f"output {str(path)!r}: {_reason(exc)}") from None
    if stat.S_ISLNK(st.st_mode):
        raise OutputError(f"output {str(path)!r}: is a symbolic link (expected a regular file or a new path)")
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file (a device, FIFO or socket)"
        raise OutputError(f"output {str(path)!r}: is {kind}; expected a regular file or a new path")
    return path


def _make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"output folder {str(folder)!r}: {_reason(exc)}") from None
    if not folder.is_dir():
        raise OutputError(f"output folder {str(folder)!r}: not a directory")


def writable_folder(folder: str | Path) -> Path:
    """Create ``folder`` if needed and check that a file can be created in it (``OutputError`` otherwise).

    For a command that writes into a folder after a long computation (a study's reports):
    a folder that cannot hold a file is refused in one line before the work starts.
    """
    folder = Path(folder)
    _make_folder(folder)
    try:
        fd, tmp = _open_temp(folder / "probe")
    except OSError as exc:
        raise OutputError(f"output folder {str(folder)!r}: cannot create a file in it ({_reason(exc)})") from None
    os.close(fd)
    tmp.unlink(missing_ok=True)
    return folder


def _write_temp(path: Path, writer: Callable[[IO[bytes]], None]) -> Path:
    """The content of ``path`` in a new temporary file beside it (removed again on any failure)."""
    try:
        fd, tmp = _open_temp(path)
    except OSError as exc:  # the folder refuses new files (read-only, full, a pseudo file system)
        raise OutputError(f"output {str(path)!r}: cannot create a file in {str(path.parent)!r} "
                          f"({_reason(exc)})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"output {str(path)!r}: {_reason(exc)}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def write_atomic(path: str | Path, writer: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` through ``writer(fileobj)`` into a temporary file, then rename it.

    The file gets the usual mode of a new file (``0o666`` less the umask).

    Parameters
    ----------
    path
        Destination (a regular file or a new path); its folder is created if needed.
    writer
        Called with a binary file object open for writing.

    Raises
    ------
    OutputError
        The target is not a regular file, or the folder, the write or the rename failed.
    """
    path = check_target(path)
    _make_folder(path.parent)
    with cleanup_on_sigterm():
        tmp = _write_temp(path, writer)
        try:
            os.replace(tmp, path)
        except BaseException as exc:
            tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise OutputError(f"output {str(path)!r}: {_reason(exc)}") from None
            raise
    return path


class OutputSet:
    """The files of one run, written together: all or none appear (module docstring).

    Parameters
    ----------
    folder
        Where the files go (created if needed).

    Examples
    --------
    >>> import tempfile
    >>> out = OutputSet(tempfile.mkdtemp())
    >>> out.add_text("a.txt", "one")
    >>> out.add_json("b.json", {"x": 1})
    >>> sorted(out.commit())
    ['a.txt', 'b.json']
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self._writers: dict[str, Callable[[IO[bytes]], None]] = {}

    def add(self, name: str, writer: Callable[[IO[bytes]], None]) -> None:
        """Add the file ``name`` (inside the folder) written by ``writer(fileobj)``."""
        if Path(name).name != name or name in ("", ".", ".."):
            raise ValueError(f"output name {name!r}: expected a plain file name")
        self._writers[name] = writer

    def add_text(self, name: str, text: str) -> None:
        """Add a UTF-8 text file."""
        data = text.encode("utf-8")
        self.add(name, lambda fh: fh.write(data))

    def add_json(self, name: str, obj: Any) -> None:
        """Add an indented JSON file (non-finite floats refused, as :func:`dumps`)."""
        self.add_text(name, dumps(obj) + "\n")

    def paths(self) -> dict[str, str]:
        """Where each file will be (or was) written."""
        return {name: str(self.folder / name) for name in self._writers}

    def commit(self) -> dict[str, str]:
        """Write every file to a temporary name, then rename them all into place.

        Returns the paths by name.  On any failure nothing of the set is left: temporary
        files are removed and files already renamed get their earlier content back.
        """
        targets = {name: check_target(self.folder / name) for name in self._writers}
        _make_folder(self.folder)
        temps: dict[str, Path] = {}
        with cleanup_on_sigterm():
            try:
                for name, writer in self._writers.items():
                    temps[name] = _write_temp(targets[name], writer)
                self._move_in(targets, temps)
            finally:
                for tmp in temps.values():
                    tmp.unlink(missing_ok=True)
        return {name: str(p) for name, p in targets.items()}

    @staticmethod
    def _move_in(targets: dict[str, Path], temps: dict[str, Path]) -> None:
        """Rename the temporary files over their targets, keeping backups until all are in."""
        backups: dict[str, Path] = {}
        moved: list[str] = []
        current = ""
        try:
            for current, tmp in temps.items():
                target = targets[current]
                if target.exists():
                    backup = tmp.with_name(tmp.name + ".old")
                    os.replace(target, backup)
                    backups[current] = backup
                os.replace(tmp, target)
                moved.append(current)
        except OSError as exc:
            for done in moved:
                targets[done].unlink(missing_ok=True)
            for done, backup in backups.items():
                os.replace(backup, targets[done])
            raise OutputError(f"output {str(targets[current])!r}: {_reason(exc)}") from None
        for backup in backups.values():
            backup.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write an object as indented JSON atomically."""
    return write_text_atomic(path, dumps(obj) + "\n")
