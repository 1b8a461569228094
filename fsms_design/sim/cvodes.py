"""The continuous ideal loop integrated by CVODES (``ideal_integrator="cvodes"``).

The closed loop of a law with a CasADi form around the acceleration-driven nonlinear model
(ideal sensors, perfect servo) is one ODE; CVODES integrates it between the sample instants
(Adams, functional iteration, tolerances :data:`CVODES_OPTIONS`) in chunks of
:data:`CVODES_CHUNK` samples, so a failure keeps the earlier chunks and a divergence or a
singular ``M_rf`` stops the run at the end of the chunk where it happens.  The law's gains,
the disturbance amplitude and the chunk's start time are parameters, so one built problem
(cached in :mod:`~fsms_design.sim.cache`) serves every gain and amplitude.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..model import state_names, state_units
from ..plant import Plant, disturbance_signals
from ..status import Status
from .cache import LruCache, cached, law_structure_key
from .loops import law_parameters
from .result import first_bad_state
from .spec import SimulationSpec

Array = NDArray[np.float64]
#: CVODES tolerances of the continuous ideal loop: relative 1e-10, absolute 1e-12 (the
#: modal coordinates are ~1e-3 m, the joint ~1e-2 rad); the tests check the result
#: against an independent DOP853 solution to 1e-7.
CVODES_OPTIONS: dict[str, Any] = {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 200000,
                                  "linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}
#: Samples per CVODES call in the continuous ideal loop (a failure keeps earlier chunks).
CVODES_CHUNK = 1000


@dataclass(frozen=True, eq=False)
class CvodesFunctions:
    """The CVODES problem of the continuous ideal loop and its integrators by chunk length."""

    dae: dict[str, Any]
    outputs: ca.Function
    sample_time: float
    integrators: LruCache = field(default_factory=lambda: LruCache(8))

    def integrator(self, m: int) -> ca.Function:
        """The integrator over ``m`` samples (built once per length)."""
        f = self.integrators.get(m)
        if f is None:
            f = ca.integrator("ideal", "cvodes", self.dae, 0.0, self.sample_time * np.arange(1, m + 1),
                              CVODES_OPTIONS)
            self.integrators.put(m, f)
        return f


def cvodes_functions(spec: SimulationSpec, n_law: int) -> CvodesFunctions:
    """Build the CVODES right-hand side and the output function of a spec (law gains as parameters)."""
    model = spec.plant_model
    n = model.n
    plant = Plant(model)
    x = ca.SX.sym("x", 2 * n + 2)
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", n_law + 2)  # law parameters, amplitude, time offset
    tt = t + p[-1]
    sig = disturbance_signals(spec.disturbance, tt, p[-2])
    sensed = x if n == spec.model.n else ca.mtimes(ca.DM(spec.ideal_sensing), x)
    cmd, sing = spec.law.symbolic(sensed, tt, p[:-2])  # type: ignore[union-attr]
    acc = cmd + sig["ddq_d"]
    ode = ca.vertcat(x[n + 1 :], acc, plant.accel_mechanics(x, acc, sig["f_tip"]))
    outputs = ca.Function("ideal_out", [x, t, p], [ca.vertcat(cmd, acc, sig["f_tip"], sing)])
    return CvodesFunctions({"x": x, "t": t, "p": p, "ode": ode}, outputs, float(spec.sample_time))


def run_cvodes(spec: SimulationSpec) -> tuple[Array, tuple[str, ...], tuple[str, ...], Status | None, str,
                                              dict[str, Any]]:
    """The ideal loop in continuous time with CVODES: output rows, their names and units, how it ended, info."""
    model = spec.plant_model
    n = model.n
    p_law = law_parameters(spec.law)
    law_key = law_structure_key(spec.law)
    d = spec.disturbance
    key = None if law_key is None else ("cvodes", model.rig, spec.model.n, n, law_key, d.kind, d.width, d.start,
                                        spec.sample_time, p_law.size)
    fns, cache_state = cached(key, lambda: cvodes_functions(spec, p_law.size))
    par = np.r_[p_law, spec.disturbance.amplitude, 0.0]
    states, status, message = _integrate(spec, fns, par)
    t_grid = np.arange(states.shape[0]) * spec.sample_time
    par[-1] = 0.0
    extra = np.asarray(fns.outputs.map(states.shape[0])(states.T, t_grid, par), float).T
    data = np.column_stack([states, extra])
    names = (*state_names(n), "ddq_r_cmd", "ddq_r_ref", "f_tip", "flag_singular")
    units = (*state_units(n), "rad/s^2", "rad/s^2", "N", "1")
    return data, names, units, status, message, {"integrator": "cvodes", "function_cache": cache_state,
                                                 **CVODES_OPTIONS}


def _integrate(spec: SimulationSpec, fns: CvodesFunctions, par: Array) -> tuple[Array, Status | None, str]:
    """States at the samples, in chunks of :data:`CVODES_CHUNK`; stops after a failing, diverging or singular chunk.

    ``par[-1]`` (the chunk's start time) is overwritten.
    """
    ts = spec.sample_time
    n_s = spec.n_samples
    rows = [spec.x0]
    k = 1
    while k < n_s:
        m = min(CVODES_CHUNK, n_s - k)
        par[-1] = (k - 1) * ts
        try:
            res = fns.integrator(m)(x0=rows[-1], p=par)
        except RuntimeError as exc:
            return np.array(rows), Status.FAILED, f"CVODES failed after t = {(k - 1) * ts:.6g} s: {str(exc)[:200]}"
        xs = np.asarray(res["xf"], float).T
        rows.extend(list(xs))
        k += m
        if not np.all(np.isfinite(xs)) or first_bad_state(spec.plant_model, xs, finite=True) is not None:
            break
        flags = np.asarray(fns.outputs.map(m)(xs.T, ts * np.arange(k - m, k), par), float)
        if np.any(flags[3] > 0.5):
            break
    return np.array(rows), None, ""
