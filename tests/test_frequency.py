"""Frequency-domain views of a design: the loop at the plant input, the tip response, the damping locus."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from fsms_design.config import load_rig
from fsms_design.design import DesignOptions, tune
from fsms_design.design.analysis import prepare
from fsms_design.frequency import (
    damping_locus,
    loop_bode,
    resonance_peaks,
    static_tip_gain,
    tip_channel,
    tip_response,
    unwrapped_phase_deg,
)
from fsms_design.linearize import linearize
from fsms_design.model import FsmsModel
from fsms_design.plant import truth_plant_modes
from fsms_design.plots import Margins, bode_figure, locus_chart, magnitude_figure


@pytest.fixture(scope="module")
def rig():
    return load_rig("unitau")


@pytest.fixture(scope="module")
def model(rig):
    return FsmsModel(rig, 2)


@pytest.fixture(scope="module")
def dm(model):
    return prepare(model, 0.0, DesignOptions())


def _loop_raw(model: FsmsModel, K: np.ndarray, w: float) -> complex:
    """``K (jωI − A)^-1 B`` in the raw coordinates of the design linearisation (not the energy ones)."""
    lin = linearize(model, 0.0, "design")
    return complex(K @ np.linalg.solve(1j * w * np.eye(lin.A.shape[0]) - lin.A, lin.B[:, 0]))


@pytest.mark.parametrize("method", ["imsc", "lmi"])
def test_bode_margins_are_read_at_the_crossovers(model, dm, method) -> None:
    """|L| = 1 at the gain crossover with PM = 180° + ∠L there; ∠L = −180° at the phase crossover with
    GM = 1/|L|.  The crossovers are python-control's polynomial roots and are on the grid exactly, so the
    relations hold to the roots' accuracy: 1e-6 (they are found to about 1e-10 relative)."""
    K = tune(model, method, 0.05).K
    b = loop_bode(dm, K)
    assert math.isfinite(b.omega_gc)
    i = int(np.flatnonzero(b.omega == b.omega_gc)[0])
    assert abs(b.response[i]) == pytest.approx(1.0, abs=1e-6)
    assert abs(_loop_raw(model, K, b.omega_gc)) == pytest.approx(1.0, abs=1e-6)  # independent of the scaling
    pm = (180.0 + b.phase_deg[i] + 180.0) % 360.0 - 180.0
    assert pm == pytest.approx(b.phase_margin_deg, abs=1e-6)
    assert b.magnitude_db[i] == pytest.approx(0.0, abs=1e-5)
    if math.isfinite(b.gain_margin):  # the LMI loop: its phase crosses −180° near 76 rad/s
        j = int(np.flatnonzero(b.omega == b.omega_pc)[0])
        assert (b.phase_deg[j] + 180.0 + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-6)
        assert 1.0 / abs(b.response[j]) == pytest.approx(b.gain_margin, rel=1e-6)
    # the margins are those the design reports
    d = tune(model, method, 0.05)
    assert b.phase_margin_deg == pytest.approx(d.phase_margin_deg, rel=1e-12)


def test_unwrapped_phase_starts_within_one_turn_below_zero() -> None:
    """A double integrator with lead starts near −180°, a shifted copy by 720° must too (whole turns only)."""
    g = np.exp(1j * np.radians(np.linspace(-170.0, -90.0, 9) + 720.0))
    ph = unwrapped_phase_deg(g)
    assert ph[0] == pytest.approx(-170.0, abs=1e-9)
    assert np.allclose(np.diff(ph), 10.0)


def test_tip_response_at_low_frequency_is_the_static_deflection(model) -> None:
    """At ω = 1e-4 ω_1 the beam is quasi-static: the response equals −φ(L)ᵀ K_ff⁻¹ M_fr per unit joint
    acceleration up to the dynamic amplification 1/(1 − (ω/ω_1)²) − 1 = 1e-8 and a damping phase 2ζω/ω_1 ≈ 1e-6:
    to 1e-6 relative."""
    w1 = float(model.locked_modes[0][0])
    sys = tip_channel(model)
    g = complex(sys(1j * 1e-4 * w1))
    # independently of the model's helpers: the assumed modes' stiffness and coupling column
    static = -float(model.tip @ np.linalg.solve(model.K_ff, 0.5 * model.rig.link.mass * model.rig.link.length
                                                 * model.tip))
    assert static_tip_gain(model) == pytest.approx(static, rel=1e-12)
    assert g.real == pytest.approx(static, rel=1e-6)
    assert abs(g.imag) < 1e-5 * abs(static)
    assert static < 0.0  # the beam lags the accelerating link: the tip deflects backwards


