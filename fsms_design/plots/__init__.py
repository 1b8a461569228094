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

The modules: :mod:`.common` (figure factory, legends, labels), :mod:`.poles`, :mod:`.zplane`,
:mod:`.time_response`, :mod:`.lines`, :mod:`.frequency`; every name is importable from ``fsms_design.plots``.

Figures are built with :class:`matplotlib.figure.Figure` directly (no pyplot state, no
``show()``, any backend or none); axis labels always carry units in brackets.
"""

from __future__ import annotations

from .common import label as label

# Re-exported without ``__all__``: the reference documents each name once, on its own module's page.
from .common import legend_below as legend_below
from .frequency import Margins as Margins
from .frequency import bode_figure as bode_figure
from .frequency import magnitude_figure as magnitude_figure
from .lines import convergence_figure as convergence_figure
from .lines import distribution_figure as distribution_figure
from .lines import ecdf as ecdf
from .lines import line_figure as line_figure
from .lines import mode_shapes_figure as mode_shapes_figure
from .poles import DEFAULT_ZETAS as DEFAULT_ZETAS
from .poles import damping_ray as damping_ray
from .poles import locus_chart as locus_chart
from .poles import pole_chart as pole_chart
from .poles import pole_map as pole_map
from .time_response import INSET_GRID as INSET_GRID
from .time_response import INSET_LABEL_ROOM as INSET_LABEL_ROOM
from .time_response import INSET_MARGIN as INSET_MARGIN
from .time_response import INSET_MAX_GROWTH as INSET_MAX_GROWTH
from .time_response import INSET_SIZE as INSET_SIZE
from .time_response import TRACE_STYLES as TRACE_STYLES
from .time_response import InsetPlace as InsetPlace
from .time_response import Panel as Panel
from .time_response import Trace as Trace
from .time_response import decay_envelope as decay_envelope
from .time_response import emptiest_corner as emptiest_corner
from .time_response import oscillation_window as oscillation_window
from .time_response import time_inset as time_inset
from .time_response import time_response_figure as time_response_figure
from .zplane import DEFAULT_WN_TS as DEFAULT_WN_TS
from .zplane import DEFAULT_Z_ZETAS as DEFAULT_Z_ZETAS
from .zplane import z_damping as z_damping
from .zplane import z_damping_spiral as z_damping_spiral
from .zplane import z_frequency_curve as z_frequency_curve
from .zplane import z_plane_map as z_plane_map
