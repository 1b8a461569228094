"""Modal analysis against the exact cantilever with a tip mass (docs/model.rst item 6).

Locked joint: the beam carries m_r + m_m.  Free joint: eliminating ddq_r from the
zero-torque joint row leaves the reduced tip mass m_m + m_r − (m_r L_r cos q_r0 / 2)^2 / M_rr,
i.e. m_m + m_r J_r / (J_r + m_r L_r^2 / 4) at q_r0 = 0.  Both are exact for the paper's
model (no tip slope), so the assumed modes must converge to them from above.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from fsms_design.config import MAX_MODES, Rig
from fsms_design.errors import InputError
from fsms_design.linearize import linearize
from fsms_design.modal import beam_modes, joint_controllability, modal_analysis, shape_sign_fixed
from fsms_design.model import FsmsModel
from fsms_design.modes import (
    cantilever_tip_mass_eigenvalues,
    cantilever_tip_mass_frequencies,
    cantilever_tip_mass_shape,
)
from tests.conftest import closed_form_mass, closed_form_stiffness, joint_inertia, make_model

#: The issue's accuracy targets at n = 8 for the first two modes (relative, vs exact).
TARGET_N, TARGET_1, TARGET_2 = 8, 1e-3, 5e-3


def reduced_tip_mass(rig: Rig, q_r0: float) -> float:
    """Tip mass seen by the beam with the joint free at q_r0 (from the raw rig values)."""
    m_r, l_r, m_m, j_r = rig.link.mass, rig.link.length, rig.link.hub_mass, joint_inertia(rig)
    return m_m + m_r - (0.5 * m_r * l_r * np.cos(q_r0)) ** 2 / (0.25 * m_r * l_r**2 + j_r)


def _convergence(name: str, joint: str, q_r0: float, variant: str) -> np.ndarray:
    """Undamped frequencies [n-1, k] for n = 1..12 (NaN where k >= n)."""
    table = np.full((MAX_MODES, MAX_MODES), np.nan)
    for n in range(1, MAX_MODES + 1):
        table[n - 1, :n] = modal_analysis(make_model(name, n, variant), joint, q_r0).undamped_rad_s
    return table


def _check_rayleigh_ritz(table: np.ndarray, exact: np.ndarray) -> None:
    """Frequencies decrease with n towards the exact ones and never go below them."""
    for k in range(MAX_MODES):
        col = table[k:, k]
        # Nested bases: a larger n can only lower each frequency (Rayleigh–Ritz); allow
        # eigensolver round-off of ~1e-12 relative where consecutive values barely move.
        assert np.all(np.diff(col) <= 1e-12 * col[:-1]), f"mode {k + 1} not monotone: {col}"
    for k in range(3):
        # and they stay above the exact values (again up to eigensolver round-off)
        assert np.all(table[k:, k] >= exact[k] * (1 - 1e-12))
    err = table[TARGET_N - 1, :2] / exact[:2] - 1
    assert err[0] < TARGET_1 and err[1] < TARGET_2, err


def test_locked_converges_to_exact_cantilever(rig_name: str) -> None:
    """Joint locked: Rayleigh–Ritz convergence from above to the tip mass m_r + m_m."""
    rig = make_model(rig_name, 1).rig
    exact = cantilever_tip_mass_frequencies(rig.beam, rig.link.mass + rig.link.hub_mass, 3)
    table = _convergence(rig_name, "locked", 0.3, "as-configured")
    _check_rayleigh_ritz(table, exact)
    res = modal_analysis(make_model(rig_name, TARGET_N), "locked", 0.3)
    np.testing.assert_allclose(res.exact_rad_s, cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, TARGET_N),
                               rtol=1e-14)
    assert res.tip_mass_kg == pytest.approx(rig.link.mass + rig.link.hub_mass, rel=1e-15)
    # Modal damping: |λ| equals the undamped ω for every mode (to eigenvalue round-off). The eigenvalue
    # condition of the mass-coupled first-order matrix grows with ω_8/ω_1 ≈ 700: measured 1.0e-10 relative at
    # mode 8 with one LAPACK build (AMD EPYC), 2e-11 with another; 1e-9 leaves a margin of 10.
    np.testing.assert_allclose(res.frequencies_rad_s, res.undamped_rad_s, rtol=1e-9)


@pytest.mark.parametrize("q_r0", [0.0, 1.0, 2.4])
def test_free_joint_converges_to_reduced_tip_mass(rig_name: str, q_r0: float) -> None:
    """Joint free, no friction: the beam sees the reduced tip mass (cos^2 q_r0 law).

    ``viscous_friction = 0`` because a joint damper transmits torque: with B_r > 0 the joint
    is no longer torque-free and the first-order eigenvalues are not those of the reduced
    beam.  The undamped ω (from K and M alone) do not depend on it; the eigenvalues of A do.
    """
    rig = make_model(rig_name, 1, "undamped").rig
    m_eff = reduced_tip_mass(rig, q_r0)
    exact = cantilever_tip_mass_frequencies(rig.beam, m_eff, 3)
    table = _convergence(rig_name, "free", q_r0, "undamped")
    _check_rayleigh_ritz(table, exact)
    res = modal_analysis(make_model(rig_name, TARGET_N, "undamped"), "free", q_r0)
    assert res.tip_mass_kg == pytest.approx(m_eff, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(res.exact_rad_s[:3], exact, rtol=1e-14)
    # the first-order route (eigenvalues of the free A, undamped) gives the same frequencies
    np.testing.assert_allclose(res.frequencies_rad_s, res.undamped_rad_s, rtol=1e-9)
    np.testing.assert_allclose(res.damping_ratios, 0.0, atol=1e-9)
    # the two joint eigenvalues are the rigid-body double zero
    np.testing.assert_allclose(res.rigid_eigenvalues, 0.0, atol=1e-9)


def test_free_joint_at_zero_has_the_issue_tip_mass(rig: Rig) -> None:
    """At q_r0 = 0: m_m + m_r J_r / (J_r + m_r L_r^2/4); at π/2 the free beam equals the locked one."""
    model = FsmsModel(rig, 4)
    j_r = joint_inertia(rig)
    expected = rig.link.hub_mass + rig.link.mass * j_r / (j_r + rig.link.mass * rig.link.length**2 / 4)
    assert modal_analysis(model, "free", 0.0).tip_mass_kg == pytest.approx(expected, rel=1e-12, abs=1e-15)
    free = modal_analysis(model, "free", np.pi / 2)
    locked = modal_analysis(model, "locked", np.pi / 2)
    np.testing.assert_allclose(free.undamped_rad_s, locked.undamped_rad_s, rtol=1e-12)
    # and the free beam at 0 is stiffer-looking (lighter tip) than the locked one
    assert np.all(modal_analysis(model, "free", 0.0).undamped_rad_s > locked.undamped_rad_s)


def test_point_link_free_joint_is_a_bare_cantilever() -> None:
    """J_r = 0 and m_m = 0: the free joint at 0 leaves no tip mass: λ = 1.8751, 4.6941."""
    model = make_model("point_link", 12, "undamped")
    res = modal_analysis(model, "free", 0.0)
    assert res.tip_mass_kg == pytest.approx(0.0, abs=1e-14)
    b = model.rig.beam
    bare = np.array([1.875104069, 4.694091133]) ** 2 * np.sqrt(b.EI / (b.mass_per_length * b.length**4))
    # 12 assumed modes: measured errors 1.3e-5 and 1.6e-4 (from above)
    assert np.all(res.undamped_rad_s[:2] / bare - 1 < [5e-5, 5e-4])
    assert np.all(res.undamped_rad_s[:2] >= bare)


def test_friction_moves_the_rigid_pole(rig: Rig) -> None:
    """With B_r > 0 one joint pole leaves the origin for s ≈ −B_r/M_rr · (1 + c).

    Eliminating the beam from det(M s^2 + B s + K) = 0 gives, to first order in the
    beam's compliance, c = (B_r/M_rr)^2 · M_rf K_ff^-1 M_fr / M_rr; the neglected terms
    are O(c^2) and O(c ζ s/ω_1) from the beam damping.
    """
    if rig.link.viscous_friction == 0:
        rig = rig.with_values(link={"viscous_friction": 0.02})
    n = 3
    model = FsmsModel(rig, n)
    poles = np.sort(modal_analysis(model, "free", 0.0).rigid_eigenvalues)
    assert poles[1] == pytest.approx(0.0, abs=1e-9)
    m, k = closed_form_mass(rig, n, 0.0), closed_form_stiffness(rig, n)
    s0 = -rig.link.viscous_friction / m[0, 0]
    c = s0**2 * (m[0, 1:] @ np.linalg.solve(k, m[1:, 0])) / m[0, 0]
    zeta_w = 2 * max(rig.beam.damping_ratios(n)) * abs(s0) / model.locked_modes[0][0]
    assert poles[0] == pytest.approx(s0 * (1 + c), rel=3 * c * (c + zeta_w) + 1e-12)
    assert abs(poles[0] - s0) > 0.3 * c * abs(s0)  # the correction is really there


# --------------------------------------------------------------------------- damping
@pytest.mark.parametrize("n", [1, 3, 4])
def test_modal_analysis_reports_configured_damping(rig: Rig, n: int) -> None:
    """The locked modal analysis returns the configured ratios (per-mode lists in order)."""
    res = modal_analysis(FsmsModel(rig, n), "locked", 0.0)
    # exact up to eigenvalue round-off (measured <= 1e-13 for n <= 4)
    np.testing.assert_allclose(res.damping_ratios, rig.beam.damping_ratios(n), rtol=0, atol=1e-12)
    assert np.all(np.diff(res.frequencies_rad_s) > 0)


# --------------------------------------------------------------------------- mode shapes
@pytest.mark.parametrize(("joint", "q_r0"), [("locked", 0.0), ("free", 0.0), ("free", 1.2)])
def test_mode_shapes_match_exact(rig_name: str, joint: str, q_r0: float) -> None:
    """Unit-peak, tip-positive shapes that agree with the exact ones for n = 12."""
    model = make_model(rig_name, MAX_MODES, "frictionless")
    res = modal_analysis(model, joint, q_r0)
    shapes = res.mode_shapes
    assert shapes.shape == (101, MAX_MODES)
    np.testing.assert_allclose(np.abs(shapes).max(axis=0), 1.0, rtol=1e-14)
    assert np.all(shapes[-1] > 0)
    np.testing.assert_allclose(shapes[0], 0.0, atol=1e-12)  # clamped root
    b = model.rig.beam
    np.testing.assert_allclose(res.x_m, np.linspace(0, b.length, 101), rtol=1e-15)
    mu = res.tip_mass_kg / (b.mass_per_length * b.length)
    lam = cantilever_tip_mass_eigenvalues(3, mu)
    # n = 12 shape errors (max over the stations) measured <= 6e-5, 9e-4, 6e-3 on all rigs
    for k, tol in enumerate((2e-4, 2e-3, 1.5e-2)):
        w = cantilever_tip_mass_shape(lam[k], mu, res.x_m / b.length)
        w = w / np.abs(w).max() * np.sign(w[-1])
        assert np.abs(w - shapes[:, k]).max() < tol
        # and mode k has k−1 interior nodes, like the exact one
        assert np.sum(np.diff(np.sign(shapes[1:, k])) != 0) == k


def test_shape_sign_fixing() -> None:
    shapes = np.array([[0.0, 0.0, 0.0], [2.0, -1.0, 3.0], [-4.0, 0.5, 1e-9]])
    out = shape_sign_fixed(shapes)
    np.testing.assert_allclose(out[:, 0], [0.0, -0.5, 1.0])  # tip made positive
    np.testing.assert_allclose(out[:, 1], [0.0, -1.0, 0.5])
    np.testing.assert_allclose(out[:, 2], [0.0, 1.0, 1e-9 / 3])  # node at the tip: peak made positive


# --------------------------------------------------------------------------- controllability
@pytest.mark.parametrize("q_r0", [0.0, 0.9, 2.0])
def test_coupling_factors_equal_schur_complement(rig: Rig, q_r0: float) -> None:
    """Σ κ_k = M_rf M_ff^-1 M_fr / M_rr = 1 − Schur/M_rr < 1, with Schur = M_rr − M_rf M_ff^-1 M_fr."""
    n = 5
    model = FsmsModel(rig, n)
    gain, kappa = joint_controllability(model, q_r0)
    m = closed_form_mass(rig, n, q_r0)
    schur = m[0, 0] - m[0, 1:] @ np.linalg.solve(m[1:, 1:], m[1:, 0])
    # Φ Φ^T = M_ff^-1 only to ~eps cond(M_ff) (~1e6 at n = 5): 1e-9 is the round-off level
    assert kappa.sum() == pytest.approx(1 - schur / m[0, 0], rel=1e-9)
    assert 0 < kappa.sum() < 1 and np.all(kappa >= 0)
    np.testing.assert_allclose(kappa, gain**2 / m[0, 0], rtol=1e-14)
    res = modal_analysis(model, "locked", q_r0)
    np.testing.assert_array_equal(res.coupling_factor, kappa)
    np.testing.assert_array_equal(res.modal_input_gain, gain)
    # in modal coordinates the design input column is −b_k (up to each mode's sign)
    _, phi = model.locked_modes
    np.testing.assert_allclose(gain, np.abs(phi.T @ m[1:, 0]), rtol=1e-12, atol=1e-14 * gain.max())


def test_no_coupling_at_right_angle(rig: Rig) -> None:
    """At q_r0 = π/2 the joint reaches no mode (κ = 0 up to cos(π/2) = 6e-17)."""
    gain0, _ = joint_controllability(FsmsModel(rig, 3), 0.0)
    gain, kappa = joint_controllability(FsmsModel(rig, 3), np.pi / 2)
    assert gain.max() <= 1e-15 * gain0.max()
    assert kappa.max() <= 1e-30


# --------------------------------------------------------------------------- plumbing
def _synthetic_loop(model: FsmsModel, joint: list[complex], modes: list[tuple[int, complex]],
                    extra: list[tuple[complex, float]] = ()) -> np.ndarray:
    """A real closed-loop matrix with chosen eigenvalues and eigenvectors ``[q_r, q_f, dq_r, dq_f, e]``.

    ``joint``: eigenvalues of joint-only vectors (``q_r = 1``, ``dq_r = λ``); ``modes``: (locked mode k,
    λ) with ``q_f = φ_k`` plus a small joint part; ``extra``: (λ, size) of a further state whose vector
    is ``size`` times mode 1's beam motion and 1 in its own states.  Complex λ bring their conjugates.
    """
    n = model.n
    _, phi = model.locked_modes
    m = len([lam for lam, _ in extra for _ in range(2 if lam.imag else 1)])
    size = 2 * n + 2 + m
    cols, lams = [], []

    def add(v: np.ndarray, lam: complex) -> None:
        for c, la in ((v, lam), (v.conj(), np.conj(lam)))[: 2 if lam.imag else 1]:
            cols.append(c)
            lams.append(la)

    for lam in joint:
        v = np.zeros(size, complex)
        v[0], v[n + 1] = 1.0, lam
        add(v, lam)
    for k, lam in modes:
        v = np.zeros(size, complex)
        v[0], v[1 : n + 1] = 0.05, phi[:, k]
        v[n + 1], v[n + 2 : 2 * n + 2] = 0.05 * lam, lam * phi[:, k]
        add(v, lam)
    j = 2 * n + 2
    for lam, scale in extra:
        v = np.zeros(size, complex)
        v[1 : n + 1], v[n + 2 : 2 * n + 2] = scale * phi[:, 0], scale * lam * phi[:, 0]
        v[j] = 1.0
        if lam.imag:
            v[j + 1] = 1j
        add(v, lam)
        j += 2 if lam.imag else 1
    vecs = np.array(cols).T
    a = vecs @ np.diag(lams) @ np.linalg.inv(vecs)
    assert np.max(np.abs(a.imag)) < 1e-9 * np.max(np.abs(a))
    return a.real


def test_beam_modes_split() -> None:
    """The beam's eigenvalues by participation, the joint's the rest (the old ``flexible_pairs`` case)."""
    model = make_model("unitau", 2)
    a = _synthetic_loop(model, [0.0, -0.5], [(0, -1 + 10j), (1, -2 + 30j)])
    res = beam_modes(model, *np.linalg.eig(a))
    # eigenvalues of a matrix built from condition-~1e2 eigenvectors: round-off ~1e-13 relative
    np.testing.assert_allclose(res.eigenvalues, [-1 + 10j, -2 + 30j], rtol=1e-10)
    np.testing.assert_allclose(np.sort_complex(res.other), [-0.5, 0.0], atol=1e-10)
    np.testing.assert_allclose(res.damping_ratios, [1 / np.hypot(1, 10), 2 / np.hypot(2, 30)], rtol=1e-10)
    with pytest.raises(InputError, match="eigenvalues"):
        beam_modes(model, np.array([-1.0, -2.0, -1 + 1j]), np.eye(6)[:, :3])


def test_beam_modes_by_participation_not_frequency() -> None:
    """An oscillatory joint pair between the beam modes, an overdamped beam mode and a further state whose
    eigenvector's mechanical part is pure beam: each lands where its eigenvector says."""
    model = make_model("unitau", 3)
    joint = [-3 + 20j]  # between the two oscillatory beam modes: "smallest modulus" would take it
    over = [(0, -4.0), (0, -25.0)]  # mode 1 overdamped: two real eigenvalues, beam vectors
    a = _synthetic_loop(model, joint, [*over, (1, -1 + 10j), (2, -2 + 30j)], extra=[(-40 + 12j, 1e-3)])
    eigs, vecs = np.linalg.eig(a)
    res = beam_modes(model, eigs, vecs)
    np.testing.assert_allclose(res.frequencies_rad_s, [10.0, np.hypot(1, 10), np.hypot(2, 30)], rtol=1e-10)
    assert res.overdamped == (0,)
    assert res.damping_ratios[0] == pytest.approx(29.0 / 20.0, rel=1e-10)  # -(l1 + l2) / (2 sqrt(l1 l2))
    assert res.locked_mode == (0, 1, 2) and len(res.indices[0]) == 2
    np.testing.assert_allclose(sorted(eigs[list(res.indices[0])].real), [-25.0, -4.0], rtol=1e-10)
    assert eigs[res.indices[2][0]] == pytest.approx(-2 + 30j, rel=1e-10)
    np.testing.assert_allclose(np.sort_complex(res.other), np.sort_complex([-3 - 20j, -3 + 20j, -40 - 12j,
                                                                           -40 + 12j]), rtol=1e-10)
    # the further state's eigenvector moves nothing but the beam, yet the beam does not participate in it
    # (its left eigenvector lives on the further states); in any units of those states
    units = np.diag(np.r_[np.ones(a.shape[0] - 2), 1e6, 1e-3])
    scaled = beam_modes(model, *np.linalg.eig(units @ a @ np.linalg.inv(units)))
    np.testing.assert_allclose(scaled.eigenvalues, res.eigenvalues, rtol=1e-9)
    np.testing.assert_allclose(scaled.participation, res.participation, rtol=1e-6)


