"""z-plane maps of sampled loops, zoomed insets and the paper-reproduction time responses: physics checks."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg as sla
from matplotlib.figure import Figure

from fsms_design.config import load_rig
from fsms_design.controller import LinearLaw
from fsms_design.design import tune
from fsms_design.linearize import linearize
from fsms_design.model import FsmsModel
from fsms_design.plots import (
    Panel,
    Trace,
    emptiest_corner,
    oscillation_window,
    time_response_figure,
    z_damping,
    z_damping_spiral,
    z_frequency_curve,
    z_plane_map,
)
from fsms_design.prediction import predict, predict_loop, z_plane_points
from fsms_design.sim import SimulationSpec


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between the multisets ``a`` and ``b`` paired greedily (nearest unused)."""
    assert a.size == b.size
    free = list(range(b.size))
    worst = 0.0
    for z in a:
        j = min(free, key=lambda i: abs(b[i] - z))
        free.remove(j)
        worst = max(worst, abs(b[j] - z))
    return worst


@pytest.fixture(scope="module")
def model() -> FsmsModel:
    return FsmsModel(load_rig("unitau"), 1)


@pytest.mark.parametrize("continuous", [True, False])
def test_z_points_are_the_exact_discretisation_of_the_ideal_loop(model: FsmsModel, continuous: bool) -> None:
    """The ideal loop on a 2-mode plant, law evaluated continuously or its demand held over Ts.

    Continuous: the z points are ``exp(s Ts)`` of the eigenvalues ``s`` of ``A − B K Π`` computed here.
    Held: they are the eigenvalues of ``Φ − Γ K Π`` with ``(Φ, Γ)`` from one scipy matrix exponential of
    ``[[A, B], [0, 0]] Ts`` computed here.  Either way each beam mode's point is ``exp(λ Ts)`` of the
    continuous pole ``λ = ω(−ζ + j sqrt(1−ζ²))`` the prediction reports.

    Tolerance 1e-9: the discretisations agree to ~1e-15 per entry; the eigenvalues of the 6-state loop
    amplify that by the condition number of its eigenvectors (below 1e4 here), and ``exp(λ Ts)`` of the
    reported ``(ω, ζ)`` round-trips ``ln z`` to ~1e-15.
    """
    ts, plant_modes = 0.01, 2
    k = np.asarray(tune(model, "lqr", 0.05).K, float)
    spec = SimulationSpec(model, LinearLaw(k, np.zeros(2 * model.n + 2)), plant_modes=plant_modes, ideal=True,
                          sample_time=ts, duration=ts, continuous=continuous)
    pred = predict(spec)
    assert pred.info["loop"] == ("ideal, continuous" if continuous else "ideal, demand held over Ts")
    lin = linearize(spec.plant_model, 0.0, "design")
    kp = (k @ spec.ideal_sensing)[None, :]
    if continuous:
        expected = np.exp(np.linalg.eigvals(lin.A - lin.B @ kp) * ts)
    else:
        nx = lin.A.shape[0]
        aug = np.zeros((nx + 1, nx + 1))
        aug[:nx, :nx], aug[:nx, nx:] = lin.A, lin.B
        e = sla.expm(aug * ts)
        expected = np.linalg.eigvals(e[:nx, :nx] - e[:nx, nx:] @ kp)
    pts = z_plane_points(pred)
    assert _match(np.concatenate(list(pts.values())), expected) < 1e-9
    assert pts["design"].size == 2 * model.n and pts["unmodelled"].size == 2 * (plant_modes - model.n)
    for mode in pred.modes:
        w, z = mode.frequency_rad_s, mode.damping_ratio
        lam = w * complex(-z, np.sqrt(1.0 - z**2))
        where = pts["design"] if mode.designed else pts["unmodelled"]
        assert np.min(np.abs(where - np.exp(lam * ts))) < 1e-9


def test_z_points_are_the_whole_spectrum_of_the_realistic_loop(model: FsmsModel) -> None:
    """Design, unmodelled and other points together are every eigenvalue of the one-period map (each once).

    Tolerance 1e-12: the same ``eigvals`` of the same matrix, only regrouped (any difference is the
    ordering of a LAPACK call repeated on identical input, i.e. none; 1e-12 leaves rounding room).
    """
    pred = predict_loop(model, tune(model, "imsc", 0.05).K, sample_time=0.032)
    pts = z_plane_points(pred)
    assert _match(np.concatenate(list(pts.values())), np.linalg.eigvals(pred.matrix.A)) < 1e-12
    assert pts["design"].size == 2 and pts["unmodelled"].size == 2 * (pred.plant_modes - 1)
    assert np.max(np.abs(np.concatenate(list(pts.values())))) == pytest.approx(pred.spectral_radius, rel=1e-12)


