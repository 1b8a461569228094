"""Poles on the s-plane (:func:`pole_map`, the damping cone) and on the damping–frequency chart
(:func:`pole_chart`, :func:`locus_chart`: a root locus over a design parameter)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from .common import _figure, _major_grid, label, legend_below

Array = NDArray[np.float64]

#: Damping ratios of the cone lines drawn by :func:`pole_map` by default.
DEFAULT_ZETAS: tuple[float, ...] = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)

# --------------------------------------------------------------------------- pole maps
def damping_ray(zeta: float, radius: float) -> tuple[Array, Array]:
    """End points of the constant-damping ray ``s = ω(−ζ + j sqrt(1−ζ²))``, ω in [0, radius]."""
    w = np.array([0.0, radius])
    return -zeta * w, np.sqrt(1.0 - zeta**2) * w


def pole_map(
    poles: Mapping[str, ArrayLike],
    *,
    zetas: Sequence[float] = DEFAULT_ZETAS,
    omegas: Sequence[float] = (),
    title: str = "",
    upper_half: bool = False,
    markers: Sequence[str] = ("x", "o", "+", "s", "^", "d", "v"),
    focus: ArrayLike | None = None,
) -> Figure:
    """Poles in the s-plane with the damping cone.

    Parameters
    ----------
    poles
        Label -> complex poles [rad/s].  Open markers for ``o``/``s``/... so coincident sets stay visible.
    zetas
        Damping ratios of the rays ``ζ = −Re s/|s|`` drawn through the origin (labelled).
    omegas
        Natural frequencies [rad/s] of the constant-``|s|`` arcs.
    upper_half
        Show only ``Im s >= 0`` (one pole of each pair).
    focus
        The poles the view is fitted to (e.g. the beam modes; default all): a fast joint or estimator pole
        would crush the beam modes into the origin.  Each set's legend entry counts its poles beyond the view.

    Notes
    -----
    The legend is a figure legend below the axes, never over the data.
    """
    fig, (ax,) = _figure(7.0, 4.6 + 0.2 * ((len(poles) + 2) // 3))
    allp = np.concatenate([np.atleast_1d(np.asarray(p, complex)) for p in poles.values()] or [np.zeros(0)])
    view = _pole_view(allp if focus is None else np.atleast_1d(np.asarray(focus, complex)))
    x_lo, x_hi, y_hi = view
    _damping_rays(ax, zetas, view, upper_half)
    th = np.linspace(np.pi / 2, np.pi, 200)
    for w in omegas:
        for sign in ((1.0,) if upper_half else (1.0, -1.0)):
            ax.plot(w * np.cos(th), sign * w * np.sin(th), color="0.7", lw=0.6, ls=":", zorder=1)
    _pole_sets(ax, poles, markers, view, upper_half)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(0.0 if upper_half else -y_hi, y_hi)
    ax.set_xlabel(label("real part Re s", "rad/s"))
    ax.set_ylabel(label("imaginary part Im s", "rad/s"))
    ax.set_title(title or "Pole map (dashed: constant damping ratio ζ)")
    if poles:
        # Outside the axes (below them), so that no pole can be hidden behind the legend:
        # the poles of a map cluster anywhere, e.g. near the imaginary axis at the top.
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=min(len(poles), 3),
                   fontsize=8)
    return fig


def pole_chart(
    poles: Mapping[str, ArrayLike],
    *,
    title: str = "",
    target: float | None = None,
    markers: Sequence[str] = ("x", "o", "+", "s", "^", "d", "v"),
) -> Figure:
    """Damping ratio against natural frequency of each oscillatory pole (one of each pair), log frequency axis.

    Unlike a linear s-plane map, modes from 10 to 1000 rad/s are all readable; ``ζ = −Re s/|s|``,
    ``ω = |s|``.  Real poles (no oscillation) are left out and counted in their set's legend entry.
    The damping axis is logarithmic when every ratio is positive, else symmetric-logarithmic
    (linear within ±10⁻³) so that an unstable pole (ζ < 0) shows below the dotted ζ = 0 line.
    ``target`` draws the dashed damping target.  The legend is below the axes.
    """
    fig, (ax,) = _figure(7.0, 4.4 + 0.2 * ((len(poles) + 2) // 3))
    all_z = []
    for i, (name, p) in enumerate(poles.items()):
        p = np.atleast_1d(np.asarray(p, complex))
        osc = p[p.imag > 1e-9 * np.maximum(1.0, np.abs(p))]
        w, z = np.abs(osc), -osc.real / np.maximum(np.abs(osc), 1e-300)
        all_z += list(z)
        real = int(np.sum(np.abs(p.imag) <= 1e-9 * np.maximum(1.0, np.abs(p))))
        m = markers[i % len(markers)]
        face = "none" if m in "os^dv" else None
        ax.scatter(w, z, marker=m, s=46, zorder=3, facecolors=face, edgecolors=f"C{i}" if face else None,
                   color=None if face else f"C{i}", label=name + (f" ({real} real poles not shown)" if real else ""))
    if target is not None:
        ax.axhline(target, color="k", ls="--", lw=0.9, label=f"target ζ = {target:g}")
    _zeta_omega_axes(ax, all_z, ":")
    ax.set_title(title or "Damping ratio against frequency of each mode")
    legend_below(fig, [ax], fontsize=8)
    return fig


def _zeta_omega_axes(ax: Any, zetas: Sequence[float], zero_style: str) -> None:
    """The ζ–ω chart's axes: log frequency, log damping (symlog with a ζ = 0 line when a pole is unstable)."""
    ax.set_xscale("log")
    if len(zetas) and min(zetas) <= 0.0:
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.axhline(0.0, color="0.3", ls=zero_style, lw=0.8, label="ζ = 0 (below: unstable)")
    else:
        ax.set_yscale("log")
    ax.set_xlabel(label("natural frequency |s|", "rad/s"))
    ax.set_ylabel(label("damping ratio ζ = −Re s / |s|", "1"))


