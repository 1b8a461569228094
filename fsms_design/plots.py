"""Reusable figures in the field's conventions; each function takes arrays and returns a Figure.

- :func:`pole_map`: s-plane poles with the constant-damping rays (the damping cone) and
  optional constant-frequency arcs;
- :func:`z_plane_map`: the eigenvalues of a sampled loop's one-period map in the unit circle
  with the z-plane grid (:func:`z_damping_spiral`, :func:`z_frequency_curve`) and a zoom on
  ``z = 1``;
- :func:`time_response_figure`: stacked time responses with envelopes (± an exponential
  decay or a measured peak envelope) and bands (e.g. Monte Carlo percentiles);
- :func:`convergence_figure`: errors on log axes;
- :func:`mode_shapes_figure`: approximate vs exact mode shapes and their difference;
- :func:`line_figure`: y against x for several curves (e.g. realised vs designed damping,
  with the ``y = x`` reference);
- :func:`distribution_figure`: Monte Carlo distributions as empirical CDFs with percentiles;
- :func:`bode_figure`: Bode plots of loops with their gain and phase margins marked (:class:`Margins`);
- :func:`magnitude_figure`: frequency-response magnitudes on log-log axes with marked frequencies;
- :func:`locus_chart`: a root locus over a design parameter on the damping–frequency chart.

Figures are built with :class:`matplotlib.figure.Figure` directly (no pyplot state, no
``show()``, any backend or none); axis labels always carry units in brackets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Damping ratios of the cone lines drawn by :func:`pole_map` by default.
DEFAULT_ZETAS: tuple[float, ...] = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)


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


# --------------------------------------------------------------------------- time responses
@dataclass(frozen=True)
class Trace:
    """One time series of a panel.

    Attributes
    ----------
    label
        Legend entry.
    t, y
        Time [s] and values (in the panel's unit); ``y = None`` draws only the envelope.
    envelope
        ``e(t)`` drawn as ``±e`` (dashed, black over a drawn signal), or a pair ``(lower, upper)``;
        ``None`` for none.
    envelope_label
        Legend entry of the envelope.
    band
        ``(lower, upper)`` shaded (e.g. 5–95 % of a Monte Carlo set).
    band_label
        Legend entry of the band.
    color, width, alpha, style
        Line colour (default the panel's ``C<i>`` of the trace), width, opacity and line style (default
        :data:`TRACE_STYLES` by position), e.g. a raw signal faint under its filtered version.
    """

    label: str
    t: ArrayLike
    y: ArrayLike | None
    envelope: ArrayLike | tuple[ArrayLike, ArrayLike] | None = None
    envelope_label: str = "envelope"
    band: tuple[ArrayLike, ArrayLike] | None = None
    band_label: str = ""
    color: str | None = None
    width: float | None = None
    alpha: float = 1.0
    style: Any = None


@dataclass(frozen=True)
class Panel:
    """A stacked axis of :func:`time_response_figure`: quantity, unit and traces.

    ``inset`` is a time window ``(t0, t1)`` [s] drawn again, zoomed, in an inset axes placed in the
    corner of the panel its traces leave emptiest (:func:`emptiest_corner`); ``inset_label`` titles it.
    """

    quantity: str
    unit: str
    traces: Sequence[Trace]
    inset: tuple[float, float] | None = None
    inset_label: str = ""


#: Line styles of the traces of a panel, in order (the envelopes are black dashed lines).
TRACE_STYLES: tuple[Any, ...] = ("-", (0, (6, 2)), "-.", (0, (1, 1.5)))


def decay_envelope(t: ArrayLike, amplitude: float, zeta: float, omega: float) -> Array:
    """``amplitude · exp(−ζ ω t)``: the envelope of a free mode of damping ``ζ``, frequency ``ω`` [rad/s]."""
    return amplitude * np.exp(-zeta * omega * np.asarray(t, float))


def time_response_figure(panels: Sequence[Panel], *, title: str = "", xlabel: str = "time t [s]",
                         height_per_panel: float = 2.4) -> Figure:
    """Stacked time responses with envelopes and bands, one panel per quantity.

    A panel with an ``inset`` window gets a zoomed inset axes of that window (the long decay's
    first periods, say) in its emptiest corner, the window shaded in the panel.
    """
    fig, axes = _figure(7.0, max(2.8, height_per_panel * len(panels) + 0.6), rows=len(panels))
    for ax, panel in zip(axes, panels, strict=True):
        _draw_traces(ax, panel.traces)
        ax.set_ylabel(label(panel.quantity, panel.unit))
    legend_below(fig, axes)  # before the insets: their artists repeat the panel's labels
    for ax, panel in zip(axes, panels, strict=True):
        if panel.inset is not None:
            time_inset(ax, panel.traces, panel.inset, panel.inset_label)
    axes[-1].set_xlabel(xlabel)
    if title:
        axes[0].set_title(title)
    return fig


def _draw_traces(ax: Any, traces: Sequence[Trace], window: tuple[float, float] | None = None) -> None:
    """The traces of a panel (only their samples inside ``window`` if given), each in its colour and style."""
    for i, tr in enumerate(traces):
        t = np.asarray(tr.t, float)
        keep = slice(None) if window is None else (t >= window[0]) & (t <= window[1])
        t = t[keep]
        color = tr.color or f"C{i}"
        if tr.band is not None:
            ax.fill_between(t, np.asarray(tr.band[0], float)[keep], np.asarray(tr.band[1], float)[keep],
                            color=color, alpha=0.22, lw=0, label=tr.band_label or None)
        if tr.y is not None:  # a line style per trace, the first widest: curves that coincide stay apart
            ax.plot(t, np.asarray(tr.y, float)[keep], color=color, alpha=tr.alpha,
                    lw=tr.width or (1.5 if i == 0 else 0.9), ls=tr.style or TRACE_STYLES[i % len(TRACE_STYLES)],
                    label=tr.label)
        if tr.envelope is not None:
            if isinstance(tr.envelope, tuple):
                lo, hi = (np.asarray(e, float)[keep] for e in tr.envelope)
            else:
                hi = np.asarray(tr.envelope, float)[keep]
                lo = -hi
            # the envelope of a drawn signal in black so it shows over the oscillation
            ecol = "k" if tr.y is not None else color
            ax.plot(t, hi, color=ecol, lw=1.0, ls="--", alpha=0.9,
                    label=tr.envelope_label if tr.y is not None else tr.label)
            ax.plot(t, lo, color=ecol, lw=1.0, ls="--", alpha=0.9)


#: Size of a zoomed inset [axes fraction]; the room its tick labels take (beside the axes edge of its
#: corner: x labels above a top inset, y labels right of a right one) and its margin from the edges.
INSET_SIZE: tuple[float, float] = (0.38, 0.3)
INSET_LABEL_ROOM: tuple[float, float] = (0.06, 0.12)
INSET_MARGIN = 0.015
#: Cells per axis of the occupancy grid :func:`emptiest_corner` counts drawn points in, and the most the
#: y range may grow (a factor) to clear the inset's corner of data.
INSET_GRID = 60
INSET_MAX_GROWTH = 1.8


def oscillation_window(omega_rad_s: float, zeta: float, periods: float, start: float = 0.0) -> tuple[float, float]:
    """The time window of the first ``k`` damped periods of a mode.

    Parameters
    ----------
    omega_rad_s, zeta
        The mode's natural frequency ``ω`` [rad/s] and damping ratio ``ζ``.
    periods
        ``k``.
    start
        ``t0`` [s].

    Returns
    -------
    tuple of float
        ``(t0, t0 + k T_d)`` with ``T_d = 2π / (ω sqrt(1 − ζ²))`` [s].
    """
    return float(start), float(start + periods * 2.0 * np.pi / (omega_rad_s * np.sqrt(1.0 - zeta**2)))


@dataclass(frozen=True)
class InsetPlace:
    """Where :func:`emptiest_corner` puts an inset.

    Attributes
    ----------
    bounds
        ``(x0, y0, w, h)`` of the inset axes [axes fraction of the panel with ``ylim``].
    corner
        ``(top, right)``: which corner (its tick labels go to the outer edges, inside the corner).
    region
        ``(x0, y0, x1, y1)`` of the corner region with the labels' room [axes fraction].
    ylim
        The panel's y limits that keep the drawn data out of ``region`` (grown by at most
        :data:`INSET_MAX_GROWTH`; the autoscaled limits where no growth is needed).
    cells
        Occupied cells of the occupancy grid inside ``region`` at the autoscaled limits.
    """

    bounds: tuple[float, float, float, float]
    corner: tuple[bool, bool]
    region: tuple[float, float, float, float]
    ylim: tuple[float, float]
    cells: int


def _line_points(ax: Any) -> Array:
    """Every finite drawn point of the lines of ``ax``, ``(N, 2)`` in data coordinates."""
    pts = [np.column_stack([np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)])
           for ln in ax.get_lines()]
    xy = np.concatenate(pts) if pts else np.zeros((0, 2))
    return xy[np.all(np.isfinite(xy), axis=1)]


def emptiest_corner(ax: Any, size: tuple[float, float] = INSET_SIZE,
                    room: tuple[float, float] = INSET_LABEL_ROOM, margin: float = INSET_MARGIN) -> InsetPlace:
    """The corner of ``ax`` whose region (the inset and its tick labels) the drawn lines occupy least.

    The lines' points (after autoscaling) are binned into an :data:`INSET_GRID` square grid of axes
    fractions and the occupied cells inside each corner's region counted; upper right wins a tie,
    then lower right, upper left, lower left.  The y range then grows (by at most
    :data:`INSET_MAX_GROWTH`) until the data under the region's time span clear it.

    Parameters
    ----------
    ax
        The panel (its lines drawn).
    size, room, margin
        Inset width and height, the room of its tick labels and the margin [axes fraction].

    Returns
    -------
    InsetPlace
        Bounds, corner, region, the y limits to set and the occupied cells.
    """
    ax.autoscale_view()
    (x_lo, x_hi), (y_lo, y_hi) = ax.get_xlim(), ax.get_ylim()
    xy = _line_points(ax)
    fx, fy = (xy[:, 0] - x_lo) / (x_hi - x_lo), (xy[:, 1] - y_lo) / (y_hi - y_lo)
    occupied = np.zeros((INSET_GRID, INSET_GRID), bool)
    ok = (fx >= 0) & (fx < 1) & (fy >= 0) & (fy < 1)
    occupied[(fy[ok] * INSET_GRID).astype(int), (fx[ok] * INSET_GRID).astype(int)] = True
    w, h = size
    rw, rh = w + room[0] + margin, h + room[1] + margin
    best: InsetPlace | None = None
    for right in (True, False):
        for top in (True, False):
            rx0, ry0 = (1.0 - rw if right else 0.0), (1.0 - rh if top else 0.0)
            region = (rx0, ry0, rx0 + rw, ry0 + rh)
            cols = slice(int(region[0] * INSET_GRID), int(np.ceil(region[2] * INSET_GRID)))
            rows = slice(int(region[1] * INSET_GRID), int(np.ceil(region[3] * INSET_GRID)))
            cells = int(occupied[rows, cols].sum())
            bounds = (rx0 + (0.0 if right else room[0] + margin), ry0 + (0.0 if top else room[1] + margin), w, h)
            if best is None or cells < best.cells:
                best = InsetPlace(bounds, (top, right), region, (y_lo, y_hi), cells)
    assert best is not None
    return _cleared(best, fx, xy[:, 1], (y_lo, y_hi))


def _cleared(place: InsetPlace, fx: Array, y: Array, ylim: tuple[float, float]) -> InsetPlace:
    """``place`` with the y limits grown so that the data under its region's time span stay out of it."""
    y_lo, y_hi = ylim
    x0, ry0, x1, ry1 = place.region
    under = y[(fx >= x0) & (fx <= x1)]
    if under.size == 0:
        return place
    top, _ = place.corner
    gap = 0.02  # axes fraction between the data and the region
    if top:
        need = y_lo + (float(np.max(under)) - y_lo) / (ry0 - gap)
        new = (y_lo, min(max(y_hi, need), y_lo + INSET_MAX_GROWTH * (y_hi - y_lo)))
    else:
        need = y_hi - (y_hi - float(np.min(under))) / (1.0 - ry1 - gap)
        new = (max(min(y_lo, need), y_hi - INSET_MAX_GROWTH * (y_hi - y_lo)), y_hi)
    return InsetPlace(place.bounds, place.corner, place.region, new, place.cells)