@pytest.mark.parametrize("zeta", [0.0, 0.01, 0.05, 0.2, 0.5, 0.8, 0.95])
def test_z_grid_spirals_have_their_damping(zeta: float) -> None:
    """Every point of the ζ spiral gives back ζ = −ln|z| / sqrt(ln²|z| + ∠z²), and ω_n T_s = |ln z| grows
    along it up to the negative real axis (∠z = π); every point of a constant-ω_n T_s curve has |ln z| = ω_n T_s.

    Tolerance 1e-12: ``exp`` then ``log`` of a complex number of modulus 1 or less round-trips to a few
    ulps (~1e-16) per component; the ratio loses at most ~1e-13 relative near z = 1 where |ln z| ~ 1e-3.
    """
    z = z_damping_spiral(zeta)[1:]  # z = 1 (ω_n T_s = 0) has no damping ratio
    assert np.max(np.abs(z_damping(z) - zeta)) < 1e-12
    assert np.all(np.diff(np.abs(np.log(z))) > 0)
    assert np.angle(z[-1]) == pytest.approx(np.pi, abs=1e-12)
    for wt in (0.05, 0.5, 2.0):
        assert np.max(np.abs(np.abs(np.log(z_frequency_curve(wt))) - wt)) < 1e-12


def test_z_plane_map_draws_every_point_and_zooms_on_z_one(model: FsmsModel) -> None:
    """The map holds every eigenvalue of the loop at 1 ms once; the zoom holds z = 1 and the design's mode."""
    pred = predict_loop(model, tune(model, "imsc", 0.05).K, sample_time=0.001)
    pts = z_plane_points(pred)
    fig = z_plane_map({"design": pts["design"], "unmodelled": pts["unmodelled"], "other": pts["other"]},
                      focus=pts["design"])
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    full, zoom = fig.axes
    drawn = np.concatenate([c.get_offsets()[:, 0] + 1j * c.get_offsets()[:, 1] for c in full.collections
                            if c.get_offsets().size])
    assert _match(drawn, np.concatenate(list(pts.values()))) == 0.0
    (x0, x1), (y0, y1) = zoom.get_xlim(), zoom.get_ylim()
    top = pts["design"][np.argmax(pts["design"].imag)]
    assert x0 < 1.0 < x1 and y0 < 0.0 < y1
    assert x0 < top.real < x1 and y0 < top.imag < y1
    assert y1 < 0.05  # near z = 1: the first mode at ~15 rad/s turns 0.015 rad per 1 ms sample


def _decay(t: np.ndarray, omega: float, zeta: float) -> np.ndarray:
    return np.exp(-zeta * omega * t) * np.cos(omega * np.sqrt(1 - zeta**2) * t)


def test_inset_covers_the_first_periods_of_mode_one_in_an_empty_corner() -> None:
    """A 40 s decay of a 15 rad/s mode: the inset's x range is exactly the first 5 damped periods of it, and
    no drawn point of the panel falls in the corner region the inset and its labels take.

    Tolerance 1e-12 on the window: ``2π k / (ω sqrt(1 − ζ²))`` evaluated twice the same way.
    """
    omega, zeta, k = 15.3, np.log(50) / (40.0 * 15.3), 5
    t = np.linspace(0.0, 45.0, 9001)
    y = 20.0 * _decay(t, omega, zeta)
    window = oscillation_window(omega, zeta, k)
    assert window[1] == pytest.approx(k * 2 * np.pi / (omega * np.sqrt(1 - zeta**2)), rel=1e-12)
    fig = time_response_figure([Panel("tip", "mm", [Trace("decay", t, y)], inset=window, inset_label="zoom")])
    ax = fig.axes[0]
    (inset,) = ax.child_axes
    assert inset.get_xlim() == pytest.approx(window, rel=1e-12)
    place = emptiest_corner(ax)  # the same placement rule on the finished panel (its limits now final)
    (x_lo, x_hi), (y_lo, y_hi) = ax.get_xlim(), ax.get_ylim()
    fx, fy = (t - x_lo) / (x_hi - x_lo), (y - y_lo) / (y_hi - y_lo)
    r = place.region
    assert not np.any((fx >= r[0]) & (fx <= r[2]) & (fy >= r[1]) & (fy <= r[3]))
    assert place.corner == (True, True)  # the decayed right half, upper corner first


