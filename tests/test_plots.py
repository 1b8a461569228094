"""Figures: nothing of the data hidden behind a legend."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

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
