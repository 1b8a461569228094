"""Frequency-domain figures and the margins table of a set of designs (not a kind: the underscore keeps it
unregistered).

Used by ``damping-sweep``: the Bode plot of each method's loop at the plant input with its margins, the
joint-acceleration-to-tip response of the design model against the default truth plant, and the root locus
of each method over the damping target (:mod:`fsms_design.frequency` computes, :mod:`fsms_design.plots`
draws).  The designs are those of :func:`fsms_design.design.tune` at ``q_r0 = 0`` with the default options,
so the design model is rebuilt the same way here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ...config import Rig
from ...design import DesignOptions
from ...design.analysis import DesignModel, loop_margin_data, prepare
from ...frequency import damping_locus, loop_bode, tip_response
from ...model import FsmsModel
from ...plant import truth_plant_modes
from ...plots import Margins, bode_figure, locus_chart, magnitude_figure
from ..core import FigureOut, Finding
from ._common import num

#: Where each method's gains come from: ``(method, target ζ) -> K`` of the designs that ran.
Gains = Mapping[tuple[str, float], Any]


def design_model(rig: Rig, n: int) -> DesignModel:
    """The design model :func:`fsms_design.design.tune` uses by default (``q_r0 = 0``, default options)."""
    return prepare(FsmsModel(rig, n), 0.0, DesignOptions())


def margin_rows(label: str, dm: DesignModel, gains: Gains) -> list[tuple[Any, ...]]:
    """Rows ``(rig, method, target ζ, gain margin, phase crossover, phase margin, gain crossover)`` per design."""
    rows = []
    for (m, z), K in gains.items():
        gm, pm, wpc, wgc = loop_margin_data(dm, np.asarray(K, float))
        rows.append((label, m, z, gm, wpc, pm, wgc))
    return rows


def bode_out(label: str, s: str, dm: DesignModel, gains: Mapping[str, Any], zeta: float) -> FigureOut:
    """Bode plot of each method's loop at the plant input for the target ``zeta``, margins marked."""
    curves, margins = {}, {}
    for m, K in gains.items():
        b = loop_bode(dm, K)
        curves[m] = (b.omega, b.magnitude_db, b.phase_deg)
        margins[m] = Margins(b.gain_margin, b.phase_margin_deg, b.omega_pc, b.omega_gc)
    pms = {m: g.phase_margin_deg for m, g in margins.items()}
    lo, hi = min(pms, key=pms.__getitem__), max(pms, key=pms.__getitem__)
    none = [m for m, g in margins.items() if not np.isfinite(g.gain_margin)]
    caption = (f"{label}: Bode plot of the loop L(s) = K (sI − A)⁻¹ B broken at the plant input (the joint-"
               f"acceleration demand ddq_r) of each method's design for the target ζ = {zeta:g}, on the design "
               f"model of n = {dm.n} modes. Dotted verticals: the crossovers; bars: the gain margin (magnitude, up "
               "to 0 dB) and the phase margin (phase, down to −180°); the legend gives each loop's margins. The "
               f"phase margins lie between {num(pms[lo], 'deg')} ({lo}) and {num(pms[hi], 'deg')} ({hi})"
               + (f"; the phase of {', '.join(none)} never crosses −180° above 0 rad/s (gain margin ∞)." if none
                  else "."))
    return FigureOut("bode", f"bode_{s}", caption, bode_figure(
        curves, margins=margins, title=f"{label}: loop at the plant input, target ζ = {zeta:g}"))