def test_truth_plant_resonances_are_its_locked_modes(rig, model) -> None:
    """One peak of |w_tip / ddq_r| per truth-plant mode, within 1 % of the locked-joint frequencies: the
    antiresonance just below each mode shifts the peak of |G| up by about (ζω)² / (ω_p − ω_z) (0.13 % for
    mode 2, 0.5 % for mode 5 at ζ = 0.0064); the grid resolves 0.2 ζω (0.13 %) around each mode."""
    ts = rig.control.sample_time
    order = truth_plant_modes(rig, 2, ts)
    truth = FsmsModel(rig, order.modes)
    r = tip_response(model, truth, ts)
    assert r.truth_modes == order.modes >= 5
    assert r.nyquist_rad_s == pytest.approx(math.pi / ts)
    peaks = resonance_peaks(r.omega, r.truth)
    assert peaks.size == truth.n
    assert np.allclose(peaks, truth.locked_modes[0], rtol=0.01)
    design_peaks = resonance_peaks(r.omega, r.design)
    assert np.allclose(design_peaks, model.locked_modes[0], rtol=0.01)
    # at low frequency each model is its own quasi-static beam: at the lowest grid point, 0.1 ω_1, mode 1
    # amplifies by 1/(1 − 0.01) (its damping changes that by (2ζ·0.1)²/2 ≈ 1e-6); mode 1 carries nearly all of
    # the static deflection, so applying its factor to the whole errs by 1 % of the higher modes' small share:
    # 1e-3.  The two static deflections differ by the Ritz convergence of 2 against 5 assumed modes (about 1 %
    # here): 3 % bounds it
    for resp, m in ((r.design, model), (r.truth, truth)):
        amp = 1.0 / (1.0 - (r.omega[0] / m.locked_modes[0][0]) ** 2)
        assert abs(resp[0]) == pytest.approx(amp * abs(static_tip_gain(m)), rel=1e-3)
    assert static_tip_gain(truth) == pytest.approx(static_tip_gain(model), rel=0.03)


def test_damping_locus_poles_are_the_eigenvalues_of_the_gains(model, dm) -> None:
    """Each target's joint pair and flexible poles are eig(A − BK) of the raw design linearisation (the
    eigenvalues of a well-separated 6x6 system: 1e-9 relative)."""
    gains = {z: tune(model, "place", z).K for z in (0.02, 0.1)}
    loc = damping_locus(dm, gains)
    lin = linearize(model, 0.0, "design")
    for i, z in enumerate(loc.targets):
        eig = np.linalg.eigvals(lin.A - lin.B @ gains[z][None, :])
        mine = np.concatenate([loc.joint[i], loc.flexible[i], loc.flexible[i].conj()])
        for p in mine:
            assert np.min(np.abs(eig - p)) < 1e-9 * abs(p)
        zeta = -loc.flexible[i].real / np.abs(loc.flexible[i])
        assert zeta[0] == pytest.approx(z, rel=1e-6)  # pole placement puts mode 1 on its target


def test_frequency_figures_draw_the_margins_from_the_data(model, dm) -> None:
    """The gain-margin bar spans 20 log10 GM dB up to 0 dB, the phase-margin bar PM degrees up from −180°."""
    b = loop_bode(dm, tune(model, "lmi", 0.05).K)
    m = Margins(b.gain_margin, b.phase_margin_deg, b.omega_pc, b.omega_gc)
    fig = bode_figure({"lmi": (b.omega, b.magnitude_db, b.phase_deg)}, margins={"lmi": m})
    FigureCanvasAgg(fig).draw()
    mag_ax, ph_ax = fig.axes[:2]
    bars = [ln.get_ydata() for ln in mag_ax.get_lines() if ln.get_linewidth() == 2.2
            and np.allclose(ln.get_xdata(), b.omega_pc)]
    assert np.ptp(bars[0]) == pytest.approx(20.0 * np.log10(b.gain_margin), rel=1e-3)  # nearest grid point
    bars = [ln.get_ydata() for ln in ph_ax.get_lines() if ln.get_linewidth() == 2.2
            and np.allclose(ln.get_xdata(), b.omega_gc)]
    assert np.ptp(bars[0]) == pytest.approx(b.phase_margin_deg, abs=1e-9)
    assert fig.legends[0].get_texts()[0].get_text() == f"lmi: {m.text()}"
    fig2 = magnitude_figure({"a": (b.omega, np.abs(b.response))}, ylabel="|L| [1]", verticals={"x": 1.0})
    fig3 = locus_chart({"place": np.array([[-1 + 10j], [-2 + 10j]])}, parameter=[0.1, 0.2], branches=["mode 1"])
    for f in (fig2, fig3):
        FigureCanvasAgg(f).draw()