def time_inset(ax: Any, traces: Sequence[Trace], window: tuple[float, float], title: str = "") -> Any:
    """A zoomed inset of ``traces`` over ``window`` in the emptiest corner of ``ax``; the window shaded in ``ax``.

    The inset's tick labels face the outer edges of its corner (inside the region counted empty).

    Parameters
    ----------
    ax
        The panel, its traces drawn.
    traces
        The traces to draw again (only their samples inside ``window``).
    window
        ``(t0, t1)`` [s].
    title
        Written inside the inset.

    Returns
    -------
    Axes
        The inset axes (its x limits are ``window``).
    """
    place = emptiest_corner(ax)
    xlim = ax.get_xlim()
    ins = ax.inset_axes(place.bounds)
    _draw_traces(ins, traces, window)
    ins.set_xlim(*window)
    ins.grid(True, alpha=0.3)
    ins.tick_params(labelsize=6, pad=1.5)
    top, right = place.corner
    if top:
        ins.xaxis.tick_top()
    if right:
        ins.yaxis.tick_right()
    ins.set_facecolor("white")
    if title:
        ins.text(0.01, 0.97, title, transform=ins.transAxes, fontsize=6, va="top", ha="left", color="0.25",
                 bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 0.5})
    ax.axvspan(*window, color="0.5", alpha=0.12, lw=0, zorder=0)
    ax.set_xlim(*xlim)
    ax.set_ylim(*place.ylim)
    return ins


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


