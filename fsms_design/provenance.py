"""What a study report and a benchmark report record about the software they ran on.

Kept apart from :mod:`fsms_design.report` so that the benchmarks need not import the report's
page and figure machinery (matplotlib, jinja2) for two provenance fields.
"""

from __future__ import annotations

import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

#: Packages whose versions every study and benchmark report records.
PACKAGES = ("fsms-design", "numpy", "scipy", "casadi", "control", "matplotlib", "cvxpy", "clarabel", "osqp", "daqp",
            "piqp", "do-mpc", "jinja2", "weasyprint", "pypdf", "tqdm", "dask", "distributed")
_ROOT = Path(__file__).resolve().parents[1]


@lru_cache(maxsize=1)
def git_commit() -> str:
    """``git describe --always --dirty`` of the source tree, or ``unknown`` (no git, not a checkout)."""
    try:
        out = subprocess.run(["git", "-C", str(_ROOT), "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=10, check=False)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@lru_cache(maxsize=1)
def _versions() -> tuple[tuple[str, str], ...]:
    out = []
    for name in PACKAGES:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, "not installed"))
    return tuple(out)


def package_versions() -> dict[str, str]:
    """Installed versions of :data:`PACKAGES` (``not installed`` where absent); a new dict each call."""
    return dict(_versions())
