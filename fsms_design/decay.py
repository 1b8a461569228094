"""A free decay measured: damping ratio, decay time and peak envelope (the one decay fit).

This module is the one place where a decay is measured (damping ratio, decay time, peak
envelope); the closed-loop metrics (:mod:`fsms_design.analysis`), studies and plots take
their numbers from here.

The damping ratio of the dominant (first) mode is estimated from a free decay two ways:

- **logarithmic decrement over peaks**: one extremum per half-cycle (between
  zero crossings with hysteresis), ``ln|p_k| = a − σ t_k`` fitted by least squares,
  ``ω_d = π / mean half-period``, so the decrement per cycle is ``δ = 2π σ / ω_d`` and
  ``ζ = δ / sqrt(4π^2 + δ^2) = σ / sqrt(σ^2 + ω_d^2)``;
- **damped-sinusoid fit**: ``y = A e^{−σ(t−t_0)} cos(ω_d (t−t_0) + φ) + b(t)`` fitted by
  nonlinear least squares over the same window, started from the decrement estimate; the
  baseline ``b`` is a constant, or with ``baseline = d > 0`` a polynomial of degree ``d`` in
  time over the window.  A slow second component of the response (a pole pair well below the
  mode, e.g. the joint regulation's, seen by the tip) is not a constant over a window of a few
  cycles: the constant-baseline fit then reads part of it as the mode's decay.  A cubic
  baseline removes that bias (:data:`SMOOTH_BASELINE`; measured on a linear sampled loop whose
  first-mode pair has ζ = 0.2 and a slow pair carries 6 % of the tip: 0.212 with the constant,
  0.19997 with the cubic).

Both use the window from the end of the excitation to the peak where the amplitude
falls below ``floor`` times the first peak, so later noise or limit cycles do not bias them.

**A measured damping is a number only when the decay was measured well** (the measurement
status of :class:`DecayEstimate`, from :mod:`fsms_design.status`):

- ``no-decay``: fewer than :data:`MIN_PEAKS` half-cycle peaks above the floor (where the
  signal fell under the floor that fast, the reason gives the least damping the fall implies,
  ``zeta_at_least``: a fast decay is not a missing one), or the first
  peak less than :data:`MIN_SIGNAL_TO_NOISE` times the *noise floor*, the RMS of the signal
  after the decay window (measured when at least one period of record is left after it; a
  decay that lasts the whole record has no floor to compare with, and the fit's residual
  below decides);
- ``fit-poor``: a decay above the noise floor that the damped sinusoid does not describe: a
  fit that failed, an RMS residual above :data:`MAX_FIT_RESIDUAL` of the first amplitude, the
  fit and the decrement disagreeing by more than :data:`MAX_ESTIMATE_SPREAD` of their
  damping ratio (and more than 0.002 in absolute), or a growing oscillation (``σ <= 0``) of
  a passive loop (no vibration law: energy can only leave the beam);
- ``ok`` otherwise.  ``zeta`` is then the fit's ratio; in every other case it is NaN (``None`` in
  JSON) and the reason and the numbers are in the estimate's :attr:`DecayEstimate.verdict`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .errors import InputError
from .status import Status, Verdict

Array = NDArray[np.float64]
#: Fewest half-cycle peaks for a decay estimate.
MIN_PEAKS = 4
#: Least ratio of the first peak to the noise floor for a decay to be measured (20 dB): the
#: peaks of noise alone reach 3-4 times its RMS, and a decay from 10 times the floor spans
#: at least ln 10 = 2.3 e-folds above it.
MIN_SIGNAL_TO_NOISE = 10.0
#: Largest RMS residual of the damped-sinusoid fit relative to its first amplitude.  A clean
#: decay of the realistic loop (sensor noise, the truth plant's higher modes) fits within
#: 0.02 on the presets (every law, estimator, disturbance; ζ 0.01-0.2); noise fitted as a
#: decay leaves 2 and more, two beating modes of equal size 0.5.
MAX_FIT_RESIDUAL = 0.15
#: Largest relative disagreement between the fit's and the decrement's damping ratio.
MAX_ESTIMATE_SPREAD = 0.5
#: Degree of the smooth baseline for decays that carry a slow second component (module docstring):
#: a cubic over the window follows a slow pair through about half its period.
SMOOTH_BASELINE = 3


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
    message
        How the estimate went, in words.
    first_peak, noise_floor
        The first peak used and the noise floor it is compared with (module docstring).
    verdict
        The measurement status (``ok``, ``no-decay``, ``fit-poor``) with its reason and numbers.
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
    first_peak: float = math.nan
    noise_floor: float = math.nan
    verdict: Verdict = field(default_factory=lambda: Verdict(Status.NO_DECAY, "not measured"))

    @property
    def measured(self) -> bool:
        """Whether the decay was measured well (the verdict is ``ok``)."""
        return self.verdict.ok

    @property
    def zeta(self) -> float:
        """The measured damping ratio (the fit's) when the decay was measured well, else NaN."""
        return self.zeta_fit if self.measured else math.nan

    def to_json(self) -> dict[str, Any]:
        """Plain values (NaN as ``None``); the damping ratios only where measured well.

        Returns
        -------
        dict
            ``status`` and ``reason`` of the verdict, ``zeta`` (``None`` unless measured well),
            the fit's and the decrement's ratios, ``σ``, ``ω_d``, peaks, window, residual,
            first peak and noise floor.
        """
        def f(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        good = self.measured
        return {"status": self.verdict.status.value, "reason": self.verdict.reason,
                "zeta": f(self.zeta), "zeta_log_decrement": f(self.zeta_log_decrement) if good else None,
                "zeta_fit": f(self.zeta_fit) if good else None,
                "sigma_1_s": f(self.sigma), "omega_d_rad_s": f(self.omega_d),
                "log_decrement": f(self.log_decrement), "n_peaks": self.n_peaks,
                "window_s": [f(self.window[0]), f(self.window[1])], "fit_rms_rel": f(self.fit_rms),
                "first_peak": f(self.first_peak), "noise_floor": f(self.noise_floor),
                "zeta_at_least": self.verdict.numbers.get("zeta_at_least"), "message": self.message}


def half_cycle_peaks(t: ArrayLike, y: ArrayLike, hysteresis: float | None = None) -> tuple[Array, Array]:
    """One extremum per half-cycle of an oscillation about zero.

    A half-cycle ends when ``y`` crosses from above ``+h`` to below ``−h`` or back
    (``h = hysteresis``, default ``1e-3 max|y|``), so noise near zero cannot split it; the
    extremum of ``|y|`` inside each complete half-cycle is returned.

    Parameters
    ----------
    t, y : array_like
        Sample times [s] and the signal.
    hysteresis : float, optional
        The dead band ``h`` about zero (default ``1e-3 max|y|``).

    Returns
    -------
    t_peaks, y_peaks : ndarray
        Time and signed value of each peak; the first and last, possibly partial,
        half-cycles are dropped.

    Examples
    --------
    >>> t = np.linspace(0.0, 4.0, 4001)
    >>> tp, yp = half_cycle_peaks(t, np.sin(2 * np.pi * t))
    >>> np.round(tp, 3).tolist(), np.round(yp, 3).tolist()
    ([0.75, 1.25, 1.75, 2.25, 2.75, 3.25], [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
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

    Parameters
    ----------
    t, y : array_like
        Sample times [s] and the signal.
    noise : float, optional
        Dead band of the half-cycles.

    Returns
    -------
    ndarray
        The envelope at every sample time.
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

    Parameters
    ----------
    t, y : array_like
        Sample times [s] and the signal.
    fraction : float, optional
        The level, relative to ``|y(t_0)|``.
    noise : float, optional
        Dead band of the half-cycles.

    Returns
    -------
    float
        The decay time [s], or NaN.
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
    return DecayEstimate(nan, nan, nan, nan, nan, n_peaks, window, nan, message,
                         verdict=Verdict(Status.NO_DECAY, f"no decay to measure: {message}", {"n_peaks": n_peaks}))


def _too_fast(est: DecayEstimate, ratio: float) -> DecayEstimate:
    """``est`` of a decay that fell below ``ratio`` of its first peak within ``est.n_peaks`` half-cycles.

    Too few peaks to fit, but the fall itself bounds the decay: a single mode losing at least
    ``ln(1/ratio)`` over ``k`` half-cycles has a decrement ``δ ≥ 2 ln(1/ratio)/k`` per cycle, so
    ``ζ ≥ δ/√(4π² + δ²)`` (an estimate: the peaks of a mixture of modes need not follow one
    mode).  The status stays ``no-decay`` (no damping was measured); the reason and
    ``numbers["zeta_at_least"]`` give the bound, so a fast decay is not read as none.
    """
    k = est.n_peaks
    delta = 2.0 * math.log(1.0 / ratio) / k
    bound = delta / math.hypot(2.0 * math.pi, delta)
    reason = (f"decayed too fast to fit: below {ratio:.3g} of its first peak within {k} half-cycle"
              f"{'s' if k > 1 else ''} (fewer than {MIN_PEAKS}), so ζ ≳ {bound:.2g}")
    object.__setattr__(est, "verdict", Verdict(Status.NO_DECAY, reason, {"n_peaks": k, "zeta_at_least": bound}))
    return est


def decay_damping(t: ArrayLike, y: ArrayLike, *, t_start: float = 0.0, floor: float = 0.05,
                  noise: float = 0.0, passive: bool = False, baseline: int = 0) -> DecayEstimate:
    """Damping ratio of the dominant mode of a free decay, with its measurement status (module docstring).

    Parameters
    ----------
    t, y : array_like
        Samples of the decaying signal (e.g. the tip deflection).
    t_start : float, optional
        Ignore the response before this time (the excitation) [s].
    floor : float, optional
        Stop at the first peak below ``floor`` times the first peak.
    noise : float, optional
        Absolute amplitude below which peaks are ignored (e.g. a few noise rms).
    passive : bool, optional
        The system cannot gain energy (no vibration law): a growing fit is then ``fit-poor``.
    baseline : int, optional
        Degree of the fit's polynomial baseline (0: a constant; :data:`SMOOTH_BASELINE` where a
        slow second component rides under the decay, module docstring).

    Returns
    -------
    DecayEstimate
        The fitted and the log-decrement damping ratios, ``σ``, ``ω_d``, the peaks used and
        the measurement verdict (``ok``, ``no-decay`` or ``fit-poor``); :attr:`DecayEstimate.zeta`
        is NaN unless the decay was measured well.

    Examples
    --------
    An exact damped sinusoid with ``ζ = 0.02`` at 15 rad/s is measured to its ratio:

    >>> t = np.arange(0.0, 20.0, 1e-3)
    >>> zeta, w = 0.02, 15.0
    >>> y = np.exp(-zeta * w * t) * np.cos(w * np.sqrt(1 - zeta**2) * t)
    >>> est = decay_damping(t, y)
    >>> est.verdict.status.value, round(est.zeta, 4)
    ('ok', 0.02)
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    sel = t >= t_start
    t, y = t[sel], y[sel]
    window = (float(t[0]) if t.size else float("nan"), float(t[-1]) if t.size else float("nan"))
    if t.size < 8 or not np.all(np.isfinite(y)):
        return _nan_estimate(window, 0, "too few (or non-finite) samples")
    tp, yp = half_cycle_peaks(t, y, hysteresis=max(noise, 1e-3 * float(np.max(np.abs(y)))))
    below = np.zeros(0, int)
    if tp.size:
        thr = max(floor * abs(yp[0]), noise)
        below = np.flatnonzero(np.abs(yp) < thr)
        if below.size:
            tp, yp = tp[: below[0]], yp[: below[0]]
    if tp.size < MIN_PEAKS:
        est = _nan_estimate(window, int(tp.size), f"only {tp.size} half-cycle peaks above the floor")
        fell = tp.size > 0 and below.size > 0  # a later peak is under the floor: the decay was fast
        return _too_fast(est, float(thr / abs(yp[0]))) if fell else est
    slope, _ = np.polyfit(tp, np.log(np.abs(yp)), 1)
    sigma_ld = -float(slope)
    omega_ld = math.pi / float(np.mean(np.diff(tp)))
    zeta_ld = sigma_ld / math.hypot(sigma_ld, omega_ld)
    delta = 2.0 * math.pi * sigma_ld / omega_ld
    half = 0.5 * math.pi / omega_ld
    win = (t >= tp[0] - half) & (t <= tp[-1] + half)
    fit = _fit_damped_sinusoid(t[win], y[win], tp[0], yp[0], sigma_ld, omega_ld, _baseline_degree(baseline))
    w = (float(t[win][0]), float(t[win][-1]))
    nan = float("nan")
    sigma, omega, rms = fit if fit is not None else (sigma_ld, omega_ld, nan)
    zeta_fit = sigma / math.hypot(sigma, omega) if fit is not None else nan
    tail = y[t > w[1]]
    period = 2.0 * math.pi / omega_ld
    after = tail.size > 1 and t[-1] - w[1] >= period
    noise_floor = float(np.sqrt(np.mean(tail**2))) if after else nan
    est = DecayEstimate(zeta_ld, zeta_fit, sigma, omega, delta, int(tp.size), w, rms,
                        "ok" if fit is not None else "damped-sinusoid fit did not converge",
                        first_peak=float(abs(yp[0])), noise_floor=noise_floor)
    object.__setattr__(est, "verdict", _decay_verdict(est, passive))
    return est


def _decay_verdict(est: DecayEstimate, passive: bool) -> Verdict:
    """The measurement status of a decay estimate (the criteria of the module docstring).

    The noise floor is measured only where the record goes on for a period after the decay
    window; where the decay lasts the whole record there is no floor to compare with, and the
    fit's residual alone says whether the signal was a decay.
    """
    numbers = {"first_peak": est.first_peak, "noise_floor": est.noise_floor, "fit_rms_rel": est.fit_rms,
               "n_peaks": est.n_peaks, "zeta_fit_raw": est.zeta_fit, "zeta_log_decrement_raw": est.zeta_log_decrement,
               "sigma_1_s": est.sigma}
    numbers = {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in numbers.items()}
    snr = est.first_peak / est.noise_floor if est.noise_floor > 0 else math.inf
    if math.isfinite(est.noise_floor) and not snr >= MIN_SIGNAL_TO_NOISE:
        return Verdict(Status.NO_DECAY, f"no decay above the noise floor: first peak {est.first_peak:.3g} is "
                                        f"{snr:.3g} times the noise floor {est.noise_floor:.3g} measured after it "
                                        f"(at least {MIN_SIGNAL_TO_NOISE:g} needed)", numbers)
    if not math.isfinite(est.zeta_fit):
        return Verdict(Status.FIT_POOR, "the damped-sinusoid fit did not converge", numbers)
    if est.fit_rms > MAX_FIT_RESIDUAL:
        return Verdict(Status.FIT_POOR, f"the damped sinusoid does not describe the decay: RMS residual "
                                        f"{est.fit_rms:.3g} of the amplitude (at most {MAX_FIT_RESIDUAL:g})", numbers)
    spread = abs(est.zeta_fit - est.zeta_log_decrement)
    if spread > max(MAX_ESTIMATE_SPREAD * abs(est.zeta_fit), 0.002):
        return Verdict(Status.FIT_POOR, f"the fit (zeta {est.zeta_fit:.3g}) and the peak decrement (zeta "
                                        f"{est.zeta_log_decrement:.3g}) disagree", numbers)
    if passive and est.sigma <= 0.0:
        return Verdict(Status.FIT_POOR, f"a growing oscillation (sigma {est.sigma:.3g} 1/s) fitted to a passive "
                                        "loop, which cannot gain energy", numbers)
    return Verdict(Status.OK, "", numbers)


def _baseline_degree(baseline: object) -> int:
    """The checked degree of the fit's baseline (an integer in ``[0, 3]``)."""
    if isinstance(baseline, bool) or not isinstance(baseline, int | np.integer) or not 0 <= int(baseline) <= 3:
        raise InputError("baseline", baseline, "an integer degree in [0, 3] of the fit's polynomial baseline")
    return int(baseline)


def _fit_damped_sinusoid(t: Array, y: Array, t0: float, a0: float, sigma0: float, omega0: float,
                         degree: int = 0) -> tuple[float, float, float] | None:
    """Least-squares ``A e^{−σ(t−t0)} cos(ω(t−t0) + φ) + Σ_j c_j τ^j``; ``(σ, ω, rms/|A|)`` or ``None``.

    ``τ = (t − t0)/(t_end − t0)`` on the window (so the baseline's coefficients are comparable);
    ``degree = 0`` is the constant baseline.
    """
    step = max(1, t.size // 20000)  # ≥ 20 points per period remain for any sampled decay
    tt, yy = t[::step] - t0, y[::step]
    scale = abs(a0)
    span = max(float(tt[-1]), 1e-12)
    powers = np.vstack([(tt / span) ** j for j in range(degree + 1)])
    p0 = np.r_[a0 / scale, sigma0, omega0, np.zeros(degree + 2)]

    def resid(p: Array) -> Array:
        return p[0] * np.exp(-p[1] * tt) * np.cos(p[2] * tt + p[3]) + p[4:] @ powers - yy / scale

    try:
        sol = least_squares(resid, p0, x_scale=np.r_[1.0, max(abs(sigma0), 1e-3), omega0, np.ones(degree + 2)],
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not sol.success or not np.all(np.isfinite(sol.x)) or sol.x[2] <= 0:
        return None
    rms = float(np.sqrt(np.mean(sol.fun**2)) / max(abs(sol.x[0]), 1e-300))
    return float(sol.x[1]), float(sol.x[2]), rms
