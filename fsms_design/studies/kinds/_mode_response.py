"""A plant mode's response in the realistic loop, fitted against the loop prediction.

Started at rest in the mode's shape, the same-noise run from rest subtracted, the mode's modal
coordinate demodulated at its predicted frequency and its log envelope fitted for the rate
``σ``; averaged over noise seeds with a standard error.  Shared by the ``method-comparison``
study (the least-damped mode of each design) and the ``robustness`` study (its nonlinear checks).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ...config import Rig
from ...model import FsmsModel
from ...plant import DisturbanceSpec
from ...sensors import SensorSuite
from ...sim import SimulationSpec, simulate
from ...status import Status
from ._common import decimate

#: The fit of a response starts after the estimator's start-up transient and ends when the mode's
#: envelope has fallen to this fraction of its start (below it the sensor noise and the quantisation
#: floor take over) or grown ``GROWTH_END`` times (further on, the joint's motion leaves the linear range).
START_S, DECAY_END, GROWTH_END = 0.02, 0.3, 10.0
#: Fewest samples a fit takes, and how far a fast decay is followed to get them.
MIN_FIT, DEEP_DECAY_END = 20, 0.03
#: Periods of the mode the demodulating average spans: it rejects the other modes (the nearest on
#: the default rig is a third of the mode's frequency away, attenuated below 1/20).
DEMOD_PERIODS = 8
#: Realised rate within this relative distance of the predicted one, or within ``SE_BOUND``
#: standard errors of the mean over the noise seeds, the response agrees.  With the noise and the
#: converters' rounding in the loop, one run of a mode damped at ζ ≈ 0.003 on ``unitau`` misses
#: its rate by 7 % rms over noise seeds (measured, 10 seeds on each of four designs, up to 19 %):
#: the rounding is not cancelled by subtracting the same-noise run from rest, and drives the
#: lightly damped mode.  The mean over the seeds and its standard error say how far off it is.
RATE_TOLERANCE, SE_BOUND = 0.05, 3.0


def demodulated_envelope(t: np.ndarray, eta: np.ndarray, omega: float,
                         periods: int = DEMOD_PERIODS) -> tuple[np.ndarray, np.ndarray]:
    """Envelope of the component of ``eta`` at ``omega``: ``2 |mean(η e^{−iωt})|`` over ``periods`` periods.

    A complex demodulation (a moving average of ``η e^{−iωt}``): a lightly damped mode
    ``A e^{σt} cos(ωt + φ)`` gives ``A e^{σt}`` (to ``O(σ T)`` of the window ``T``), components at
    other frequencies ``ω'`` fall as ``1 / (|ω − ω'| T / 2)``.  Returns the window centres and the
    envelope.
    """
    dt = float(t[1] - t[0])
    width = max(1, round(periods * 2.0 * np.pi / omega / dt))
    if width >= t.size:
        return t[:0], eta[:0]
    box = np.full(width, 1.0 / width)
    env = 2.0 * np.abs(np.convolve(eta * np.exp(-1j * omega * t), box, mode="valid"))
    return np.convolve(t, box, mode="valid"), env


def modal_rate(t: np.ndarray, env: np.ndarray, end: int) -> tuple[float | None, int]:
    """Log-linear slope [1/s] of ``env`` from :data:`START_S` to the first of ``end``, decay to
    :data:`DECAY_END` or growth to :data:`GROWTH_END` of its start, and the samples fitted.

    A fast-decaying mode that gives fewer than :data:`MIN_FIT` samples so is fitted on to
    :data:`DEEP_DECAY_END` (a few samples per e-fold at the controller's rate)."""
    if env.size == 0 or env[0] <= 0.0:
        return None, 0
    keep = np.zeros(0, int)
    for decay_end in (DECAY_END, DEEP_DECAY_END):
        stop = np.flatnonzero((env < decay_end * env[0]) | (env > GROWTH_END * env[0]))
        last = min(end, int(stop[0]) if stop.size else env.size)
        keep = np.flatnonzero(t[:last] > START_S)
        if keep.size >= MIN_FIT:
            return float(np.polyfit(t[keep], np.log(env[keep]), 1)[0]), int(keep.size)
    return None, int(keep.size)


def start_amplitude(plant: FsmsModel, mode: int, gauge_fraction: float, growing: bool) -> float:
    """Coefficient of the locked shape of ``mode`` whose largest gauge reading is ``gauge_fraction`` of
    the AD converter's range (a third of that for a mode predicted to grow: it is fitted until it has
    grown :data:`GROWTH_END` times, still well inside the converter's range and the joint's linear
    range; a smaller start would begin in the converters' rounding)."""
    suite = SensorSuite(plant)
    shape = plant.locked_modes[1][:, mode - 1]
    volts = float(np.max(np.abs(suite.gains[2] * suite.strain_matrix @ shape)))
    return gauge_fraction * plant.rig.sensors.adc_range / volts * (0.3 if growing else 1.0)


def _limit_index(r: Any, rig: Rig) -> int | None:
    """First sample at a limit (acceleration demand or amplifier voltage), ``None`` if none."""
    at_limit = np.abs(r.u) >= rig.servo.acceleration_limit
    if r.has("voltage"):
        at_limit |= np.abs(r.column("voltage")) >= 0.999 * rig.motor.voltage_limit
    hit = np.flatnonzero(at_limit)
    return int(hit[0]) if hit.size else None


def response_duration(omega: float, sigma: float, cap: float) -> float:
    """Length [s] of a run that covers the fit: :data:`START_S`, the demodulating window and 1.5 times
    the time to decay to :data:`DEEP_DECAY_END` (or grow :data:`GROWTH_END` times) at rate ``sigma``; at
    most ``cap``."""
    span = math.log(GROWTH_END if sigma > 0 else 1.0 / DEEP_DECAY_END) / max(abs(sigma), 1e-12)
    return min(cap, START_S + DEMOD_PERIODS * 2.0 * math.pi / omega + 1.5 * span)


def _initial_response(model: FsmsModel, law: Any, estimator: str, plant: FsmsModel, x0: np.ndarray,
                      duration: float, seed: int) -> tuple[Any, np.ndarray]:
    """The realistic run from ``x0`` and its state minus that of the same run (same noise) from rest.

    The difference is the loop's response to the initial state alone: exact for the linear loop, so
    the fit does not see the noise-driven motion of a lightly damped mode (the converters' rounding
    is the remaining nonlinearity)."""
    runs = [simulate(SimulationSpec(model, law, estimator=estimator, duration=duration, plant_modes=plant.n,
                                    disturbance=DisturbanceSpec("none"), initial_state=x, seed=seed,
                                    plant_rig=None if plant.rig == model.rig else plant.rig))
            for x in (x0, np.zeros_like(x0))]
    return runs[0], runs[0].x - runs[1].x


def _fit_run(model: FsmsModel, law: Any, estimator: str, plant: FsmsModel, x0: np.ndarray, mode: int,
             omega: float, duration: float, seed: int) -> tuple[float | None, int, Any, np.ndarray, int | None]:
    """One seed: the realised rate, samples fitted, the run, ``η`` of the response and the first limit."""
    r, dx = _initial_response(model, law, estimator, plant, x0, duration, seed)
    p = plant.n
    proj = (plant.locked_modes[1].T @ plant.M_ff_locked)[mode - 1]
    eta = dx[:, 1 : p + 1] @ proj
    tc, env = demodulated_envelope(r.t, eta, omega)
    hit = _limit_index(r, model.rig)
    rate, fitted = modal_rate(tc, env, env.size if hit is None else int(np.searchsorted(tc, r.t[hit])))
    return rate, fitted, r, eta, hit


def mode_response(model: FsmsModel, law: Any, estimator: str, pred: Mapping[str, Any], mode: int, *,
                  duration: float, gauge_fraction: float, seeds: tuple[int, ...], plant_rig: Rig | None = None,
                  max_points: int = 1500) -> dict[str, Any]:
    """The realistic nonlinear loop started at rest in plant mode ``mode``'s locked shape; its realised rate.

    For each noise seed the modal coordinate ``η = φ_kᵀ M q_f`` of the response to the initial
    state (:func:`_initial_response`) is demodulated at the predicted frequency
    (:func:`demodulated_envelope`); the log-linear slope of its envelope (:func:`modal_rate`,
    up to the first sample at a limit) is that run's rate.  Their mean and standard error are
    set beside the predicted ``σ = −ζ ω``; the first seed's ``η`` is kept for the figure.  ``pred``
    holds the loop prediction's ``plant_modes`` and per-mode ``mode``, ``omega``, ``zeta`` and
    ``designed``; ``plant_rig`` is the truth plant's rig (default the design's); the run lasts
    :func:`response_duration` with ``duration`` as the cap.
    """
    p = int(pred["plant_modes"])
    plant = FsmsModel(model.rig if plant_rig is None else plant_rig, p)
    j = list(pred["mode"]).index(mode)
    omega, zeta = float(pred["omega"][j]), float(pred["zeta"][j])
    sigma = -zeta * omega
    x0 = np.zeros(2 * p + 2)
    x0[1 : p + 1] = start_amplitude(plant, mode, gauge_fraction, sigma >= 0) * plant.locked_modes[1][:, mode - 1]
    duration = response_duration(omega, sigma, duration)
    fits = [_fit_run(model, law, estimator, plant, x0, mode, omega, duration, s) for s in seeds]
    rates = np.array([f[0] for f in fits if f[0] is not None])
    rate = float(np.mean(rates)) if rates.size == len(fits) else None
    se = float(np.std(rates, ddof=1) / np.sqrt(rates.size)) if rate is not None and rates.size > 1 else None
    bad = next((f[2] for f in fits if f[2].status is not Status.OK), fits[0][2])
    status, reason = _rate_status(rate, se, sigma, min(f[1] for f in fits), bad)
    r, eta = fits[0][2], fits[0][3]
    sl = decimate(r.t, max_points)
    return {"estimator": estimator, "mode": mode, "designed": bool(pred["designed"][j]), "omega": omega,
            "zeta_predicted": zeta, "sigma_predicted": sigma, "sigma_realised": rate, "sigma_se": se,
            "seeds": len(seeds), "zeta_realised": None if rate is None else -rate / omega,
            "samples_fitted": min(f[1] for f in fits), "start_tip_m": float(abs(plant.tip @ x0[1 : p + 1])),
            "limited": any(f[4] is not None for f in fits), "sim_status": bad.status.value,
            "status": status.value, "reason": reason, "plant_modes": int(r.info["plant_modes"]),
            "t": np.array(r.t[sl]), "eta": np.array(eta[sl] / eta[0])}


def _rate_status(rate: float | None, se: float | None, sigma: float, fitted: int, r: Any) -> tuple[Status, str]:
    """``ok`` within :data:`RATE_TOLERANCE` or :data:`SE_BOUND` standard errors, ``warning`` outside,
    ``fit-poor`` without a fit; a run that did not end ``ok`` gives its own status."""
    if r.status is not Status.OK:
        return r.status, r.message
    if rate is None:
        return Status.FIT_POOR, f"only {fitted} samples in the fit window"
    if abs(rate - sigma) <= max(RATE_TOLERANCE * abs(sigma), SE_BOUND * (se or 0.0)):
        return Status.OK, ""
    spread = "" if se is None else f" ± {se:.2g} (standard error)"
    return Status.WARNING, f"realised rate {rate:.4g}{spread} 1/s vs predicted {sigma:.4g} 1/s"
