"""A design checked on the realistic loop: the damping fitted from a pluck, linear and nonlinear.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controller import ServoGains
from ..decay import SMOOTH_BASELINE
from ..model import FsmsModel
from ..prediction import LoopParts, LoopPrediction, one_period_map
from ..status import Status
from .options import OPTIMIZE

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- realistic check
#: Relative gap between the linear loop's decay fit and the named design mode's damping above which
#: the result warns (the issue's bound between the prediction and the realised damping).
FIT_GAP = 0.03
#: Degree of the decay fit's baseline (:data:`fsms_design.decay.SMOOTH_BASELINE`): the joint
#: regulation's slow pair rides under the first mode's decay at the tip, and a constant baseline
#: reads part of it as the mode's decay (+6 % at ζ = 0.2, 1 ms, ``unitau``).
FIT_BASELINE = SMOOTH_BASELINE


def measurable_zeta(floor: float = 0.01) -> float:
    """The largest damping ratio a decay fit can measure from one pole pair (``decay_damping``, ``floor``).

    :func:`fsms_design.decay.decay_damping` needs :data:`~fsms_design.decay.MIN_PEAKS`
    half-cycle peaks above ``floor`` times the first; the peaks of one pair fall by
    ``exp(−π ζ/√(1 − ζ²))`` per half-cycle, so ``(MIN_PEAKS − 1) π ζ/√(1 − ζ²) ≤ ln(1/floor)``:
    ζ ≤ 0.439 at 1 %.
    """
    from ..decay import MIN_PEAKS

    x = math.log(1.0 / float(floor)) / (MIN_PEAKS - 1)
    return x / math.hypot(math.pi, x)


def pluck_duration(pred: LoopPrediction, max_duration: float = 60.0) -> float:
    """``1 + 6/(ζ_1 ω_1)`` s: six time constants of the predicted first mode, at most ``max_duration`` [s]."""
    mode1 = min(pred.modes, key=lambda m: m.index)
    return float(min(max_duration, 1.0 + 6.0 / max(mode1.damping_ratio * mode1.frequency_rad_s, 1e-3)))


def pluck_response(parts: LoopParts, plant: FsmsModel, steps: int, pluck_m: float = 0.02) -> Array:
    """Tip deflection ``φ(L)ᵀ q_f`` of the linear sampled loop released as the simulator releases a pluck.

    The start of :func:`fsms_design.sim.simulate` (the realistic loop's carry): the truth plant
    at rest in the static pluck of ``pluck_m``, the armature current zero, the sensor chain
    settled at it (:meth:`~fsms_design.sensors.SensorSuite.chain_initial`), and on the first
    sample the estimator starts at the reading, ``s = G_0 y`` (the one-period map with
    ``F = 0, G_y = G_0, G_u = 0``); then ``X[k+1] = M X[k]``
    (:func:`~fsms_design.prediction.one_period_map`).  Without the converters, the noise and
    the geometric nonlinearity this is the small-pluck limit of the simulated tip (measured on
    ``unitau`` at 1 ms, ζ = 0.2: within 0.1 % of a 0.2 mm simulated pluck scaled, against 28 %
    from a start with the chain and the estimator at zero).

    Parameters
    ----------
    parts
        The loop (its ``gain`` the law's ``K``).
    plant
        Its truth plant (``P`` modes).
    steps
        Controller samples to return (the first at ``t = 0``).
    pluck_m
        Static tip deflection [m].

    Returns
    -------
    ndarray, shape (steps,)
        The tip deflection at ``t_k = k Ts`` [m].
    """
    from ..numerics import pluck_shape
    from ..sensors import SensorSuite

    est = parts.estimator
    m = one_period_map(parts)
    m_first = one_period_map(replace(parts, estimator=replace(est, F=np.zeros_like(est.F), G_y=est.G0,
                                                                  G_u=np.zeros_like(est.G_u))))
    x_mech = np.zeros(2 * plant.n + 2)
    x_mech[1 : plant.n + 1] = pluck_m * pluck_shape(plant)
    chain = SensorSuite(plant, parts.sample_time, parts.servo_sample_time).chain_initial(x_mech)
    x = np.zeros(m.shape[0])
    x[: 2 * plant.n + 3 + chain.size] = np.r_[x_mech, 0.0, chain]
    tip, phi = np.empty(int(steps)), np.asarray(plant.tip, float)
    for k in range(int(steps)):
        tip[k] = phi @ x[1 : plant.n + 1]
        x = (m_first if k == 0 else m) @ x
    return tip


def linear_fit_damping(parts: LoopParts, plant: FsmsModel, duration_s: float, pluck_m: float = 0.02) -> float | None:
    """The damping fitted to the tip decay of the linear loop's own response to a pluck.

    :func:`pluck_response` (the simulator's start) over ``duration_s`` (e.g.
    :func:`pluck_duration`), and the fit of :func:`realised_damping`
    (:func:`fsms_design.decay.decay_damping` down to 1 % of the first peak, cubic baseline).
    Where one pole pair carries the first mode it is that mode's damping; where a beam mode
    and a servo pair share the beam (slow sampling) it is what the tip decay shows of their
    mixture, which the realistic simulation follows.  ``None``: no decay measured.
    """
    from ..decay import decay_damping

    ts = parts.sample_time
    steps = max(8, round(float(duration_s) / ts))
    tip = pluck_response(parts, plant, steps, pluck_m)
    est = decay_damping(np.arange(steps) * ts, tip, t_start=0.0, floor=0.01, baseline=FIT_BASELINE)
    return float(est.zeta) if est.measured and math.isfinite(est.zeta) else None


def realised_damping(model: FsmsModel, K: Array, pred: LoopPrediction, *, estimator: str = "kalman",
                     q_r0: float = 0.0, pluck_m: float = 0.02, seed: int = 0,
                     max_duration: float = 60.0, servo: ServoGains | None = None) -> dict[str, Any]:
    """Damping fitted to the tip decay of the realistic nonlinear loop after a pluck.

    :func:`fsms_design.sim.simulate` (default truth plant, converters, noise, ``estimator``)
    for ``1 + 6/(ζ_1 ω_1)`` s (six time constants of the predicted first mode, at most
    ``max_duration``), then :func:`fsms_design.decay.decay_damping` down to 1 % of the first
    peak with a cubic baseline (:data:`FIT_BASELINE`; the quantisation floor is about 0.1 mm
    of a 20 mm pluck).  Returns the fitted ``zeta`` (``None`` unless measured well), its
    frequency, the measurement status and the predicted damping of the plant mode nearest the
    fitted frequency, the peak motor voltage per millimetre of pluck
    (``peak_voltage_per_mm`` [V/mm], the effort on the rig) and the joint's peak swing from
    ``q_r0`` (``peak_joint_swing_rad``: the nonlinear loop's coupling falls as ``cos q_r``).
    ``servo``: the joint servo's gains when not the designed ones (an optimised servo).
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
    est = decay_damping(r.t, r.column("tip_deflection"), t_start=0.0, floor=0.01, baseline=FIT_BASELINE)
    near = min(pred.modes, key=lambda m: abs(m.frequency_rad_s - est.omega_d)) if math.isfinite(est.omega_d) else mode1
    ran = r.status is Status.OK and r.n_time > 0  # a run that stopped early measured nothing (no numbers from it)
    z = est.zeta if ran else math.nan
    volts = float(np.max(np.abs(r.column("voltage")))) if ran and r.has("voltage") else math.nan
    swing = float(np.max(np.abs(r.column("q_r") - q_r0))) if ran else math.nan
    return {"zeta": float(z) if math.isfinite(z) else None, "omega_d_rad_s": float(est.omega_d),
            "status": est.verdict.status.value if r.status is Status.OK else r.status.value,
            "reason": est.verdict.reason if r.status is Status.OK else r.message,
            "predicted_mode": near.index, "predicted_mode_zeta": near.damping_ratio,
            "duration_s": duration, "pluck_m": float(pluck_m),
            "peak_voltage_per_mm": volts / (1e3 * float(pluck_m)) if math.isfinite(volts) else None,
            "peak_joint_swing_rad": swing if math.isfinite(swing) else None,
            "simulation_time_s": time.perf_counter() - t0}
