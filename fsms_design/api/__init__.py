"""The top-level API: load a rig, model it, tune gains, predict and simulate the loop, run a study.

Function-first, in the style of python-control: every function takes and returns plain
objects, linear models are :class:`control.StateSpace` systems, and every result has a
one-line ``repr``.  Each name wraps the workbench's own machinery (nothing is computed
differently from the command line): :func:`load_rig` is :func:`fsms_design.config.load_rig`
with per-section overrides, :class:`Model` the symbolic model of Eqs. 3–20
(:class:`~fsms_design.model.FsmsModel`), :func:`tune` the gain synthesis of
:func:`fsms_design.design.tune`, :func:`simulate` the run of ``fsms-design simulate`` (the
same spec, law, metrics and verdict), :func:`predict` the exact linear prediction of the
sampled loop (:func:`fsms_design.prediction.predict_loop`) and :func:`run_study` the study
runner and report writer of ``fsms-design study``.

Examples
--------
>>> import fsms_design as fd
>>> rig = fd.load_rig("unitau", link={"mass": 0.5})
>>> model = fd.Model(rig, modes=2)
>>> design = fd.tune(model, "lqr", zeta=0.05)
>>> sim = fd.simulate(design, duration=10.0)
>>> fig = sim.plot()
>>> round(float(design.damping_ratios.min()), 3), sim.verdict.status.value
(0.05, 'target-missed')

The design meets its target on the 2-mode design model; on the realistic loop (truth
plant of more modes, sensors, estimator) the beam's first mode reaches less: the verdict
says so, and :func:`predict` gives the same number without simulating.

Progress bars (tqdm on stderr) appear only on an interactive terminal, never in CI or in
a pipe; ``progress=`` takes ``True``/``False`` or a callback.  The first simulation of a
loop compiles its C fast path once per machine (announced on stderr; ``compile=False`` or
``FSMS_DESIGN_COMPILE=0`` runs CasADi's virtual machine instead).
"""

from __future__ import annotations

# Re-exported without ``__all__``: the reference documents each name once, on its own module's page.
from .models import CONTROLLERS as CONTROLLERS
from .models import DESIGN_CONTROLLERS as DESIGN_CONTROLLERS
from .models import Design as Design
from .models import Model as Model
from .models import load_rig as load_rig
from .models import predict as predict
from .models import tune as tune
from .simulation import Simulation as Simulation
from .simulation import simulate as simulate
from .studies import StudyOutcome as StudyOutcome
from .studies import list_studies as list_studies
from .studies import run_study as run_study
