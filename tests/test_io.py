"""Output helpers: atomic writes (mode ``0o666`` less the umask, as any new file) and JSON conversion."""

from __future__ import annotations

import json
import math
import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fsms_design.frozen import FrozenMap
from fsms_design.io import finite_jsonable, write_atomic, write_json_atomic, write_text_atomic


@pytest.fixture
def umask() -> Iterator[None]:
    """Restore the process umask after a test sets it."""
    old = os.umask(0o022)
    os.umask(old)
    yield
    os.umask(old)


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077, 0o002])
def test_new_files_respect_the_umask(tmp_path: Path, umask: None, mask: int) -> None:
    os.umask(mask)
    paths = [write_text_atomic(tmp_path / "a.txt", "x"), write_json_atomic(tmp_path / "b" / "c.json", {"k": 1}),
             write_atomic(tmp_path / "d.bin", lambda fh: fh.write(b"\0"))]
    plain = tmp_path / "plain.txt"
    plain.write_text("x")  # what an ordinary open() creates under the same umask
    for p in paths:
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask == stat.S_IMODE(plain.stat().st_mode), p
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.txt", "b", "d.bin", "plain.txt"]  # no temp left


def test_temp_names_do_not_collide(tmp_path: Path) -> None:
    """Many writes of the same target leave exactly the last content and no temporary file."""
    target = tmp_path / "out.txt"
    for i in range(50):
        write_text_atomic(target, str(i))
    assert target.read_text() == "49" and [q.name for q in tmp_path.iterdir()] == ["out.txt"]


def test_finite_jsonable_gives_plain_json_without_non_finite_numbers() -> None:
    obj = {1: FrozenMap({"a": np.array([1.0, np.nan, np.inf])}), "c": complex(math.inf, 2.0),
           "z": np.complex64(1 - 2j), "b": (np.bool_(True), np.int32(3), np.float32(-np.inf)), "s": "x", "n": None}
    out = finite_jsonable(obj)
    assert out == {"1": {"a": [1.0, None, None]}, "c": [None, 2.0], "z": [1.0, -2.0], "b": [True, 3, None],
                   "s": "x", "n": None}
    assert type(out["b"][0]) is bool and type(out["b"][1]) is int
    assert json.loads(json.dumps(out, allow_nan=False)) == out


# --------------------------------------------------------------------------- refusing targets, output sets
@pytest.mark.parametrize("target", ["/dev/full", "/dev/null", "DIR", "LINK", "FIFO"])
def test_only_regular_files_or_new_paths_are_written(tmp_path: Path, target: str) -> None:
    """A device, a directory, a link or a FIFO is refused with one line naming it, and left as it was."""
    from fsms_design.errors import OutputError

    if target == "DIR":
        path = tmp_path / "d"
        path.mkdir()
    elif target == "LINK":
        real = tmp_path / "real.json"
        real.write_text("keep")
        path = tmp_path / "link.json"
        path.symlink_to(real)
    elif target == "FIFO":
        path = tmp_path / "fifo"
        os.mkfifo(path)
    else:
        path = Path(target)
    before = os.lstat(path)
    with pytest.raises(OutputError) as err:
        write_json_atomic(path, {"k": 1})
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg
    after = os.lstat(path)
    assert (after.st_mode, after.st_ino, after.st_rdev) == (before.st_mode, before.st_ino, before.st_rdev)
    if target == "LINK":
        assert (tmp_path / "real.json").read_text() == "keep"


def test_os_errors_become_one_line(tmp_path: Path) -> None:
    """A folder that cannot exist (under a regular file) and a full disk: one line with the path and reason."""
    import errno

    from fsms_design.errors import OutputError

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match=r"Not a directory|File exists") as err:
        write_text_atomic(blocker / "sub" / "a.txt", "x")
    assert "\n" not in str(err.value)

    def full(fh: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputError, match="No space left on device"):
        write_atomic(tmp_path / "b.bin", full)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # no temporary file left behind


def test_an_output_set_appears_together_or_not_at_all(tmp_path: Path) -> None:
    """Run twice into one folder, the second failing on its last file: the first run's set is intact."""
    import errno

    from fsms_design.errors import OutputError
    from fsms_design.io import OutputSet

    first = OutputSet(tmp_path)
    for name in ("series.csv", "series.npz", "summary.json"):
        first.add_text(name, f"run 1 {name}")
    paths = first.commit()
    assert {Path(p).read_text() for p in paths.values()} == {f"run 1 {n}" for n in paths}

    def full(fh: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    second = OutputSet(tmp_path)
    second.add_text("series.csv", "run 2")
    second.add_text("series.npz", "run 2")
    second.add("summary.json", full)
    with pytest.raises(OutputError, match="No space left on device"):
        second.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["series.csv", "series.npz", "summary.json"]
    for name in ("series.csv", "series.npz", "summary.json"):
        assert (tmp_path / name).read_text() == f"run 1 {name}"


def test_a_failed_rename_restores_the_earlier_set(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """If the second rename fails, the first file gets its earlier content back."""
    from fsms_design.errors import OutputError
    from fsms_design.io import OutputSet

    for name in ("a.txt", "b.txt"):
        (tmp_path / name).write_text("old")
    real_replace = os.replace
    def flaky(src: object, dst: object) -> None:
        if Path(str(dst)).name == "b.txt" and not str(src).endswith(".old"):
            raise OSError(5, "Input/output error")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    out = OutputSet(tmp_path)
    out.add_text("a.txt", "new")
    out.add_text("b.txt", "new")
    with pytest.raises(OutputError, match="Input/output error"):
        out.commit()
    monkeypatch.setattr(os, "replace", real_replace)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.txt": "old", "b.txt": "old"}