def tip_response_out(label: str, s: str, rig: Rig, n: int) -> FigureOut:
    """``|w(L_f) / ddq_r|`` of the design model and of the default truth plant, the Nyquist frequency marked."""
    ts = float(rig.control.sample_time)
    order = truth_plant_modes(rig, n, ts)
    r = tip_response(FsmsModel(rig, n), FsmsModel(rig, order.modes), ts)
    extra = r.truth_frequencies[n:]
    at = np.abs(r.truth)[np.searchsorted(r.omega, extra).clip(0, r.omega.size - 1)]
    p = r.truth_modes
    curves = {f"design model, n = {n} modes": (r.omega, np.abs(r.design)),
              f"truth plant, P = {p} modes": (r.omega, np.abs(r.truth))}
    fig = magnitude_figure(
        curves, ylabel="tip per joint acceleration |w(L_f)/ddq_r| [m s²/rad]",
        verticals={f"Nyquist frequency π/Ts, Ts = {1e3 * ts:g} ms": r.nyquist_rad_s},
        points={f"unmodelled modes {n + 1}..{p} of the truth plant": (extra, at)} if extra.size else None,
        title=f"{label}: joint acceleration to tip deflection, n = {n} against P = {p}")
    caption = (f"{label}: frequency response from the joint acceleration ddq_r to the tip deflection w(L_f) of the "
               f"design model (n = {n} assumed modes) and of the default truth plant (P = "
               f"{order.describe().removeprefix('truth plant: ')}), "
               "both with the joint acceleration as input (the beam of Eq. 14 driven by −M_fr ddq_r). The truth "
               f"plant's modes {n + 1}..{p}, at " + ", ".join(num(w) for w in extra) + " rad/s, are not in the "
               "design model; dash-dotted: the Nyquist frequency of the controller's sample time, "
               f"{num(r.nyquist_rad_s)} rad/s.")
    return FigureOut("tip_response", f"tip_response_{s}", caption, fig)


def locus_out(label: str, s: str, dm: DesignModel, gains: Gains, methods: Sequence[str],
              targets: Sequence[float]) -> FigureOut | None:
    """Root locus of each method over the targets where every method has a design (``None`` below two)."""
    common = [z for z in targets if all((m, z) in gains for m in methods)]
    if len(common) < 2:
        return None
    loci = {}
    for m in methods:
        loc = damping_locus(dm, {z: gains[(m, z)] for z in common})
        joint = np.array([j[int(np.argmax(j.imag))] for j in loc.joint])  # the upper pole of the joint pair
        loci[m] = np.column_stack([joint, loc.flexible])
    open_loop = dm.omega * (-dm.zeta0 + 1j * np.sqrt(1.0 - dm.zeta0**2))
    branches = ["joint pair", *(f"mode {k + 1}" for k in range(dm.n))]
    fig = locus_chart(loci, parameter=common, branches=branches, reference=open_loop,
                      reference_label="open loop (joint locked)",
                      title=f"{label}: closed-loop poles as the damping target increases (n = {dm.n})")
    caption = (f"{label}: root locus of each method over the damping target ζ = "
               + ", ".join(f"{z:g}" for z in common) + f" (n = {dm.n}): the damping ratio against the natural "
               "frequency of the joint pair and of each beam mode of A − BK, recomputed from each design's gains; "
               "arrows point towards the larger target, the filled marker is the smallest; dotted horizontals: the "
               "targets; stars: the open-loop beam poles.")
    return FigureOut("root_locus", f"root_locus_{s}", caption, fig)


def margin_finding(label: str, rows: Sequence[tuple[Any, ...]]) -> Finding | None:
    """An observation (no claim) from :func:`margin_rows`: the range of phase margins, the least, and the least
    finite gain margin per method that has one."""
    if not rows:
        return None
    pms = [r for r in rows if np.isfinite(r[5])]
    parts = []
    if pms:
        least = min(pms, key=lambda r: r[5])
        parts.append(f"phase margin {num(least[5], 'deg')} (least: {least[1]}, target ζ = {least[2]:g}, at "
                     f"{num(least[6], 'rad/s')}) to {num(max(r[5] for r in pms), 'deg')}")
    methods = list(dict.fromkeys(r[1] for r in rows))
    for m in methods:
        gms = [r for r in rows if r[1] == m and np.isfinite(r[3])]
        if gms:
            g = min(gms, key=lambda r: r[3])
            parts.append(f"{m}: least gain margin {num(g[3])} (target ζ = {g[2]:g}, at {num(g[4], 'rad/s')})")
    infinite = [m for m in methods if all(not np.isfinite(r[3]) for r in rows if r[1] == m)]
    if infinite:
        parts.append(f"{', '.join(infinite)}: no phase crossover (gain margin ∞)")
    return Finding(f"{label}, loop at the plant input (every method and target): " + "; ".join(parts) + ".")
