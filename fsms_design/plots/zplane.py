"""The z-plane: eigenvalues of a sampled loop's one-period map in the unit circle with the grid of
constant damping (:func:`z_damping_spiral`) and constant ``ω_n T_s`` (:func:`z_frequency_curve`), and a
zoom on ``z = 1``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from .common import label, legend_below

Array = NDArray[np.float64]

# --------------------------------------------------------------------------- z-plane maps
#: Damping ratios of the z-plane grid's spirals drawn by :func:`z_plane_map` by default.
DEFAULT_Z_ZETAS: tuple[float, ...] = (0.0, 0.01, 0.05, 0.1, 0.2, 0.5, 0.8)
#: Values of ``ω_n T_s`` of the grid's constant-frequency curves in the full unit circle (``kπ/5``).
DEFAULT_WN_TS: tuple[float, ...] = tuple(k * np.pi / 5.0 for k in range(1, 6))


def z_damping_spiral(zeta: float, wn_ts_max: float | None = None, points: int = 400) -> NDArray[np.complex128]:
    """The constant-damping spiral ``z = exp(s T_s)``, ``s = ω_n(−ζ + j sqrt(1−ζ²))``, upper half plane.

    Parameters
    ----------
    zeta
        Damping ratio, ``0 <= ζ < 1``.
    wn_ts_max
        Largest ``ω_n T_s`` (default ``π / sqrt(1−ζ²)``, where the spiral meets the negative real axis:
        the Nyquist frequency of the damped oscillation).
    points
        Number of points.

    Returns
    -------
    ndarray of complex
        ``z`` for ``ω_n T_s`` from 0 up.
    """
    root = np.sqrt(1.0 - zeta**2)
    top = np.pi / root if wn_ts_max is None else min(float(wn_ts_max), np.pi / root)
    wt = np.linspace(0.0, top, points)
    return np.exp(wt * (-zeta + 1j * root))


def z_frequency_curve(wn_ts: float, points: int = 200) -> NDArray[np.complex128]:
    """The constant-natural-frequency curve ``z = exp(ω_n T_s(−ζ + j sqrt(1−ζ²)))``, upper half plane.

    Parameters
    ----------
    wn_ts
        ``ω_n T_s`` of the curve [1].
    points
        Number of points.

    Returns
    -------
    ndarray of complex
        ``z`` for ζ from 0 (on the unit circle) to 1 (on the positive real axis).
    """
    zeta = np.linspace(0.0, 1.0, points)
    return np.exp(float(wn_ts) * (-zeta + 1j * np.sqrt(1.0 - zeta**2)))


def z_damping(z: ArrayLike) -> Array:
    """The damping ratio of discrete poles, ``ζ = −ln|z| / sqrt(ln²|z| + (arg z)²)``.

    Parameters
    ----------
    z
        Poles of a sampled system (the principal branch of ``ln z`` is taken).

    Returns
    -------
    ndarray
        ``ζ`` of each (1 for ``z = 1``).
    """
    lz = np.log(np.asarray(z, complex))
    mag = np.abs(lz)
    return np.where(mag > 0, -lz.real / np.where(mag > 0, mag, 1.0), 1.0)


def z_plane_map(
    points: Mapping[str, ArrayLike],
    *,
    focus: ArrayLike | None = None,
    zetas: Sequence[float] = DEFAULT_Z_ZETAS,
    wn_ts: Sequence[float] = DEFAULT_WN_TS,
    title: str = "",
    markers: Sequence[str] = ("x", "o", "+", "s", "^", "d", "v"),
) -> Figure:
    """Discrete poles in the unit circle with the z-plane grid, and a zoom on ``z = 1`` around ``focus``.

    Parameters
    ----------
    points
        Label -> complex eigenvalues ``z`` of a one-period map (both halves of the plane).
    focus
        The poles the zoom (right panel, upper half plane) is fitted to, with ``z = 1`` (e.g. the beam
        modes of a short sample time, crowded at ``z = 1``); ``None`` draws the full circle only.
    zetas
        Damping ratios of the spirals ``z = e^{sT_s}`` along ``s = ω_n(−ζ + j sqrt(1−ζ²))``.
    wn_ts
        ``ω_n T_s`` of the constant-frequency curves of the full panel (the zoom picks its own).

    Notes
    -----
    The legend is below the axes; each set's entry counts its points beyond the zoom.
    """
    zoom = focus is not None and np.size(focus) > 0
    fig = Figure(figsize=(7.0, 4.3 + 0.2 * ((len(points) + 1) // 2)), layout="constrained")
    axes = fig.subplots(1, 2 if zoom else 1, squeeze=False)[0]
    allz = np.concatenate([np.atleast_1d(np.asarray(p, complex)) for p in points.values()] or [np.zeros(0)])
    r = max(1.05, 1.05 * float(np.max(np.abs(allz)))) if allz.size else 1.05
    full = (-r, r, -r, r)
    _z_grid(axes[0], zetas, wn_ts, full)
    _z_sets(axes[0], points, markers, None)
    axes[0].set_aspect("equal")
    axes[0].set_title("unit circle", fontsize=9)
    if zoom:
        view = _z_zoom_view(np.atleast_1d(np.asarray(focus, complex)))
        _z_grid(axes[1], zetas, _nice_wn_ts(view), view)
        _z_sets(axes[1], points, markers, view)
        axes[1].set_title("zoom on z = 1 (upper half)", fontsize=9)
        x0, y0, w, h = view[0], view[2], view[1] - view[0], view[3] - view[2]
        axes[0].add_patch(_rectangle(x0, y0, w, h))
    for ax in axes:
        ax.set_xlabel(label("real part Re z", "1"))
        ax.grid(True, alpha=0.25)
    axes[0].set_ylabel(label("imaginary part Im z", "1"))
    fig.suptitle(title or "z-plane map (dashed: constant ζ; dotted: constant ω_n T_s)", fontsize=10)
    legend_below(fig, [axes[-1]], fontsize=7.5)
    return fig


def _rectangle(x0: float, y0: float, w: float, h: float) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x0, y0), w, h, fill=False, ec="0.3", lw=0.8, ls="-", zorder=4)


def _z_zoom_view(focus: NDArray[np.complex128]) -> tuple[float, float, float, float]:
    """``(x_lo, x_hi, y_lo, y_hi)`` around ``z = 1`` and the upper-half ``focus`` poles, with a margin."""
    up = np.concatenate([focus, focus.conj()])
    up = up[up.imag >= 0]
    y_hi = 1.25 * max(float(np.max(up.imag)), 1e-6)
    x_lo = min(float(np.min(up.real)), 1.0)
    span = max(1.0 - x_lo, 0.02 * y_hi)
    return 1.0 - 1.6 * span, 1.0 + 0.5 * span, -0.05 * y_hi, y_hi


def _nice_wn_ts(view: tuple[float, float, float, float]) -> list[float]:
    """A few round ``ω_n T_s`` values of the constant-frequency curves crossing a zoom ``view``."""
    from matplotlib.ticker import MaxNLocator

    reach = float(np.hypot(view[3], 1.0 - view[0]))
    ticks = MaxNLocator(4).tick_values(0.0, reach)
    return [float(v) for v in ticks if 0.0 < v <= min(reach, np.pi)]


def _z_grid(ax: Any, zetas: Sequence[float], wn_ts: Sequence[float], view: tuple[float, float, float, float]) -> None:
    """Unit circle, constant-ζ spirals (dashed, labelled) and constant-``ω_n T_s`` curves (dotted, labelled)."""
    x_lo, x_hi, y_lo, y_hi = view
    th = np.linspace(0.0, 2.0 * np.pi, 720)
    ax.plot(np.cos(th), np.sin(th), color="k", lw=0.9, zorder=2)
    ax.axhline(0.0, color="k", lw=0.5)
    span = max(x_hi - x_lo, y_hi - y_lo)
    placed: list[complex] = []

    def note(text: str, at: complex, **kw: Any) -> None:  # a label unless it would overlap another
        if all(abs(at - b) > 0.06 * span for b in placed):
            placed.append(at)
            ax.annotate(text, (at.real, at.imag), fontsize=6, color="0.35", annotation_clip=True, **kw)

    for wt in wn_ts:
        zz = z_frequency_curve(wt)
        for sign in (1.0, -1.0):
            ax.plot(zz.real, sign * zz.imag, color="0.6", lw=0.6, ls=":", zorder=1)
        note(f"{wt:.3g}", zz[0] * (1.0 + 0.02 * span), ha="left", va="bottom")
    for z in zetas:
        zz = z_damping_spiral(z)
        for sign in (1.0, -1.0):
            ax.plot(zz.real, sign * zz.imag, color="0.55", lw=0.6, ls="--", zorder=1)
        inside = np.flatnonzero((zz.real >= x_lo) & (zz.real <= x_hi) & (zz.imag >= y_lo) & (zz.imag <= y_hi))
        if inside.size:  # in a zoom where the spiral leaves the view; in the circle where it crosses Re z = 0
            k = inside[-1] if y_hi < 1.0 else int(np.argmin(np.abs(np.angle(zz) - 0.5 * np.pi)))
            near_left = zz.real[k] - x_lo < 0.2 * (x_hi - x_lo)  # keep the label inside the view
            note(f"ζ={z:g}", complex(zz[k]), ha="left" if near_left else "right", va="top")
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)


def _z_sets(ax: Any, points: Mapping[str, ArrayLike], markers: Sequence[str],
            view: tuple[float, float, float, float] | None) -> None:
    """Each set in its colour and marker; with a ``view`` its label counts the points beyond it."""
    for i, (name, p) in enumerate(points.items()):
        p = np.atleast_1d(np.asarray(p, complex))
        extra = ""
        if view is not None:
            out = (p.real < view[0]) | (p.real > view[1]) | (p.imag < view[2]) | (p.imag > view[3])
            out = out & (p.imag >= 0)
            extra = f" ({int(np.sum(out))} beyond the zoom)" if np.any(out) else ""
        m = markers[i % len(markers)]
        face = "none" if m in "os^dv" else None
        ax.scatter(p.real, p.imag, marker=m, s=40, zorder=3, facecolors=face, label=f"{name} ({p.size} z){extra}",
                   edgecolors=f"C{i}" if face else None, color=None if face else f"C{i}")
