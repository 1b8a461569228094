"""Metrics of a closed-loop response: damping and decay time from the decay, envelope, settling, peaks, RMS.

This module is the one place where a decay is measured (damping ratio, decay time, peak
envelope); studies and plots take their numbers from here.

The damping ratio of the dominant (first) mode is estimated from a free decay two ways:

- **logarithmic decrement over peaks**: one extremum per half-cycle (between
  zero crossings with hysteresis), ``ln|p_k| = a − σ t_k`` fitted by least squares,
  ``ω_d = π / mean half-period``, so the decrement per cycle is ``δ = 2π σ / ω_d`` and
  ``ζ = δ / sqrt(4π^2 + δ^2) = σ / sqrt(σ^2 + ω_d^2)``;
- **damped-sinusoid fit**: ``y = A e^{−σ(t−t_0)} cos(ω_d (t−t_0) + φ) + c`` fitted by
  nonlinear least squares over the same window, started from the decrement estimate.

Both use the window from the end of the excitation to the peak where the amplitude
falls below ``floor`` times the first peak, so later noise or limit cycles do not bias them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

Array = NDArray[np.float64]
#: Fewest half-cycle peaks for a decay estimate.
MIN_PEAKS = 4


@dataclass(frozen=True)
class DecayEstimate:
    """Damping of a free decay.

    Attributes
    ----------
    zeta_log_decrement, zeta_fit
        Damping ratio from the logarithmic decrement and from the damped-sinusoid fit
        (NaN where not available; ``message`` says why).
    sigma, omega_d
        Decay rate [1/s] and damped frequency [rad/s] of the fit (decrement if the fit failed).
    log_decrement
        ``δ`` per cycle from the peaks.
    n_peaks
        Half-cycle peaks used.
    window
        ``(t_start, t_end)`` of the data used [s].
    fit_rms
        RMS residual of the fit relative to its first amplitude.
    """

    zeta_log_decrement: float
    zeta_fit: float
    sigma: float
    omega_d: float
    log_decrement: float
    n_peaks: int
    window: tuple[float, float]
    fit_rms: float
    message: str

    @property
    def zeta(self) -> float:
        """The best estimate: the fit where it succeeded, else the decrement."""
        return self.zeta_fit if math.isfinite(self.zeta_fit) else self.zeta_log_decrement

    def to_json(self) -> dict[str, Any]:
        """Plain values (NaN as ``None``)."""
        def f(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {"zeta_log_decrement": f(self.zeta_log_decrement), "zeta_fit": f(self.zeta_fit),
                "sigma_1_s": f(self.sigma), "omega_d_rad_s": f(self.omega_d),
                "log_decrement": f(self.log_decrement), "n_peaks": self.n_peaks,
                "window_s": [f(self.window[0]), f(self.window[1])], "fit_rms_rel": f(self.fit_rms),
                "message": self.message}


def half_cycle_peaks(t: ArrayLike, y: ArrayLike, hysteresis: float | None = None) -> tuple[Array, Array]:
    """One extremum per half-cycle of an oscillation about zero.

    A half-cycle ends when ``y`` crosses from above ``+h`` to below ``−h`` or back
    (``h = hysteresis``, default ``1e-3 max|y|``), so noise near zero cannot split it; the
    extremum of ``|y|`` inside each complete half-cycle is returned.

    Returns
    -------
    (t_peaks, y_peaks)
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if y.size == 0:
        return np.zeros(0), np.zeros(0)
    h = 1e-3 * float(np.max(np.abs(y))) if hysteresis is None else float(hysteresis)
    state = np.zeros(y.size, dtype=int)
    state[y > h] = 1
    state[y < -h] = -1
    idx = np.flatnonzero(state)
    if idx.size == 0:
        return np.zeros(0), np.zeros(0)
    s = state[idx]
    change = np.flatnonzero(np.diff(s) != 0)
    # Boundaries: first index of each run of equal sign (ignoring the dead band).
    starts = np.r_[idx[0], idx[change + 1]]
    ends = np.r_[idx[change + 1], y.size]
    tp, yp = [], []
    for k in range(1, len(starts) - 1):  # drop the first and last (possibly partial) half-cycles
        seg = slice(starts[k], ends[k])
        j = starts[k] + int(np.argmax(np.abs(y[seg])))
        tp.append(t[j])
        yp.append(y[j])
    return np.asarray(tp), np.asarray(yp)


