"""Metrics of a closed-loop response: settling, peaks, RMS, joint drift, saturation and the damping.

The damping ratio and decay time come from the one decay fit, :mod:`fsms_design.decay`
(its measurement statuses are documented there). :func:`closed_loop_metrics` adds the
run's saturation (``saturated``: an actuator limit held on more than
:data:`SATURATION_SHARE` of the samples) to the decay's measurement verdict.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .decay import decay_damping
from .status import Status, Verdict, worst

Array = NDArray[np.float64]
#: Largest share of the samples (substeps for the current limit) at an actuator limit before
#: the run is ``saturated``: the loop is then not the linear loop the design or the prediction
#: describe.
SATURATION_SHARE = 0.05


def settling_time(t: ArrayLike, y: ArrayLike, band: float = 0.02, final: float = 0.0) -> float:
    """Time after which ``|y − final|`` stays within ``band · max|y − final|`` [s].

    Returns NaN if the last sample is still outside the band (not settled within the run),
    and ``t[0]`` if it never leaves it.

    Parameters
    ----------
    t, y : array_like
        Sample times [s] and the signal.
    band : float, optional
        Half-width of the band, relative to the largest excursion.
    final : float, optional
        The value the signal settles to.

    Returns
    -------
    float
        The settling time [s], ``t[0]`` or NaN.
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
    """``max |y|`` (NaN for an empty signal).

    Parameters
    ----------
    y : array_like
        The signal.

    Returns
    -------
    float
        The peak absolute value.
    """
    y = np.asarray(y, float)
    return float(np.max(np.abs(y))) if y.size else float("nan")


def rms(y: ArrayLike) -> float:
    """Root mean square (NaN for an empty signal).

    Parameters
    ----------
    y : array_like
        The signal.

    Returns
    -------
    float
        ``sqrt(mean(y^2))``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 1001)[:-1]
    >>> round(rms(np.sin(2 * np.pi * 5 * t)), 6)  # a sine over whole periods: 1/sqrt(2)
    0.707107
    """
    y = np.asarray(y, float)
    return float(np.sqrt(np.mean(y**2))) if y.size else float("nan")


def joint_drift_rate(t: ArrayLike, q_r: ArrayLike, dq_r: ArrayLike) -> float:
    """Median of ``dq_r cos q_r`` over the second half of the run [rad/s].

    ``d/dt sin q_r = dq_r cos q_r``: the coupling momentum ``Π = M_fr dq_r`` of Eq. 25 is
    ``m_r L_r/2 φ(L) cos q_r dq_r``, so once the beam is quiet the literal Eq. 28 law keeps
    this rate constant while ``dq_r`` itself grows towards the singularity (docs/model.rst
    item 4).  A regulated joint gives 0.

    Parameters
    ----------
    t : array_like
        Sample times [s].
    q_r, dq_r : array_like
        Joint angle [rad] and rate [rad/s] at those times.

    Returns
    -------
    float
        The drift rate [rad/s] (NaN for an empty run).
    """
    t = np.asarray(t, float)
    rate = np.asarray(dq_r, float) * np.cos(np.asarray(q_r, float))
    if rate.size == 0:
        return float("nan")
    return float(np.median(rate[t >= 0.5 * (t[0] + t[-1])]))