# --------------------------------------------------------------------------- frequency responses
@dataclass(frozen=True)
class Margins:
    """Stability margins of a loop and where they are read.

    Attributes
    ----------
    gain_margin, phase_margin_deg
        Gain margin [1] and phase margin [deg]; ``inf`` when there is no crossover.
    omega_pc, omega_gc
        Phase crossover (``∠L = −180°``, the gain margin) and gain crossover (``|L| = 1``, the phase
        margin) [rad/s]; ``nan`` for none.
    """

    gain_margin: float
    phase_margin_deg: float
    omega_pc: float
    omega_gc: float

    def text(self) -> str:
        """``"GM 575 (55.2 dB) at 75.8 rad/s, PM 68.9° at 0.866 rad/s"`` (``∞`` for no crossover)."""
        gm = ("GM ∞" if not np.isfinite(self.gain_margin) else
              f"GM {self.gain_margin:.3g} ({20 * np.log10(self.gain_margin):.3g} dB) at {self.omega_pc:.3g} rad/s")
        pm = "PM ∞" if not np.isfinite(self.phase_margin_deg) else \
            f"PM {self.phase_margin_deg:.3g}° at {self.omega_gc:.3g} rad/s"
        return f"{gm}, {pm}"


def _major_grid(*axes: Any) -> None:
    """Grid lines at the major ticks only: on log axes of many decades the minor grid costs more to draw than the
    data and does not help reading it."""
    for ax in axes:
        ax.grid(False, which="minor")
        ax.grid(True, which="major", alpha=0.3)


