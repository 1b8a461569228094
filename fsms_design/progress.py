"""Progress bars on the terminal: tqdm on stderr, shown only where a person is watching.

One rule for every long run (a study's cases, a simulation's samples): a bar appears on an
interactive terminal and never in CI (``CI`` set and not false) or when stderr is a file or
a pipe, so ``--json`` output and logs stay clean.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


def progress_enabled() -> bool:
    """Progress bars only on an interactive terminal, never in CI (``CI`` set and not false)."""
    ci = os.environ.get("CI", "").strip().lower()
    return sys.stderr.isatty() and ci in ("", "0", "false", "no")


@contextmanager
def progress_bar(total: int, desc: str, unit: str, enabled: bool, leave: bool = False) -> Iterator[Any]:
    """A tqdm bar of ``total`` ``unit`` on stderr (a silent one when not ``enabled``); closed on exit.

    ``leave``: keep the finished bar on the terminal.
    """
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not enabled, leave=leave,
               dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()