def _opt(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def saturation_verdict(result: Any, share: float = SATURATION_SHARE) -> Verdict:
    """``saturated`` when an actuator limit held on more than ``share`` of the run, else ``ok``.

    The counts of :attr:`~fsms_design.sim.SimulationResult.saturation` are per servo sample
    (amplifier voltage, DAC, converters; ``m`` servo samples per controller sample), per
    controller sample (the law's acceleration demand) and per substep (the current limit).
    The reason names each limit beyond the share with its fraction.

    Parameters
    ----------
    result : SimulationResult
        A finished run.
    share : float, optional
        The largest fraction of the run an actuator may spend at a limit (default 5 %).

    Returns
    -------
    Verdict
        ``saturated`` or ``ok``, with each limit's share in its numbers.
    """
    n = max(int(result.n_time), 1)
    info = result.info
    servo = info.get("servo") or {}
    ts_servo = servo.get("sample_time_s") or result.sample_time
    m = max(1, round(result.sample_time / ts_servo))
    per_sample = {"acceleration": 1, "current": max(1, int(info.get("substeps", 1)))}
    shares = {k: min(1.0, v / (n * per_sample.get(k, m))) for k, v in result.saturation.items() if v}
    over = {k: v for k, v in shares.items() if v > share}
    numbers = {f"{k}_share": v for k, v in shares.items()}
    if not over:
        return Verdict(Status.OK, "", numbers)
    limits = ", ".join(f"{k} {100 * v:.3g} %" for k, v in sorted(over.items(), key=lambda kv: -kv[1]))
    return Verdict(Status.SATURATED, f"at a limit on more than {100 * share:g} % of the run ({limits} of the "
                                     "samples): not the linear loop", numbers)


def closed_loop_metrics(result: Any, *, design_damping: float | None = None, band: float = 0.02,
                        floor: float = 0.05, passive: bool | None = None) -> dict[str, Any]:
    """The standard metrics of a :class:`~fsms_design.sim.SimulationResult`, with the measurement verdict.

    The decay is measured on the true tip deflection from the end of the excitation;
    the settling time is the 2 % band of its peak.  ``design_damping`` (the linear
    design's first-mode ratio) is reported beside the estimate with the relative difference.
    ``passive`` (default: the run had no vibration law) makes a growing fit ``fit-poor``.

    Parameters
    ----------
    result : SimulationResult
        A finished run.
    design_damping : float, optional
        The linear design's first-mode damping ratio, reported beside the estimate.
    band : float, optional
        The settling band, relative to the peak.
    floor : float, optional
        The decay fit stops at the first peak below this fraction of the first.
    passive : bool, optional
        Whether the loop cannot gain energy (default: the run had no vibration law).

    Returns
    -------
    dict
        ``estimated_damping_ratio``, ``damping_log_decrement`` and ``damping_fit`` (``None``
        unless the decay was measured well, see the module docstring), ``settling_time_s``,
        ``peak_tip_deflection_m``, ``peak_joint_rad`` (from the start angle),
        ``peak_joint_rate_rad_s``, ``final_joint_rate_rad_s`` (mean over the last second),
        ``peak_voltage_v``, ``rms_voltage_v``, ``peak_current_a``, ``linear_damping_ratio``,
        ``damping_difference_rel``, ``decay`` (details, with the decay's own status) and
        ``measurement`` (the verdict ``{"status", "reason", "numbers"}``: the decay's status,
        or ``saturated`` by :func:`saturation_verdict`, the worse of the two); values that do
        not apply (e.g. voltage of the ideal loop) are ``None``.
    """
    t = result.t
    w = result.column("tip_deflection")
    t_start = result.disturbance.end_time
    if passive is None:
        passive = result.law == "none"
    dec = decay_damping(t, w, t_start=t_start, floor=floor, passive=passive)
    q = result.column("q_r")
    dq = result.column("dq_r")
    last = t >= (t[-1] - 1.0) if t.size else np.zeros(0, bool)
    good = dec.measured
    out: dict[str, Any] = {
        "estimated_damping_ratio": _opt(dec.zeta),
        "damping_log_decrement": _opt(dec.zeta_log_decrement) if good else None,
        "damping_fit": _opt(dec.zeta_fit) if good else None,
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
        "measurement": worst([dec.verdict, saturation_verdict(result)]).to_json(),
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

    Parameters
    ----------
    model : FsmsModel
        The design model.
    gain : array_like, shape (2n+2,)
        The gain row, ``u = ddq_r = -K x``.
    q_r0 : float, optional
        Joint angle of the design point [rad].

    Returns
    -------
    zeta : float
        The first beam mode's damping ratio.
    omega : float
        Its frequency [rad/s].
    """
    from .linearize import linearize
    from .modal import beam_modes

    lm = linearize(model, q_r0, "design")
    k = np.asarray(gain, float).reshape(1, -1)
    modes = beam_modes(model, *np.linalg.eig(lm.A - lm.B @ k))
    return float(modes.damping_ratios[0]), float(modes.frequencies_rad_s[0])