def peak_envelope(t: ArrayLike, y: ArrayLike, *, noise: float = 0.0) -> Array:
    """Upper envelope of ``|y|`` through its half-cycle peaks (:func:`half_cycle_peaks`).

    Linear between ``|y(t_0)|`` and the peaks, held after the last one; ``noise`` is the
    dead band of the half-cycles (0: every sign change ends one).
    """
    t = np.asarray(t, float)
    a = np.abs(np.asarray(y, float))
    tp, yp = half_cycle_peaks(t, y, hysteresis=noise)
    if tp.size == 0:
        return np.full_like(a, a.max() if a.size else 0.0)
    return np.interp(t, np.r_[t[0], tp], np.r_[a[0], np.abs(yp)])


def decay_time(t: ArrayLike, y: ArrayLike, fraction: float = 0.02, *, noise: float = 0.0) -> float:
    """First time after which the peak envelope of ``y`` stays below ``fraction`` of ``|y(t_0)|`` [s].

    :func:`peak_envelope` with the dead band ``noise``; the crossing is interpolated between
    the last envelope sample above and the next.  ``nan`` if it never falls below within
    the record (or ``y(t_0) = 0``).
    """
    t = np.asarray(t, float)
    env = peak_envelope(t, y, noise=noise)
    if env.size == 0 or env[0] == 0:
        return float("nan")
    lvl = fraction * env[0]
    above = np.nonzero(env > lvl)[0]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    if last + 1 >= t.size:
        return float("nan")
    e0, e1 = env[last], env[last + 1]
    return float(t[last] + (t[last + 1] - t[last]) * (e0 - lvl) / (e0 - e1))


def _nan_estimate(window: tuple[float, float], n_peaks: int, message: str) -> DecayEstimate:
    nan = float("nan")
    return DecayEstimate(nan, nan, nan, nan, nan, n_peaks, window, nan, message)