def _pole_sets(ax: Any, poles: Mapping[str, ArrayLike], markers: Sequence[str], view: tuple[float, float, float],
               upper_half: bool) -> None:
    """Each pole set in its colour and marker; its legend entry counts the poles beyond the view."""
    x_lo, x_hi, y_hi = view
    for i, (name, p) in enumerate(poles.items()):
        p = np.atleast_1d(np.asarray(p, complex))
        if upper_half:
            p = p[p.imag >= 0]
        beyond = int(np.sum((p.real < x_lo) | (p.real > x_hi) | (np.abs(p.imag) > y_hi)))
        m = markers[i % len(markers)]
        face = "none" if m in "os^dv" else None
        ax.scatter(p.real, p.imag, marker=m, s=46, zorder=3, facecolors=face,
                   label=name + (f" ({beyond} beyond the view)" if beyond else ""),
                   edgecolors=f"C{i}" if face else None, color=None if face else f"C{i}")


def _pole_view(p: Array) -> tuple[float, float, float]:
    """``(x_lo, x_hi, y_hi)`` of a pole map showing the poles ``p`` with a margin."""
    r_max = float(np.max(np.abs(p))) if p.size else 1.0
    re_min = float(np.min(p.real)) if p.size else -1.0
    x_lo = 1.3 * min(re_min, -1e-3 * r_max)
    return x_lo, 0.15 * abs(x_lo), 1.12 * max(r_max, 1e-12)