@pytest.mark.parametrize("ts", [0.01, 0.15])
def test_beam_modes_of_a_sampled_loop(ts: float) -> None:
    """``ln z / T_s`` of the transition matrix gives the continuous loop's modes back, also a mode above
    the Nyquist rate (30 rad/s against pi/0.15 = 21 rad/s), on the branch of its eigenvector's rate."""
    model = make_model("stiff", 2)
    a = _synthetic_loop(model, [-2 + 1j], [(0, -1 + 10j), (1, -2 + 30j)])
    cont = beam_modes(model, *np.linalg.eig(a))
    z, v = np.linalg.eig(sla.expm(a * ts))
    samp = beam_modes(model, z, v, sample_time=ts)
    # expm and log to ~1e-14; relative 1e-9 covers the eigenvector conditioning
    np.testing.assert_allclose(samp.eigenvalues, cont.eigenvalues, rtol=1e-9)
    np.testing.assert_allclose(samp.other, cont.other, rtol=1e-9)


def test_beam_mode_at_the_nyquist_rate() -> None:
    """A mode at exactly pi/T_s samples to two real z < 0: one oscillatory mode at the Nyquist rate."""
    model = make_model("stiff", 2)
    ts = 0.1
    a = _synthetic_loop(model, [-2 + 1j], [(0, -1 + 1j * np.pi / ts), (1, -2 + 60j)])
    z, v = np.linalg.eig(sla.expm(a * ts))
    assert np.sum(np.abs(z.imag) < 1e-9) == 2 and np.all(z[np.abs(z.imag) < 1e-9].real < 0)
    res = beam_modes(model, z, v, sample_time=ts)
    # a double eigenvalue of expm: its two real eigenvectors span the mode's plane to round-off
    np.testing.assert_allclose(res.eigenvalues[0], -1 + 1j * np.pi / ts, rtol=1e-7)
    assert res.overdamped == ()


