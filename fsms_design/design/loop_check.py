"""A design checked on the realistic loop: the damping fitted from a pluck, linear and nonlinear.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controller import ServoGains
from ..model import FsmsModel
from ..prediction import LoopPrediction
from ..status import Status
from .options import OPTIMIZE

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- realistic check
#: Relative gap between the linear loop's decay fit and the named design mode's damping above which
#: the result warns (the issue's bound between the prediction and the realised damping).
FIT_GAP = 0.03


def pluck_duration(pred: LoopPrediction, max_duration: float = 60.0) -> float:
    """``1 + 6/(ζ_1 ω_1)`` s: six time constants of the predicted first mode, at most ``max_duration`` [s]."""
    mode1 = min(pred.modes, key=lambda m: m.index)
    return float(min(max_duration, 1.0 + 6.0 / max(mode1.damping_ratio * mode1.frequency_rad_s, 1e-3)))


def linear_fit_damping(pred: LoopPrediction, plant: FsmsModel, duration_s: float | None = None,
                       pluck_m: float = 0.02) -> float | None:
    """The damping fitted to the tip decay of the loop prediction's own response to a pluck.

    ``X[k+1] = M X[k]`` from the static pluck of ``pluck_m`` (as :func:`map_peak_accel`), the tip
    deflection ``φ(L)ᵀ q_f`` of ``plant`` (the truth plant of ``pred``), and the fit of
    :func:`realised_damping` (:func:`fsms_design.decay.decay_damping` down to 1 % of the first
    peak) over ``duration_s`` (default :func:`pluck_duration`).  Where one pole pair carries the
    first mode it is that mode's damping; where a beam mode and a servo pair share the beam (slow
    sampling) it is what the tip decay shows of their mixture, which the realistic simulation
    follows.  ``None``: no decay measured.
    """
    from ..decay import decay_damping
    from ..numerics import pluck_shape

    ts = pred.sample_time
    m = np.asarray(pred.matrix.A, float)
    x = np.zeros(m.shape[0])
    x[1 : plant.n + 1] = pluck_m * pluck_shape(plant)
    steps = max(2, round((duration_s if duration_s is not None else pluck_duration(pred)) / ts))
    tip, phi = np.empty(steps), np.asarray(plant.tip, float)
    for k in range(steps):
        tip[k] = phi @ x[1 : plant.n + 1]
        x = m @ x
    est = decay_damping(np.arange(steps) * ts, tip, t_start=0.0, floor=0.01)
    return float(est.zeta) if est.measured and math.isfinite(est.zeta) else None


def realised_damping(model: FsmsModel, K: Array, pred: LoopPrediction, *, estimator: str = "kalman",
                     q_r0: float = 0.0, pluck_m: float = 0.02, seed: int = 0,
                     max_duration: float = 60.0, servo: ServoGains | None = None) -> dict[str, Any]:
    """Damping fitted to the tip decay of the realistic nonlinear loop after a pluck.

    :func:`fsms_design.sim.simulate` (default truth plant, converters, noise, ``estimator``)
    for ``1 + 6/(ζ_1 ω_1)`` s (six time constants of the predicted first mode, at most
    ``max_duration``), then :func:`fsms_design.decay.decay_damping` down to 1 % of the first
    peak (the quantisation floor is about 0.1 mm of a 20 mm pluck).  Returns the fitted ``zeta``
    (``None`` unless measured well), its frequency, the measurement status and the predicted
    damping of the plant mode nearest the fitted frequency, and the peak motor voltage per
    millimetre of pluck (``peak_voltage_per_mm`` [V/mm], the effort on the rig).  ``servo``: the
    joint servo's gains when not the designed ones (an optimised servo).
    """
    from ..controller import LinearLaw
    from ..decay import decay_damping
    from ..plant import DisturbanceSpec
    from ..sim import SimulationSpec, simulate

    mode1 = min(pred.modes, key=lambda m: m.index)
    duration = pluck_duration(pred, max_duration)
    x_ref = np.zeros(2 * model.n + 2)
    x_ref[0] = q_r0
    t0 = time.perf_counter()
    r = simulate(SimulationSpec(model, LinearLaw(np.asarray(K, float), x_ref, name=OPTIMIZE), estimator=estimator,
                                sample_time=pred.sample_time, duration=duration, q_r0=q_r0, seed=int(seed),
                                disturbance=DisturbanceSpec("pluck", float(pluck_m)), plant_modes=pred.plant_modes,
                                servo=servo))
    est = decay_damping(r.t, r.column("tip_deflection"), t_start=0.0, floor=0.01)
    near = min(pred.modes, key=lambda m: abs(m.frequency_rad_s - est.omega_d)) if math.isfinite(est.omega_d) else mode1
    z = est.zeta
    volts = float(np.max(np.abs(r.column("voltage")))) if r.has("voltage") and r.n_time else math.nan
    return {"zeta": float(z) if math.isfinite(z) else None, "omega_d_rad_s": float(est.omega_d),
            "status": est.verdict.status.value if r.status is Status.OK else r.status.value,
            "reason": est.verdict.reason if r.status is Status.OK else r.message,
            "predicted_mode": near.index, "predicted_mode_zeta": near.damping_ratio,
            "duration_s": duration, "pluck_m": float(pluck_m),
            "peak_voltage_per_mm": volts / (1e3 * float(pluck_m)) if math.isfinite(volts) else None,
            "simulation_time_s": time.perf_counter() - t0}
