"""Time responses: stacked panels of traces with envelopes and bands (:class:`Panel`, :class:`Trace`),
and zoomed insets placed in the emptiest corner (:func:`time_inset`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from .common import _figure, label, legend_below

Array = NDArray[np.float64]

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