def _at(omega: Array, values: Array, w: float) -> float:
    """``values`` at the grid point of ``omega`` nearest to ``w`` (on a log scale)."""
    return float(values[int(np.argmin(np.abs(np.log(omega / w))))])


def _mark_margins(mag_ax: Any, ph_ax: Any, omega: Array, mag_db: Array, phase: Array, m: Margins,
                  color: str) -> None:
    """Dotted verticals at the crossovers; the gain margin as a bar up to 0 dB, the phase margin down to −180°."""
    if np.isfinite(m.omega_gc) and np.isfinite(m.phase_margin_deg):
        ph = _at(omega, phase, m.omega_gc)
        for ax in (mag_ax, ph_ax):
            ax.axvline(m.omega_gc, color=color, ls=":", lw=0.8)
        mag_ax.plot([m.omega_gc], [0.0], marker="o", ms=5, color=color, fillstyle="none")
        ph_ax.plot([m.omega_gc] * 2, [ph - m.phase_margin_deg, ph], color=color, lw=2.2, solid_capstyle="butt")
    if np.isfinite(m.omega_pc) and np.isfinite(m.gain_margin):
        g = _at(omega, mag_db, m.omega_pc)
        for ax in (mag_ax, ph_ax):
            ax.axvline(m.omega_pc, color=color, ls=(0, (1, 3)), lw=0.8)
        mag_ax.plot([m.omega_pc] * 2, [g, 0.0], color=color, lw=2.2, solid_capstyle="butt")
        ph_ax.plot([m.omega_pc], [_at(omega, phase, m.omega_pc)], marker="s", ms=5, color=color, fillstyle="none")


