"""The repository is self-contained: no tracked file points outside it for its documentation.

The model notes, the corrections to the paper and the configuration schema live in
``docs/``; a reference to a folder beside the checkout or to a design note that is not
tracked would leave a clone or an installed package with a dangling pointer.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Spelled in pieces so this file does not match itself.
FORBIDDEN = re.compile("|".join(re.escape(s) for s in ("../" + "shared", "/work/" + "shared")))
DESIGN_NOTE = re.compile(r"\bDESIGN" + r"\.md\b")


def tracked_files() -> list[Path]:
    """Every file git tracks in this checkout (skipped where the checkout is not a git work tree)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git work tree")
    return [ROOT / name for name in out.decode().split("\0") if name]


def offending_lines(pattern: re.Pattern[str]) -> list[str]:
    """``path:line: text`` of every line of a tracked text file that matches ``pattern``."""
    hits = []
    for path in tracked_files():
        try:
            text = path.read_text("utf-8")
        except (UnicodeDecodeError, FileNotFoundError, IsADirectoryError):
            continue  # binary files (figures), or deleted but not yet staged
        for no, line in enumerate(text.splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{no}: {line.strip()}")
    return hits


def test_no_tracked_file_points_outside_the_repository() -> None:
    hits = offending_lines(FORBIDDEN)
    assert not hits, "tracked files refer to a folder outside the repository:\n" + "\n".join(hits)


def test_no_reference_to_an_untracked_design_note() -> None:
    if (ROOT / ("DESIGN" + ".md")).is_file():
        pytest.skip("the design note is part of the repository")
    hits = offending_lines(DESIGN_NOTE)
    assert not hits, "tracked files refer to a design note the repository does not have:\n" + "\n".join(hits)


def test_the_check_finds_a_reference() -> None:
    """The patterns match what they must (so the two tests above can fail)."""
    assert FORBIDDEN.search("see `../" + "shared/paper/x.md`")
    assert FORBIDDEN.search("/work/" + "shared/DESIGN" + ".md")
    assert DESIGN_NOTE.search("(DESIGN" + ".md item 4)")
    assert not FORBIDDEN.search("docs/model.rst item 4")
