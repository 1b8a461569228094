"""Decay metrics on signals with a known answer: damped sinusoids, envelopes, noise, a second mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsms_design.analysis import (
    joint_drift_rate,
    linear_first_mode,
    peak_abs,
    rms,
    settling_time,
)
from fsms_design.decay import decay_damping, half_cycle_peaks

from .conftest import make_model


def _decay(zeta: float, omega_n: float, t: np.ndarray, amp: float = 0.02, phase: float = 0.3) -> np.ndarray:
    sigma = zeta * omega_n
    wd = omega_n * math.sqrt(1 - zeta**2)
    return amp * np.exp(-sigma * t) * np.cos(wd * t + phase)


@pytest.mark.parametrize(("zeta", "omega"), [(0.0064, 15.3), (0.02, 15.3), (0.05, 48.3), (0.2, 5.0)])
def test_exact_damped_sinusoid(zeta: float, omega: float) -> None:
    """Both estimators recover ζ of an exact decay (peaks of e^{−σt}cos lie on a shifted envelope)."""
    t = np.arange(0, 60.0, 1e-3)
    est = decay_damping(t, _decay(zeta, omega, t))
    # Fit: the model is exact, so only the solver tolerance remains (1e-6 relative).
    assert est.zeta_fit == pytest.approx(zeta, rel=1e-6)
    # Peaks located on a 1 ms grid: their amplitudes are off by O((ω dt)^2), ~1e-4 relative.
    assert est.zeta_log_decrement == pytest.approx(zeta, rel=5e-3)
    assert est.omega_d == pytest.approx(omega * math.sqrt(1 - zeta**2), rel=1e-6)
    assert est.n_peaks >= 4 and est.message == "ok"
    assert est.log_decrement == pytest.approx(2 * math.pi * zeta / math.sqrt(1 - zeta**2), rel=5e-3)


def test_noise_offset_and_second_mode(rng: np.random.Generator) -> None:
    """Measurement noise, a DC offset and a fast, well-damped second mode barely move the estimate."""
    t = np.arange(0, 30.0, 1e-3)
    y = _decay(0.02, 15.3, t) + 2e-4 + 0.002 * np.exp(-0.05 * 200 * t) * np.sin(200 * t)
    y = y + 5e-5 * rng.standard_normal(t.size)
    est = decay_damping(t, y, floor=0.05, noise=3e-4)
    # 2 % of ζ: the noise is 0.25 % of the first peak, the offset 1 %.
    assert est.zeta_fit == pytest.approx(0.02, rel=0.02)
    assert est.zeta_log_decrement == pytest.approx(0.02, rel=0.05)


@pytest.mark.parametrize(("amp", "phase"), [(0.06, 0.3), (0.06, 2.0), (0.03, 1.0)])
def test_slow_second_pair_under_a_heavily_damped_mode(amp: float, phase: float) -> None:
    """ζ = 0.2 at 12.25 rad/s with a slow pair (ζ 0.33, 1.7 rad/s, 3-6 % of the amplitude) under it, as the tip of
    the sampled loop shows the joint regulation's pair: over the few cycles above 1 % the constant baseline reads part
    of the slow pair as the decay (measured 4-10 % off); the cubic baseline follows it."""
    t = np.arange(0, 3.5, 1e-3)
    y = _decay(0.2, 12.25, t, amp=1.0, phase=0.0) + _decay(0.33, 1.7, t, amp=amp, phase=phase)
    biased = decay_damping(t, y, floor=0.01)
    assert abs(biased.zeta_fit / 0.2 - 1) > 0.025
    est = decay_damping(t, y, floor=0.01, baseline=3)
    # the cubic leaves what it cannot follow of the slow pair over ~2 s: measured within 0.04 %; 0.2 % allowed
    assert est.verdict.ok and est.zeta == pytest.approx(0.2, rel=2e-3)
    # on an exact single decay the polynomial's coefficients vanish: the solver's tolerance only
    assert decay_damping(t, _decay(0.2, 12.25, t), floor=0.01, baseline=3).zeta == pytest.approx(0.2, rel=1e-6)
    with pytest.raises(ValueError, match="baseline"):
        decay_damping(t, y, baseline=4)


def test_too_few_peaks_and_bad_data() -> None:
    t = np.arange(0, 1.0, 1e-3)
    est = decay_damping(t, _decay(0.5, 10.0, t))
    assert math.isnan(est.zeta) and "peaks" in est.message
    assert est.to_json()["zeta_fit"] is None
    y = _decay(0.01, 15.0, t)
    y[100] = np.nan
    assert math.isnan(decay_damping(t, y).zeta)


@pytest.mark.parametrize("zeta", [0.35, 0.4, 0.5])
def test_a_decay_too_fast_to_fit_is_bounded_not_missing(zeta: float) -> None:
    """A single exact mode that falls under 5 % of its first peak within k < 4 half-cycles: no damping is
    measured (``no-decay``), but the fall bounds it.  With peaks ``p_j = p_0 r^j``, ``p_k < 0.05 p_0 <=
    p_(k-1)`` gives ``ln 20 / k < -ln r <= ln 20 / (k - 1)``: the reported least damping is below the true
    one, and the true one is below the same formula with k - 1 (exact inequalities for one mode)."""
    t = np.arange(0, 4.0, 1e-4)
    est = decay_damping(t, _decay(zeta, 15.0, t))
    v = est.to_json()
    k = est.n_peaks
    assert math.isnan(est.zeta) and v["status"] == "no-decay" and 0 < k < 4
    bound = v["zeta_at_least"]

    def from_half_cycles(j: int) -> float:
        d = 2.0 * math.log(20.0) / j
        return d / math.hypot(2.0 * math.pi, d)

    assert bound == pytest.approx(from_half_cycles(k), rel=1e-12)
    assert bound < zeta and (k == 1 or zeta <= from_half_cycles(k - 1))
    assert "too fast to fit" in v["reason"] and f"{bound:.2g}" in v["reason"]


def test_half_cycle_peaks_alternate() -> None:
    t = np.arange(0, 5.0, 1e-3)
    tp, yp = half_cycle_peaks(t, _decay(0.01, 2 * math.pi, t, phase=0.0))
    assert np.all(np.sign(yp[1:]) == -np.sign(yp[:-1]))
    np.testing.assert_allclose(np.diff(tp), 0.5, atol=2e-3)  # half the 1 s period


def test_settling_time_of_an_envelope() -> None:
    """For ``e^{−σt}cos`` the 2 % time is within one period of ``ln(50)/σ``."""
    t = np.arange(0, 80.0, 1e-3)
    sigma = 0.0064 * 15.3
    ts = settling_time(t, _decay(0.0064, 15.3, t, phase=0.0), band=0.02)
    assert abs(ts - math.log(50) / sigma) < 2 * math.pi / 15.3
    assert math.isnan(settling_time(t[:1000], _decay(0.0064, 15.3, t[:1000])))
    assert settling_time(t, np.zeros_like(t)) == 0.0


def test_peak_rms_and_drift() -> None:
    assert peak_abs([1.0, -3.0, 2.0]) == 3.0
    assert rms([3.0, -4.0]) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(rms([])) and math.isnan(peak_abs([]))
    t = np.linspace(0, 4.0, 4001)
    v = 0.2
    q = np.arcsin(np.clip(v * t, -1, 1))  # sin q_r grows linearly: the literal Eq. 28 drift
    dq = np.gradient(q, t)
    assert joint_drift_rate(t[:-200], q[:-200], dq[:-200]) == pytest.approx(v, rel=1e-3)


@pytest.mark.parametrize("name", ["unitau", "heavy"])
def test_linear_first_mode_open_loop(name: str) -> None:
    """With ``K = 0`` (servo-held joint) the first mode has the configured ratio and locked frequency."""
    model = make_model(name, 2)
    zeta, omega = linear_first_mode(model, np.zeros(6))
    assert zeta == pytest.approx(model.rig.beam.damping_ratios(2)[0], rel=1e-9)
    assert omega == pytest.approx(model.locked_modes[0][0], rel=1e-9)


def test_linear_first_mode_is_tunes_first_mode() -> None:
    """``simulate``'s linear first mode and ``tune``'s are one rule: an oscillatory joint pair closer to
    omega_1 in modulus than the moved first mode (the old "nearest to omega_1" pick) is not taken."""
    from fsms_design.design import DesignOptions, tune

    model = make_model("unitau", 2)
    opts = DesignOptions(joint_bandwidth_ratio=0.9, joint_damping=0.5, frequency_scale=1.4)
    res = tune(model, "place", 0.1, options=opts)
    zeta, omega = linear_first_mode(model, res.K)
    assert (zeta, omega) == (res.damping_ratios[0], res.frequencies_rad_s[0])  # the same numbers exactly
    w1 = model.locked_modes[0][0]
    joint = np.asarray(res.info["joint_eigenvalues"])
    assert abs(np.hypot(*joint[0]) - w1) < abs(omega - w1)  # the joint pair is the nearest to omega_1
    assert zeta == pytest.approx(0.1, rel=1e-6) and omega == pytest.approx(1.4 * w1, rel=1e-6)