def bode_figure(curves: Mapping[str, tuple[ArrayLike, ArrayLike, ArrayLike]], *,
                margins: Mapping[str, Margins] | None = None, title: str = "",
                quantity: str = "loop gain |L|") -> Figure:
    """Bode plot (magnitude in dB and unwrapped phase against log frequency) of loops, margins marked.

    Parameters
    ----------
    curves
        Label -> ``(ω [rad/s], 20 log10 |L| [dB], ∠L [deg])``; a line style per curve (they may overlap).
    margins
        Label -> :class:`Margins` of that curve: each legend entry gets its margins' text, dotted verticals mark
        the crossovers, a bar on the magnitude the gain margin (up to 0 dB) and a bar on the phase the phase
        margin (down to the nearest −180° line).
    """
    margins = margins or {}
    fig, (mag_ax, ph_ax) = _figure(7.0, 5.8 + 0.15 * len(curves), rows=2)
    _major_grid(mag_ax, ph_ax)
    lo_ph, hi_ph = np.inf, -np.inf
    for i, (name, (w, mag, ph)) in enumerate(curves.items()):
        w, mag, ph = (np.asarray(a, float) for a in (w, mag, ph))
        color, ls = f"C{i % 10}", TRACE_STYLES[i % len(TRACE_STYLES)]
        m = margins.get(name)
        lab = name if m is None else f"{name}: {m.text()}"
        mag_ax.plot(w, mag, color=color, ls=ls, lw=1.5 if i == 0 else 1.1, label=lab)
        ph_ax.plot(w, ph, color=color, ls=ls, lw=1.5 if i == 0 else 1.1)
        lo_ph, hi_ph = min(lo_ph, float(np.min(ph))), max(hi_ph, float(np.max(ph)))
        if m is not None:
            _mark_margins(mag_ax, ph_ax, w, mag, ph, m, color)
    mag_ax.axhline(0.0, color="k", lw=0.8, ls="--", label="0 dB (|L| = 1)")
    if np.isfinite(lo_ph):
        for k in range(int(np.floor((lo_ph + 180.0) / 360.0)), int(np.ceil((hi_ph + 180.0) / 360.0)) + 1):
            ph_ax.axhline(-180.0 + 360.0 * k, color="k", lw=0.8, ls="--")
        ph_ax.set_ylim(lo_ph - 20.0, hi_ph + 20.0)
        ph_ax.set_yticks(np.arange(90.0 * np.floor(lo_ph / 90.0), hi_ph + 90.0, 90.0))
    mag_ax.set_xscale("log")
    mag_ax.set_ylabel(label(f"{quantity}, 20 log10", "dB"))
    ph_ax.set_ylabel(label("phase ∠L", "deg"))
    ph_ax.set_xlabel(label("frequency ω", "rad/s"))
    mag_ax.set_title(title or "Bode plot (dashed: 0 dB and −180°; bars: the margins)")
    legend_below(fig, [mag_ax], fontsize=7.0)
    return fig


def magnitude_figure(curves: Mapping[str, tuple[ArrayLike, ArrayLike]], *, ylabel: str, title: str = "",
                     verticals: Mapping[str, float] | None = None,
                     points: Mapping[str, tuple[ArrayLike, ArrayLike]] | None = None) -> Figure:
    """Frequency-response magnitudes ``label -> (ω [rad/s], |G|)`` on log-log axes.

    ``verticals`` draws labelled dash-dotted lines (e.g. the Nyquist frequency ``π/Ts``), ``points`` labelled
    markers ``(ω, |G|)`` (e.g. the resonances of the modes a design model leaves out).  A line style per curve,
    the first widest, so that curves that coincide (the modelled modes) stay apart.
    """
    fig, (ax,) = _figure(7.0, 4.8)
    _major_grid(ax)
    for i, (name, (w, g)) in enumerate(curves.items()):
        ax.plot(np.asarray(w, float), np.asarray(g, float), color=f"C{i % 10}", ls=TRACE_STYLES[i % len(TRACE_STYLES)],
                lw=1.6 if i == 0 else 1.0, label=name)
    for j, (name, x) in enumerate((verticals or {}).items()):
        ax.axvline(x, color="k", lw=0.9, ls=("-.", "--", ":")[j % 3], label=name)
    for j, (name, (x, y)) in enumerate((points or {}).items()):
        ax.plot(np.asarray(x, float), np.asarray(y, float), ls="none", marker="v^sd"[j % 4], ms=6,
                color=f"C{(len(curves) + j) % 10}", fillstyle="none", label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(label("frequency ω", "rad/s"))
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    legend_below(fig, [ax], fontsize=7.5)
    return fig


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
