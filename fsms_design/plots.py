"""Figures, separate from computation: each function takes results and returns a Figure.

Library code never calls ``show()``; the non-interactive Agg backend is used so figures
render headless (CI, servers).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from .modal import ModalResult


def convergence_figure(conv: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Relative frequency error of the assumed modes vs n, log axis, one line per mode and case."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2), layout="constrained")
    markers = "osd^v"
    for ci, (case, d) in enumerate(conv.items()):
        errs = np.asarray(d["errors"])
        n = np.arange(1, errs.shape[0] + 1)
        for k in range(errs.shape[1]):
            ok = np.isfinite(errs[:, k]) & (errs[:, k] > 0)
            ax.semilogy(n[ok], errs[ok, k], marker=markers[k % len(markers)], color=f"C{ci}",
                        linestyle=("-", "--", ":")[k % 3], label=f"{case}, mode {k + 1}")
    ax.set_xlabel("number of assumed modes n [1]")
    ax.set_ylabel("relative frequency error (assumed − exact)/exact [1]")
    ax.set_title("Assumed-mode convergence against the exact cantilever with tip mass")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncols=2)
    return fig


def mode_shape_figure(res: ModalResult, title: str = "") -> Figure:
    """Mode shapes along the beam (unit peak, tip positive)."""
    fig, ax = plt.subplots(figsize=(7.0, 3.6), layout="constrained")
    for k in range(min(res.n, 4)):
        ax.plot(res.x_m, res.mode_shapes[:, k],
                label=f"mode {k + 1}: {res.frequencies_rad_s[k]:.4g} rad/s ({res.frequencies_hz[k]:.3g} Hz)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("position along the beam x [m]")
    ax.set_ylabel("normalised deflection [1]")
    ax.set_title(f"Mode shapes, joint {res.joint}, n = {res.n}" + (f" ({title})" if title else ""))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