def _damping_rays(ax: Any, zetas: Sequence[float], view: tuple[float, float, float], upper_half: bool) -> None:
    """The dashed constant-ζ rays, each labelled where it leaves the box (unless it would overlap another)."""
    x_lo, x_hi, y_hi = view
    radius = 2.0 * np.hypot(x_lo, y_hi)
    placed: list[tuple[float, float]] = []
    for z in zetas:
        xs, ys = damping_ray(z, radius)
        for sign in ((1.0,) if upper_half else (1.0, -1.0)):
            ax.plot(xs, sign * ys, color="0.55", lw=0.7, ls="--", zorder=1)
        t_top = y_hi / np.sqrt(1 - z**2)
        xl, yl = (-z * t_top, 0.97 * y_hi) if -z * t_top > x_lo else (0.98 * x_lo, 0.98 * x_lo * np.sqrt(1 - z**2) / -z)
        if all(abs(xl - a) > 0.08 * (x_hi - x_lo) or abs(yl - b) > 0.06 * y_hi for a, b in placed):
            placed.append((xl, yl))
            ax.annotate(f"ζ={z:g}", (xl, yl), fontsize=7, color="0.35", ha="left" if xl == 0.98 * x_lo else "center",
                        va="top")


def locus_chart(loci: Mapping[str, ArrayLike], *, parameter: ArrayLike, parameter_name: str = "target ζ",
                branches: Sequence[str] = (), reference: ArrayLike | None = None,
                reference_label: str = "open loop", title: str = "", levels: bool = True) -> Figure:
    """A root locus over a design parameter on the damping-ratio–frequency chart of :func:`pole_chart`.

    Parameters
    ----------
    loci
        Label -> ``(len(parameter), m)`` complex poles (one of each pair; a column is one branch, e.g. a beam
        mode) [rad/s]; a marker and colour per label, a line style per branch.
    parameter
        The swept values, ascending; arrows point along increasing values, the first point of a branch is
        filled.
    branches
        Names of the branches (columns), each shown in the legend by its line style.
    reference
        Poles drawn as black stars (e.g. the open loop, where the locus starts as the parameter → 0).
    levels
        Dotted horizontals at the parameter values (when the parameter is a damping ratio).
    """
    fig, (ax,) = _figure(7.0, 4.8 + 0.2 * ((len(loci) + 2) // 3))
    _major_grid(ax)
    par = np.asarray(parameter, float)
    all_z: list[float] = []
    for i, (name, p) in enumerate(loci.items()):
        p = np.asarray(p, complex).reshape(par.size, -1)
        w, z = np.abs(p), -p.real / np.maximum(np.abs(p), 1e-300)
        all_z += list(z.ravel())
        # open markers shrinking from set to set: where methods coincide they nest instead of hiding each other
        color, m, ms = f"C{i % 10}", "osd^v<>"[i % 7], max(3.5, 9.0 - 1.5 * i)
        for b in range(p.shape[1]):
            ax.plot(w[:, b], z[:, b], color=color, ls=("-", "--", ":", "-.")[b % 4], lw=0.9, marker=m, ms=ms,
                    fillstyle="none", label=name if b == 0 else None)
            ax.plot(w[:1, b], z[:1, b], ls="none", marker=m, ms=ms, color=color)
            for k in range(par.size - 1):  # an arrowhead at each segment's end: the direction of increase
                ax.annotate("", xy=(w[k + 1, b], z[k + 1, b]), xytext=(w[k, b], z[k, b]),
                            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 0.0, "shrinkA": 0,
                                        "shrinkB": 4, "mutation_scale": 9})
    for b, name in enumerate(branches):
        ax.plot([], [], color="0.2", ls=("-", "--", ":", "-.")[b % 4], lw=0.9, label=name)
    if reference is not None:
        r = np.atleast_1d(np.asarray(reference, complex))
        ax.plot(np.abs(r), -r.real / np.abs(r), ls="none", marker="*", ms=9, color="k", label=reference_label)
        all_z += list(-r.real / np.abs(r))
    if levels:
        for v in par:
            ax.axhline(v, color="0.45", ls=":", lw=0.8)
        ax.plot([], [], color="0.45", ls=":", lw=0.8,
                label=f"{parameter_name} = " + ", ".join(f"{v:g}" for v in par))
    _zeta_omega_axes(ax, all_z, "-.")
    ax.set_title(title or f"Closed-loop poles as the {parameter_name} increases (arrows; filled: the first)")
    legend_below(fig, [ax], fontsize=7.5)
    return fig