def decay_damping(t: ArrayLike, y: ArrayLike, *, t_start: float = 0.0, floor: float = 0.05,
                  noise: float = 0.0) -> DecayEstimate:
    """Damping ratio of the dominant mode of a free decay (see the module docstring).

    Parameters
    ----------
    t, y
        Samples of the decaying signal (e.g. the tip deflection).
    t_start
        Ignore the response before this time (the excitation) [s].
    floor
        Stop at the first peak below ``floor`` times the first peak.
    noise
        Absolute amplitude below which peaks are ignored (e.g. a few noise rms).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    sel = t >= t_start
    t, y = t[sel], y[sel]
    window = (float(t[0]) if t.size else float("nan"), float(t[-1]) if t.size else float("nan"))
    if t.size < 8 or not np.all(np.isfinite(y)):
        return _nan_estimate(window, 0, "too few (or non-finite) samples")
    tp, yp = half_cycle_peaks(t, y, hysteresis=max(noise, 1e-3 * float(np.max(np.abs(y)))))
    if tp.size:
        thr = max(floor * abs(yp[0]), noise)
        below = np.flatnonzero(np.abs(yp) < thr)
        if below.size:
            tp, yp = tp[: below[0]], yp[: below[0]]
    if tp.size < MIN_PEAKS:
        return _nan_estimate(window, int(tp.size), f"only {tp.size} half-cycle peaks above the floor")
    slope, _ = np.polyfit(tp, np.log(np.abs(yp)), 1)
    sigma_ld = -float(slope)
    omega_ld = math.pi / float(np.mean(np.diff(tp)))
    zeta_ld = sigma_ld / math.hypot(sigma_ld, omega_ld)
    delta = 2.0 * math.pi * sigma_ld / omega_ld
    half = 0.5 * math.pi / omega_ld
    win = (t >= tp[0] - half) & (t <= tp[-1] + half)
    fit = _fit_damped_sinusoid(t[win], y[win], tp[0], yp[0], sigma_ld, omega_ld)
    w = (float(t[win][0]), float(t[win][-1]))
    if fit is None:
        return DecayEstimate(zeta_ld, float("nan"), sigma_ld, omega_ld, delta, int(tp.size), w, float("nan"),
                             "damped-sinusoid fit did not converge; log decrement only")
    sigma, omega, rms = fit
    return DecayEstimate(zeta_ld, sigma / math.hypot(sigma, omega), sigma, omega, delta, int(tp.size), w, rms, "ok")


def _fit_damped_sinusoid(t: Array, y: Array, t0: float, a0: float, sigma0: float,
                         omega0: float) -> tuple[float, float, float] | None:
    """Least-squares ``A e^{−σ(t−t0)} cos(ω(t−t0) + φ) + c``; ``(σ, ω, rms/|A|)`` or ``None``."""
    step = max(1, t.size // 20000)  # ≥ 20 points per period remain for any sampled decay
    tt, yy = t[::step] - t0, y[::step]
    scale = abs(a0)
    p0 = np.array([a0 / scale, sigma0, omega0, 0.0, 0.0])

    def resid(p: Array) -> Array:
        return p[0] * np.exp(-p[1] * tt) * np.cos(p[2] * tt + p[3]) + p[4] - yy / scale

    try:
        sol = least_squares(resid, p0, x_scale=np.array([1.0, max(abs(sigma0), 1e-3), omega0, 1.0, 1.0]),
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not sol.success or not np.all(np.isfinite(sol.x)) or sol.x[2] <= 0:
        return None
    rms = float(np.sqrt(np.mean(sol.fun**2)) / max(abs(sol.x[0]), 1e-300))
    return float(sol.x[1]), float(sol.x[2]), rms


def settling_time(t: ArrayLike, y: ArrayLike, band: float = 0.02, final: float = 0.0) -> float:
    """Time after which ``|y − final|`` stays within ``band · max|y − final|`` [s].

    Returns NaN if the last sample is still outside the band (not settled within the run),
    and ``t[0]`` if it never leaves it.
    """
    t = np.asarray(t, float)
    e = np.abs(np.asarray(y, float) - final)
    if e.size == 0:
        return float("nan")
    thr = band * float(np.max(e))
    out = np.flatnonzero(e > thr)
    if out.size == 0:
        return float(t[0])
    if out[-1] == e.size - 1:
        return float("nan")
    return float(t[out[-1] + 1])


def peak_abs(y: ArrayLike) -> float:
    """``max |y|`` (NaN for an empty signal)."""
    y = np.asarray(y, float)
    return float(np.max(np.abs(y))) if y.size else float("nan")


def rms(y: ArrayLike) -> float:
    """Root mean square (NaN for an empty signal)."""
    y = np.asarray(y, float)
    return float(np.sqrt(np.mean(y**2))) if y.size else float("nan")


def joint_drift_rate(t: ArrayLike, q_r: ArrayLike, dq_r: ArrayLike) -> float:
    """Median of ``dq_r cos q_r`` over the second half of the run [rad/s].

    ``d/dt sin q_r = dq_r cos q_r``: the coupling momentum ``Π = M_fr dq_r`` of Eq. 25 is
    ``m_r L_r/2 φ(L) cos q_r dq_r``, so once the beam is quiet the literal Eq. 28 law keeps
    this rate constant while ``dq_r`` itself grows towards the singularity (DESIGN.md
    item 4).  A regulated joint gives 0.
    """
    t = np.asarray(t, float)
    rate = np.asarray(dq_r, float) * np.cos(np.asarray(q_r, float))
    if rate.size == 0:
        return float("nan")
    return float(np.median(rate[t >= 0.5 * (t[0] + t[-1])]))


def _opt(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def closed_loop_metrics(result: Any, *, design_damping: float | None = None, band: float = 0.02,
                        floor: float = 0.05) -> dict[str, Any]:
    """The standard metrics of a :class:`~fsms_design.sim.SimulationResult`.

    The decay is measured on the true tip deflection from the end of the excitation;
    the settling time is the 2 % band of its peak.  ``design_damping`` (the linear
    design's first-mode ratio) is reported beside the estimate with the relative difference.

    Returns
    -------
    dict
        ``estimated_damping_ratio`` (fit, else decrement), ``damping_log_decrement``,
        ``damping_fit``, ``settling_time_s``, ``peak_tip_deflection_m``, ``peak_joint_rad``
        (from the start angle), ``peak_joint_rate_rad_s``, ``final_joint_rate_rad_s`` (mean
        over the last second), ``peak_voltage_v``, ``rms_voltage_v``, ``peak_current_a``,
        ``linear_damping_ratio``, ``damping_difference_rel`` and ``decay`` (details); values
        that do not apply (e.g. voltage of the ideal loop) are ``None``.
    """
    t = result.t
    w = result.column("tip_deflection")
    t_start = result.disturbance.end_time
    dec = decay_damping(t, w, t_start=t_start, floor=floor)
    q = result.column("q_r")
    dq = result.column("dq_r")
    last = t >= (t[-1] - 1.0) if t.size else np.zeros(0, bool)
    out: dict[str, Any] = {
        "estimated_damping_ratio": _opt(dec.zeta),
        "damping_log_decrement": _opt(dec.zeta_log_decrement),
        "damping_fit": _opt(dec.zeta_fit),
        "settling_time_s": _opt(settling_time(t[t >= t_start], w[t >= t_start], band)) if t.size else None,
        "peak_tip_deflection_m": _opt(peak_abs(w)),
        "peak_joint_rad": _opt(peak_abs(q - q[0])) if q.size else None,
        "peak_joint_rate_rad_s": _opt(peak_abs(dq)),
        "final_joint_rate_rad_s": _opt(float(np.mean(dq[last]))) if dq.size else None,
        "joint_drift_rate_rad_s": _opt(joint_drift_rate(t, q, dq)) if dq.size else None,
        "peak_voltage_v": _opt(peak_abs(result.column("voltage"))) if result.has("voltage") else None,
        "rms_voltage_v": _opt(rms(result.column("voltage"))) if result.has("voltage") else None,
        "peak_current_a": _opt(peak_abs(result.column("current"))) if result.has("current") else None,
        "linear_damping_ratio": design_damping,
        "damping_difference_rel": None,
        "decay": dec.to_json(),
    }
    if design_damping and math.isfinite(dec.zeta):
        out["damping_difference_rel"] = dec.zeta / design_damping - 1.0
    return out


def linear_first_mode(model: Any, gain: ArrayLike, q_r0: float = 0.0) -> tuple[float, float]:
    """Damping ratio and frequency [rad/s] of the first flexible mode of ``A − B K`` (design model).

    The first flexible mode is the lowest of the beam modes of
    :func:`fsms_design.modal.beam_modes` (picked by modal participation, the rule ``tune``
    reports its modes by).  ``gain`` is the linearised law's ``K`` (zero: the servo-held
    open loop).
    """
    from .linearize import linearize
    from .modal import beam_modes

    lm = linearize(model, q_r0, "design")
    k = np.asarray(gain, float).reshape(1, -1)
    modes = beam_modes(model, *np.linalg.eig(lm.A - lm.B @ k))
    return float(modes.damping_ratios[0]), float(modes.frequencies_rad_s[0])
