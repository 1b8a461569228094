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
