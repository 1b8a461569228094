"""What every figure shares: the figure factory, legends below the axes, axis labels with units."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

Array = NDArray[np.float64]

def _figure(width: float = 7.0, height: float = 4.2, rows: int = 1, sharex: bool = True) -> tuple[Figure, list]:
    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    return fig, list(axes)


def legend_below(fig: Figure, axes: Sequence[Any], fontsize: float = 7.0) -> None:
    """One figure legend below the axes (never over the data) with every labelled artist of ``axes`` once
    (the first of each label); one to three columns by the length of the labels."""
    entries: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(lab, h)
    if not entries:
        return
    longest = max(len(lab) for lab in entries)
    ncols = 1 if longest > 60 else 2 if longest > 32 else 3
    fig.legend(list(entries.values()), list(entries), loc="outside lower center", ncols=min(ncols, len(entries)),
               fontsize=fontsize)


def label(name: str, unit: str) -> str:
    """Axis label ``name [unit]`` (``[1]`` for dimensionless quantities)."""
    return f"{name} [{unit or '1'}]"

def _major_grid(*axes: Any) -> None:
    """Grid lines at the major ticks only: on log axes of many decades the minor grid costs more to draw than the
    data and does not help reading it."""
    for ax in axes:
        ax.grid(False, which="minor")
        ax.grid(True, which="major", alpha=0.3)