def test_sampled_open_loop_above_nyquist() -> None:
    """The servo-held design model sampled at the paper's 32 ms: modes 2 and 3 of the paper's rig lie far
    above the Nyquist rate (98 rad/s), yet each is reported at its locked frequency and configured ratio."""
    model = make_model("paper-table1", 3)
    lin = linearize(model, 0.0, "design")
    ts = 0.032
    omega = model.locked_modes[0]
    assert omega[1] > np.pi / ts
    z, v = np.linalg.eig(sla.expm(np.asarray(lin.A) * ts))
    res = beam_modes(model, z, v, sample_time=ts)
    zeta = model.rig.beam.damping_ratios(3)
    # |lambda| of the locked damped mode is omega_k; expm and log leave ~1e-12 relative (measured)
    np.testing.assert_allclose(res.frequencies_rad_s, omega, rtol=1e-9)
    np.testing.assert_allclose(res.damping_ratios, zeta, rtol=1e-9)


def test_result_is_immutable_and_serialisable() -> None:
    res = modal_analysis(make_model("stiff", 3), "free", 0.5)
    with pytest.raises(ValueError):
        res.frequencies_rad_s[0] = 1.0
    js = res.to_json()
    assert js["joint"] == "free" and js["modes"] == 3 and len(js["rigid_eigenvalues"]) == 2
    np.testing.assert_allclose(js["frequencies_hz"], np.asarray(js["frequencies_rad_s"]) / (2 * np.pi))
    np.testing.assert_allclose(js["exact_error_rel"], res.undamped_rad_s / res.exact_rad_s - 1)
    with pytest.raises(InputError):
        modal_analysis(make_model("stiff", 3), "design")  # type: ignore[arg-type]


