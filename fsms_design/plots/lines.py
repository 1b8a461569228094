"""Line figures: convergence on log axes, mode shapes against the exact ones, y against x, Monte Carlo
distributions as empirical CDFs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from .common import _figure, label, legend_below

Array = NDArray[np.float64]

# --------------------------------------------------------------------------- convergence
def convergence_figure(
    curves: Mapping[str, tuple[ArrayLike, ArrayLike]],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    loglog: bool = True,
) -> Figure:
    """Errors against a refinement parameter on log axes (non-positive errors are not drawn).

    Parameters
    ----------
    curves
        Label -> ``(x, error)``.  Labels sharing the text before ``", "`` share a colour,
        the rest picks the line style and marker (e.g. ``"unitau/locked, mode 2"``).
    xlabel, ylabel
        Axis labels with units.
    """
    fig, (ax,) = _figure(7.0, 4.6)
    groups: dict[str, int] = {}
    subs: dict[str, int] = {}
    styles = ("-", "--", ":", "-.")
    marks = "osd^v<>"
    for name, (x, e) in curves.items():
        g, _, s = name.partition(", ")
        gi = groups.setdefault(g, len(groups))
        si = subs.setdefault(s, len(subs))
        x = np.asarray(x, float)
        e = np.asarray(e, float)
        ok = np.isfinite(e) & (e > 0)
        ax.plot(x[ok], e[ok], color=f"C{gi % 10}", ls=styles[si % 4], marker=marks[si % len(marks)],
                ms=4, lw=1.0, label=name, fillstyle="none")
    ax.set_yscale("log")
    if loglog:
        ax.set_xscale("log")
        xs = np.concatenate([np.asarray(x, float) for x, _ in curves.values()] or [np.ones(1)])
        ticks = np.unique(xs[np.isfinite(xs) & (xs > 0)])
        if 0 < ticks.size <= 16:
            ax.set_xticks(ticks, [f"{v:g}" for v in ticks])
            ax.minorticks_off()
            ax.grid(True, which="major", alpha=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    legend_below(fig, [ax], fontsize=6.5)
    return fig


# --------------------------------------------------------------------------- mode shapes
def mode_shapes_figure(x: ArrayLike, approx: ArrayLike, exact: ArrayLike | None = None, *,
                       labels: Sequence[str] = (), title: str = "", approx_label: str = "assumed modes",
                       exact_label: str = "exact") -> Figure:
    """Mode shapes along the beam (columns of ``approx``/``exact``, unit peak) and their difference."""
    x = np.asarray(x, float)
    a = np.asarray(approx, float)
    rows = 2 if exact is not None else 1
    fig, axes = _figure(7.0, 5.4 if rows == 2 else 3.6, rows=rows)
    ax = axes[0]
    for k in range(a.shape[1]):
        lab = labels[k] if k < len(labels) else f"mode {k + 1}"
        ax.plot(x, a[:, k], color=f"C{k}", lw=1.2, label=f"{lab} ({approx_label})")
        if exact is not None:
            e = np.asarray(exact, float)
            ax.plot(x[::5], e[::5, k], color=f"C{k}", ls="none", marker="o", ms=3.5, fillstyle="none",
                    label=f"{lab} ({exact_label})")
            axes[1].plot(x, a[:, k] - e[:, k], color=f"C{k}", lw=1.0, label=lab)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel(label("normalised deflection", "1"))
    legend_below(fig, [ax])  # the difference panel's curves have the same colours
    if title:
        ax.set_title(title)
    if exact is not None:
        axes[1].axhline(0.0, color="k", lw=0.5)
        axes[1].set_ylabel(label(f"{approx_label} − {exact_label}", "1"))
    axes[-1].set_xlabel(label("position along the beam x", "m"))
    return fig


# --------------------------------------------------------------------------- lines and distributions
def line_figure(
    curves: Mapping[str, tuple[ArrayLike, ArrayLike]],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    logx: bool = False,
    logy: bool = False,
    identity: bool = False,
    markers: bool = True,
) -> Figure:
    """Curves ``label -> (x, y)`` on linear (or log) axes; ``identity`` adds the dashed ``y = x`` line."""
    fig, (ax,) = _figure(7.0, 4.4)
    lo, hi = np.inf, -np.inf
    for i, (name, (x, y)) in enumerate(curves.items()):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        ax.plot(x, y, color=f"C{i % 10}", marker="osd^v<>"[i % 7] if markers else None, ms=4, lw=1.1,
                fillstyle="none", label=name)
        if x.size:
            lo, hi = min(lo, np.nanmin(x)), max(hi, np.nanmax(x))
    if identity and np.isfinite(lo):
        ax.plot([lo, hi], [lo, hi], color="0.4", ls="--", lw=0.8, label="y = x")
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    legend_below(fig, [ax], fontsize=7.5)
    return fig


def ecdf(samples: ArrayLike) -> tuple[Array, Array]:
    """Sorted finite samples and their empirical CDF ``i/N`` (i = 1..N)."""
    v = np.sort(np.asarray(samples, float).ravel())
    v = v[np.isfinite(v)]
    return v, np.arange(1, v.size + 1) / max(v.size, 1)


def distribution_figure(samples: Mapping[str, ArrayLike], *, xlabel: str, title: str = "",
                        percentiles: Sequence[float] = (5.0, 50.0, 95.0), reference: float | None = None,
                        reference_label: str = "target") -> Figure:
    """Empirical CDFs of sample sets ``label -> values`` with their percentiles marked (Monte Carlo)."""
    fig, (ax,) = _figure(7.0, 4.4)
    for i, (name, vals) in enumerate(samples.items()):
        x, f = ecdf(vals)
        if x.size == 0:
            continue
        pct = np.percentile(x, percentiles)
        ax.step(x, f, where="post", color=f"C{i % 10}", lw=1.2,
                label=f"{name} (N = {x.size}; " + ", ".join(f"P{p:g} = {v:.4g}" for p, v in
                                                          zip(percentiles, pct, strict=True)) + ")")
        ax.plot(pct, np.asarray(percentiles) / 100.0, ls="none", marker="|", ms=10, color=f"C{i % 10}")
    if reference is not None:
        ax.axvline(reference, color="k", ls="--", lw=0.8, label=f"{reference_label} = {reference:g}")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(label("empirical cumulative probability", "1"))
    if title:
        ax.set_title(title)
    legend_below(fig, [ax])
    return fig
