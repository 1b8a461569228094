"""Frequency responses: Bode plots with the gain and phase margins marked (:class:`Margins`) and
log-log magnitudes with marked frequencies."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from .common import _figure, _major_grid, label, legend_below
from .time_response import TRACE_STYLES

Array = NDArray[np.float64]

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