def test_beam_modes_of_a_truth_plant_in_the_sampled_realistic_loop() -> None:
    """The paper's rig at 32 ms, a one-mode design in the loop prediction's one-period map (truth plant of
    P = 4 modes, motor, sensor chain, Kalman filter, servo; 45 states): each plant mode is found once, in
    order, at its own frequency although modes 2..4 lie far above the Nyquist rate (98 rad/s)."""
    from fsms_design.design import tune
    from fsms_design.prediction import predict_loop

    model = make_model("paper-table1", 1)
    pred = predict_loop(model, tune(model, "imsc", 0.05).K)
    plant = FsmsModel(model.rig, pred.plant_modes)
    z, v = np.linalg.eig(np.asarray(pred.matrix.A))
    res = beam_modes(plant, z, v, sample_time=pred.sample_time)
    omega = plant.locked_modes[0]
    assert res.locked_mode == tuple(range(plant.n)) and omega[1] > np.pi / pred.sample_time
    # the loop moves the unmodelled modes by a few per cent; an aliased report would sit below 98 rad/s
    # (the designed mode 1 it moves far at this sampling: 65 rad/s, zeta 0.14)
    np.testing.assert_allclose(res.frequencies_rad_s[1:], omega[1:], rtol=0.05)
    assert res.damping_ratios[-1] == pytest.approx(model.rig.beam.damping_ratios(1)[0], rel=0.05)  # untouched
    # the prediction's own assignment agrees (mode 3 sits near 21 x Nyquist, where the branch is ambiguous)
    theirs = {m.index - 1: m for m in pred.modes}
    for k in (0, 1, 3):
        assert res.frequencies_rad_s[k] == pytest.approx(theirs[k].frequency_rad_s, rel=1e-8)
        assert res.damping_ratios[k] == pytest.approx(theirs[k].damping_ratio, rel=1e-8)