def test_emptiest_corner_avoids_the_data() -> None:
    """A signal that grows (the mirror of a decay) leaves the left corners empty: the inset goes there."""
    t = np.linspace(0.0, 10.0, 2001)
    y = _decay(10.0 - t, 10.0, 0.05)
    fig = Figure()
    ax = fig.subplots()
    ax.plot(t, y)
    place = emptiest_corner(ax)
    assert place.corner[1] is False and place.cells == 0


# --------------------------------------------------------------------------- paper-reproduction time responses
def _line(ax: Any, label: str) -> np.ndarray:
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return np.asarray(ln.get_ydata(), float)


def test_paper_reproduction_plots_the_runs_current_and_voltage() -> None:
    """The closed-loop figure's current panel is the run's armature-current channel and its motor-voltage panel
    the amplifier's voltage channel, sample for sample (the same numbers copied: tolerance 0), beside the
    zero-phase low-passed voltage; an independent run of the same spec and seed gives the same channels."""
    from fsms_design.sim import simulate
    from fsms_design.studies.kinds import paper_reproduction as pr
    from fsms_design.studies.kinds._common import decimate

    params = {"rig": load_rig("unitau"), "n": 1, "zeta": 0.02, "closed": True, "doublet_rad": 0.05,
              "doublet_width_s": 0.2, "estimator": "kalman", "duration_s": 3.0}
    v = pr.loop_case(params, np.random.default_rng(7))
    spec, _ = pr.loop_spec(params, int(np.random.default_rng(7).integers(2**31)))
    res = simulate(spec)
    sl = decimate(res.t)
    p = {"target_zeta": 0.02, "doublet_rad": 0.05, "doublet_width_s": 0.2}
    fo = pr._loop_figure(p, "unitau", None, v)
    axes = {ax.get_ylabel(): ax for ax in fo.figure.axes}
    name = "0.02 law"
    np.testing.assert_array_equal(_line(axes["armature current i_a [A]"], name), res.column("current")[sl])
    np.testing.assert_array_equal(_line(axes["motor voltage V [V]"], name), res.column("voltage")[sl])
    filtered = _line(axes["motor voltage V [V]"], f"{name}: voltage low-passed (zero phase)")
    np.testing.assert_array_equal(filtered, v["traces"]["voltage_filtered"])
    # the filter takes off the dither, never adds: its RMS is at most the raw voltage's
    assert np.sqrt(np.mean(filtered**2)) <= np.sqrt(np.mean(res.column("voltage")[sl] ** 2))


def test_zero_phase_lowpass_gain_and_phase() -> None:
    """A sine at ω_c/5 passes with |H|² = 1/(1 + 5⁻⁴) and no lag; one at 20 ω_c is taken down to 1/(1 + 20⁴).

    Compared with the unshifted sine, so a lag would show.  Tolerance 1e-3 of the amplitude away from the
    record's ends (a second-order filter's transient decays within a few 1/ω_c; the middle half of a 200/ω_c
    record is well past it); the bilinear transform's frequency warping at ω_c T_s = 0.05 moves the gain by
    ~1e-4, below it.
    """
    from fsms_design.studies.kinds._common import zero_phase_lowpass

    ts, wc = 0.001, 50.0
    t = np.arange(0.0, 200.0 / wc, ts)
    mid = slice(t.size // 4, 3 * t.size // 4)
    for ratio in (0.2, 20.0):
        w = ratio * wc
        y, corner = zero_phase_lowpass(np.sin(w * t), ts, wc)
        assert corner == wc
        gain = 1.0 / (1.0 + ratio**4)  # Butterworth of order 2, forward and backward: |H|²
        assert np.max(np.abs(y[mid] - gain * np.sin(w * t[mid]))) < 1e-3
    _, capped = zero_phase_lowpass(np.zeros(100), 0.032, 500.0)
    assert capped == pytest.approx(0.8 * np.pi / 0.032, rel=1e-12)
