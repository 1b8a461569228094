"""Figures: nothing of the data hidden behind a legend."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fsms_design.plots import DEFAULT_ZETAS, pole_map


@pytest.mark.parametrize("upper_half", [True, False])
def test_pole_map_legend_hides_no_pole(upper_half: bool) -> None:
    """Poles in every corner of the map (where a legend inside the axes would go) stay visible.

    The sets are like the n = 3 method comparison: lightly damped poles close to the
    imaginary axis up to the top of the map, well-damped ones at the far left, low ones
    near the real axis.
    """
    poles = {
        "open loop (joint locked)": [-0.05 + 10j, -0.3 + 60j, -1.0 + 170j],
        "imsc": [-0.5 + 10j, -3.0 + 60j, -8.5 + 170j],
        "place": [-0.5 + 10j, -3.0 + 60j, -8.5 + 170j, -0.4 + 0j],
        "lqr": [-9.0 + 168j, -0.6 + 12j, -2.5 + 1.0j],
        "lmi": [-8.8 + 5j, -0.2 + 171j],
    }
    if not upper_half:
        poles = {k: np.r_[v, np.conj(v)] for k, v in poles.items()}
    fig = pole_map(poles, upper_half=upper_half)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    ax = fig.axes[0]
    assert ax.get_legend() is None and len(fig.legends) == 1
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == list(poles)
    box = legend.get_window_extent(renderer)
    axes_box = ax.get_window_extent(renderer)
    assert not box.overlaps(axes_box)  # outside the plotting area altogether
    assert fig.bbox.contains(box.x0, box.y0) and fig.bbox.contains(box.x1, box.y1)  # and not cut off
    for p in poles.values():
        p = np.asarray(p, complex)
        if upper_half:
            p = p[p.imag >= 0]
        xy = ax.transData.transform(np.column_stack([p.real, p.imag]))
        for x, y in xy:
            # inside the axes (the limits include every pole) and hence not under the legend
            assert axes_box.x0 <= x <= axes_box.x1 and axes_box.y0 <= y <= axes_box.y1
            assert not box.contains(x, y)
    rays = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
    assert len(rays) == len(DEFAULT_ZETAS) * (1 if upper_half else 2)  # the damping cone is kept
    assert "[rad/s]" in ax.get_xlabel() and "[rad/s]" in ax.get_ylabel()


def _legend_clear_of_axes(fig: Figure) -> None:
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    box = fig.legends[0].get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))  # no curve of any panel under the legend
    assert fig.bbox.contains(box.x0, box.y0) and fig.bbox.contains(box.x1, box.y1)


def test_time_response_and_panel_legends_cover_no_data() -> None:
    """Stacked responses whose oscillation fills every panel, and side-by-side panels with a limit line at the
    top (the 24 V line of mpc-vs-linear): one legend below them all, every label once."""
    from fsms_design.plots import Panel, Trace, time_response_figure
    from fsms_design.studies.kinds._common import panel_lines_figure

    t = np.linspace(0.0, 5.0, 400)
    y = np.cos(15 * t)
    fig = time_response_figure([Panel("tip", "mm", [Trace("MPC", t, y), Trace("LQR", t, 0.5 * y)]),
                                Panel("voltage", "V", [Trace("MPC", t, 24 * y),
                                                       Trace("limit ±24 V", t[[0, -1]], None,
                                                             envelope=(np.full(2, -24.0), np.full(2, 24.0)))])])
    _legend_clear_of_axes(fig)
    assert [x.get_text() for x in fig.legends[0].get_texts()] == ["MPC", "LQR", "limit ±24 V"]
    x = np.array([5.0, 10.0, 80.0])
    fig = panel_lines_figure([("joint", {"MPC": (x, [0.5, 0.9, 1.04]), "joint limit": (x, np.ones(3))}),
                              ("voltage", {"MPC": (x, [3.0, 10.0, 24.0]), "amplifier limit": (x, np.full(3, 24.0))})],
                             xlabel="pluck [mm]", logx=True, sharey=False)
    _legend_clear_of_axes(fig)
    assert [x.get_text() for x in fig.legends[0].get_texts()] == ["MPC", "joint limit", "amplifier limit"]


def test_pole_map_fits_the_beam_modes() -> None:
    """A fast joint pole (700 rad/s) does not set the view: the beam modes fill it, the fast pole is counted."""
    beam = [-0.1 + 15.3j, -0.5 + 96j]
    fig = pole_map({"open loop": beam, "closed loop": [*beam, -700.0 + 0j]}, upper_half=True, focus=beam)
    ax = fig.axes[0]
    assert ax.get_ylim()[1] == pytest.approx(1.12 * abs(beam[1]))  # the 12 % margin of the view
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["open loop", "closed loop (1 beyond the view)"]


def test_pole_chart_places_each_mode_at_its_damping_and_frequency() -> None:
    """ζ–ω chart: s = ω(−ζ + j√(1−ζ²)) is drawn at (ω, ζ) to round-off; real poles are counted, not drawn;
    an unstable pole switches the damping axis to symlog with the ζ = 0 line."""
    from fsms_design.plots import pole_chart

    pairs = [(15.3, 0.05), (197.0, 0.0066), (628.0, 0.2)]
    s = [w * (-z + 1j * np.sqrt(1 - z**2)) for w, z in pairs]
    fig = pole_chart({"loop": [*s, np.conj(s[0]), -700.0 + 0j]}, target=0.05)
    ax = fig.axes[0]
    xy = ax.collections[0].get_offsets()
    assert np.allclose(np.asarray(xy), pairs, rtol=1e-12)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["loop (1 real poles not shown)", "target ζ = 0.05"]
    unstable = pole_chart({"loop": [0.5 + 20j]})
    assert unstable.axes[0].get_yscale() == "symlog"
