"""Gain synthesis: realised poles recomputed independently from K, damping targets, and each method's own check.

Every closed loop is rebuilt here from ``linearize(model, q_r0, "design")`` and the returned
``K`` alone (``np.linalg.eigvals(A - B K)``); the joint pair is identified independently of the
library (the two eigenvalues of smallest modulus: the joint regulation is a decade below the
first beam mode) and the flexible damping ratios are computed from the rest.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as sig
from scipy.optimize import linear_sum_assignment

from fsms_design.design import METHODS, DesignOptions, DesignResult, tune
from fsms_design.design.analysis import PLUCK_M, prepare
from fsms_design.design.imsc import modal_gains
from fsms_design.design.lmi import design_matrices
from fsms_design.errors import DesignError, InputError
from fsms_design.linearize import linearize
from fsms_design.model import FsmsModel
from tests.conftest import make_model, make_rig

RIGS = ("unitau", "heavy", "stiff", "point_link")
#: Methods that put the least flexible damping on the target (the issue: within 1 %).
EXACT = ("place", "lqr")


def closed_loop_eigs(model: FsmsModel, q_r0: float, K: np.ndarray) -> np.ndarray:
    lin = linearize(model, q_r0, "design")
    return np.linalg.eigvals(np.asarray(lin.A) - np.asarray(lin.B) @ K[None, :])


def multiset_rel_error(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative distance between two eigenvalue sets under the best one-to-one matching."""
    cost = np.abs(a[:, None] - b[None, :])
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j] / np.maximum(np.abs(a[i]), 1e-300)))


def flexible_damping(eigs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Damping ratios and frequencies of all but the two smallest-modulus eigenvalues (one per pair)."""
    rest = eigs[np.argsort(np.abs(eigs))][2:]
    upper = rest[rest.imag > 0]
    upper = upper[np.argsort(np.abs(upper))]
    return -upper.real / np.abs(upper), np.abs(upper)


@pytest.fixture(scope="module")
def designs() -> dict:
    """Every method on every rig, n = 1..3, zeta = 0.1, at q_r0 = 0 and 0.4 rad (cached)."""
    cache: dict = {}

    def get(rig: str, n: int, method: str, zeta: float = 0.1, q_r0: float = 0.0) -> DesignResult:
        key = (rig, n, method, zeta, q_r0)
        if key not in cache:
            cache[key] = tune(make_model(rig, n), method, zeta, q_r0)
        return cache[key]

    return get


# ----------------------------------------------------------------------------- all methods
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("rig", RIGS)
def test_reported_poles_are_those_of_k(designs, rig: str, n: int, method: str) -> None:
    q_r0 = 0.4 if rig == "heavy" else 0.0
    res = designs(rig, n, method, 0.1, q_r0)
    eigs = closed_loop_eigs(make_model(rig, n), q_r0, res.K)
    # Same matrices, both from LAPACK's eigenvalue routines (eig vs eigvals): they agree to
    # round-off times the eigenvalue condition (< 1e3 here); 1e-9 relative is ample.
    assert multiset_rel_error(eigs, res.eigenvalues) < 1e-9
    zeta, omega = flexible_damping(eigs)
    np.testing.assert_allclose(res.damping_ratios, zeta, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(res.frequencies_rad_s, omega, rtol=1e-8)
    assert res.achieved_min_damping == pytest.approx(zeta.min(), rel=1e-8)
    assert np.all(eigs.real < 0.0)
    if method in EXACT or (method == "imsc" and n == 1):
        # The requirement: the least flexible damping on target within 1 %.
        assert abs(zeta.min() / 0.1 - 1.0) < 0.01
        assert res.target_met
    elif method == "lmi":
        assert zeta.min() >= 0.1  # the cone holds for the nominal rig (no tolerance)
    else:  # IMSC, n > 1: honest report, whatever it is
        assert res.target_met == (zeta.min() >= 0.099)
        if not res.target_met:
            assert any("target missed" in w for w in res.info["warnings"])


@pytest.mark.parametrize("method", METHODS)
def test_result_is_immutable_and_round_trips(designs, method: str) -> None:
    res = designs("unitau", 2, method)
    for name in ("K", "G_P", "G_D", "eigenvalues", "damping_ratios", "frequencies_rad_s"):
        with pytest.raises(ValueError):
            getattr(res, name)[0] = 1.0
    back = DesignResult.from_json(res.to_json())
    np.testing.assert_array_equal(back.K, res.K)
    np.testing.assert_array_equal(back.eigenvalues, res.eigenvalues)
    np.testing.assert_array_equal(back.G_D, res.G_D)
    assert back.gain_margin == res.gain_margin and back.phase_margin_deg == res.phase_margin_deg
    assert back.to_json() == res.to_json()


@pytest.mark.parametrize("method", ["place", "lqr", "lmi"])
def test_paper_gains_are_the_beam_part_of_k(designs, method: str) -> None:
    """Eq. 25/26: the reaction M_fr u of u = -K x is G_P q_f + G_D dq_f plus joint terms."""
    n = 3
    res = designs("stiff", n, method)
    m_fr = make_model("stiff", n).M_rf(0.0)
    np.testing.assert_allclose(res.G_P, -np.outer(m_fr, res.K[1 : n + 1]), rtol=1e-14)
    np.testing.assert_allclose(res.G_D, -np.outer(m_fr, res.K[n + 2 :]), rtol=1e-14)


def test_margins_against_the_frequency_response(designs) -> None:
    """Phase margin read off a dense frequency response of K (jwI - A)^-1 B, built here."""
    for method in METHODS:
        res = designs("heavy", 2, method, 0.1, 0.4)
        lin = linearize(make_model("heavy", 2), 0.4, "design")
        w = np.logspace(-2, 4, 60001)
        a, b = np.asarray(lin.A), np.asarray(lin.B)[:, 0]
        resp = np.array([res.K @ np.linalg.solve(1j * wk * np.eye(a.shape[0]) - a, b) for wk in w[::20]])
        mag = np.abs(resp)
        cross = np.nonzero(np.diff(np.sign(mag - 1.0)))[0]
        pm = [180.0 + np.degrees(np.angle(resp[i])) for i in cross]
        pm = [((p + 180.0) % 360.0) - 180.0 for p in pm]
        # Grid of 3000 points over 6 decades: 0.2 % in frequency, a few hundredths of a degree.
        assert min(pm, key=abs) == pytest.approx(res.phase_margin_deg, abs=0.2)


def test_pluck_peaks_against_a_matrix_exponential_simulation(designs) -> None:
    for method in ("imsc", "lqr"):
        res = designs("unitau", 1, method)
        model = make_model("unitau", 1)
        lin = linearize(model, 0.0, "design")
        acl = np.asarray(lin.A) - np.asarray(lin.B) @ res.K[None, :]
        x0 = np.zeros(4)
        x0[1] = PLUCK_M / model.tip[0]  # one mode: the static shape is the mode itself
        dt = 2e-4
        step = sla.expm(acl * dt)
        x, acc, ang = x0.copy(), 0.0, 0.0
        for _ in range(int(20.0 / dt)):
            acc, ang = max(acc, abs(res.K @ x)), max(ang, abs(x[0]))
            x = step @ x
        # dt = 2e-4 s: a sampled peak of the 15 rad/s mode is within 1 - cos(15 * 1e-4) ~ 1e-6 of
        # the true one; 20 s covers the decay; the library refines its peaks to ~1e-9.
        assert res.peak_accel_per_mm == pytest.approx(acc, rel=1e-4)
        assert res.peak_angle_per_mm == pytest.approx(ang, rel=1e-4)


# ----------------------------------------------------------------------------- IMSC
@pytest.mark.parametrize("rig", RIGS)
def test_imsc_modal_gains_give_eq29(rig: str) -> None:
    """Phi^T (B_f + G_D) Phi = diag(2 zeta w_t), Phi^T (K_ff + G_P) Phi = diag(w_t^2) (Eq. 27 -> 29)."""
    model = make_model(rig, 3)
    dm = prepare(model, 0.0, DesignOptions())
    w_t = dm.omega * np.array([1.1, 0.9, 1.05])
    g_p, g_d = modal_gains(dm, 0.23, w_t)
    _, phi = model.locked_modes
    np.testing.assert_allclose(phi.T @ (model.B_f + g_d) @ phi, np.diag(2 * 0.23 * w_t), atol=1e-9 * w_t.max())
    np.testing.assert_allclose(phi.T @ (model.K_ff + g_p) @ phi, np.diag(w_t**2), atol=1e-9 * w_t.max() ** 2)


@pytest.mark.parametrize("rig", RIGS)
def test_imsc_one_mode_is_exact_with_shifted_frequency(rig: str) -> None:
    model = make_model(rig, 1)
    res = tune(model, "imsc", 0.17, 0.3, DesignOptions(frequency_scale=1.25))
    eigs = closed_loop_eigs(model, 0.3, res.K)
    zeta, omega = flexible_damping(eigs)
    # Exact by construction (the joint loop leaves the Eq. 28 poles in place): round-off only.
    assert zeta[0] == pytest.approx(0.17, rel=1e-9)
    assert omega[0] == pytest.approx(1.25 * model.locked_modes[0][0], rel=1e-9)
    joint = eigs[np.argsort(np.abs(eigs))][:2]
    wj = 0.1 * model.locked_modes[0][0]
    np.testing.assert_allclose(np.sort(np.abs(joint)), [wj, wj], rtol=1e-9)
    np.testing.assert_allclose(-joint.real / np.abs(joint), [0.7, 0.7], rtol=1e-9)


@pytest.mark.parametrize("n", [2, 3])
def test_imsc_joint_compensation_keeps_the_eq28_poles(n: int) -> None:
    """For n > 1 the flexible poles are those of Eq. 28 alone (spillover reported, not hidden)."""
    model = make_model("heavy", n)
    res = tune(model, "imsc", 0.1)
    lin = linearize(model, 0.0, "design")
    k28 = np.asarray(res.info["K_eq28"])
    e28 = np.linalg.eigvals(np.asarray(lin.A) - np.asarray(lin.B) @ k28[None, :])
    flex28 = e28[np.abs(e28) > 1e-6 * np.abs(e28).max()]  # drop the joint's double zero
    eigs = closed_loop_eigs(model, 0.0, res.K)
    flex = eigs[np.argsort(np.abs(eigs))][2:]
    assert multiset_rel_error(flex28, flex) < 1e-8
    intended = np.array([complex(*p) for p in res.info["intended_poles"]])
    assert not np.allclose(np.sort_complex(flex[flex.imag > 0]), np.sort_complex(intended), rtol=1e-3)


def test_imsc_plain_pd_perturbs_the_flexible_pole() -> None:
    model = make_model("unitau", 1)
    exact = tune(model, "imsc", 0.1)
    pd = tune(model, "imsc", 0.1, options=DesignOptions(joint_compensation=False))
    eigs = closed_loop_eigs(model, 0.0, pd.K)
    assert multiset_rel_error(eigs, pd.eigenvalues) < 1e-9
    assert pd.K[0] == pytest.approx(exact.info["joint_regulation"]["bandwidth_rad_s"] ** 2)
    assert pd.damping_ratios[0] != pytest.approx(0.1, rel=1e-6)
    # With the joint a decade below the beam the perturbation is small (measured 0.4 %).
    assert pd.damping_ratios[0] == pytest.approx(0.1, rel=0.02)


# ----------------------------------------------------------------------------- place
@pytest.mark.parametrize("n", [1, 2, 3])
def test_place_equals_scipy_place_poles(n: int) -> None:
    model = make_model("point_link", n)
    res = tune(model, "place", 0.2, 0.2)
    dm = prepare(model, 0.2, DesignOptions())
    poles = np.array([complex(*p) for p in res.info["target_poles"]])
    ref = sig.place_poles(dm.At / dm.omega_ref, dm.Bt / dm.omega_ref, poles / dm.omega_ref)
    k_ref = ref.gain_matrix.ravel() @ dm.Tinv
    # Unique single-input gain; eigenvector condition < 20: agreement to ~1e-12.
    np.testing.assert_allclose(res.K, k_ref, rtol=1e-8, atol=1e-10 * np.abs(k_ref).max())
    assert multiset_rel_error(closed_loop_eigs(model, 0.2, res.K), poles) < 1e-9


def test_place_given_target_frequencies() -> None:
    model = make_model("stiff", 2)
    w_t = (1.3 * model.locked_modes[0][0], 0.8 * model.locked_modes[0][1])
    res = tune(model, "place", 0.3, options=DesignOptions(target_frequencies=w_t))
    np.testing.assert_allclose(res.frequencies_rad_s, w_t, rtol=1e-9)
    np.testing.assert_allclose(res.damping_ratios, [0.3, 0.3], rtol=1e-9)


def test_place_repeated_target_is_refused() -> None:
    model = make_model("unitau", 2)
    w1 = model.locked_modes[0][0]
    with pytest.raises(DesignError, match="repeated target"):
        tune(model, "place", 0.2, options=DesignOptions(target_frequencies=(w1, w1)))


# ----------------------------------------------------------------------------- LQR
def _hamiltonian_lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """LQR gain from the stable invariant subspace of the Hamiltonian (not scipy's ARE solver)."""
    n = a.shape[0]
    h = np.block([[a, -(b @ b.T) / r], [-q, -a.T]])
    vals, vecs = np.linalg.eig(h)
    stable = vecs[:, vals.real < 0]
    p = np.real(stable[n:] @ np.linalg.inv(stable[:n]))
    return (b.T @ p).ravel() / r


@pytest.mark.parametrize("modes", ["least", "all"])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_lqr_is_optimal_for_the_weights_it_reports(n: int, modes: str) -> None:
    model = make_model("heavy", n)
    opts = DesignOptions(lqr_modes=modes)
    res = tune(model, "lqr", 0.15, 0.0, opts)
    dm = prepare(model, 0.0, opts)
    w = np.asarray(res.info["energy_weights"])
    q = np.diag(np.r_[res.info["joint_weight"], w, 0.0, res.info["kinetic_weight"] * w])
    k_ref = _hamiltonian_lqr(dm.At, dm.Bt, q, res.info["input_weight"]) @ dm.Tinv
    # Two Riccati algorithms on a problem with |eig| in 1..1e3: agreement to ~1e-9.
    np.testing.assert_allclose(res.K, k_ref, rtol=1e-6, atol=1e-8 * np.abs(k_ref).max())
    zeta, _ = flexible_damping(closed_loop_eigs(model, 0.0, res.K))
    if modes == "all":
        np.testing.assert_allclose(zeta, 0.15, rtol=1e-3)  # every mode: search tolerance 1e-4
    assert zeta.min() == pytest.approx(0.15, rel=1e-3)


def test_lqr_unreachable_targets_are_errors() -> None:
    model = make_model("unitau", 3)
    with pytest.raises(DesignError, match="unreachable"):
        tune(model, "lqr", 0.95)
    with pytest.raises(DesignError, match="cannot lower the open-loop damping"):
        tune(model, "lqr", 0.003)  # below the rig's 0.0064


# ----------------------------------------------------------------------------- LMI
def test_design_matrices_are_the_linearisation() -> None:
    """The LMI vertices: A independent of q_r0 and B affine in cos q_r0, at any link mass."""
    rig = make_rig("heavy")
    for mass, q in [(0.9, 0.0), (1.5, 0.7), (1.2, -1.1)]:
        lin = linearize(FsmsModel(rig.with_values(link={"mass": mass}), 2), q, "design")
        a, b = design_matrices(rig, 2, mass, np.cos(q))
        np.testing.assert_allclose(a, lin.A, rtol=1e-12, atol=1e-12 * np.abs(lin.A).max())
        np.testing.assert_allclose(b, lin.B, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_lmi_every_rig_of_the_uncertain_set_meets_the_cone(designs, n: int) -> None:
    res = designs("heavy", n, "lmi", 0.1, 0.4)
    grid = res.info["grid"]
    assert grid["ok"] and grid["min_damping"] >= 0.1 and grid["points"] == 21 * 21
    lo_m, hi_m = res.info["uncertain_set"]["link_mass_kg"]
    lo_a, hi_a = res.info["uncertain_set"]["angle_rad"]
    rig = make_rig("heavy")
    # An independent grid (other points than the library's, models rebuilt from the rig).
    for mass in np.linspace(lo_m, hi_m, 4):
        model = FsmsModel(rig.with_values(link={"mass": float(mass)}), n)
        for q in np.linspace(lo_a, hi_a, 5):
            eigs = closed_loop_eigs(model, float(q), res.K)
            assert np.min(-eigs.real / np.abs(eigs)) >= 0.1
            assert np.max(eigs.real) <= -res.info["region"]["decay_rate"]
            assert np.max(np.abs(eigs)) <= res.info["region"]["max_radius"]


def test_lmi_infeasible_specification_is_an_error() -> None:
    model = make_model("unitau", 2)
    with pytest.raises(DesignError, match="infeasible"):
        tune(model, "lmi", 0.5, options=DesignOptions(mass_range=(0.1, 3.0), angle_range=(-1.2, 1.2)))
    with pytest.raises(DesignError, match="infeasible"):
        tune(model, "lmi", 0.5, options=DesignOptions(decay_rate=30.0, max_radius=40.0))


def test_lmi_angle_range_through_the_singularity_is_refused() -> None:
    with pytest.raises(InputError, match="angle_range"):
        tune(make_model("unitau", 1), "lmi", 0.1, options=DesignOptions(angle_range=(1.0, 2.0)))


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("zeta", [0.0, -0.1, 1.0, 1.5, float("nan"), float("inf")])
def test_bad_zeta(zeta: float) -> None:
    with pytest.raises(InputError, match="zeta"):
        tune(make_model("unitau", 1), "place", zeta)


@pytest.mark.parametrize("q_r0", [np.pi / 2, -np.pi / 2, 1.5, 3 * np.pi / 2 + 0.05])
def test_angle_near_90_degrees_is_refused(q_r0: float) -> None:
    for method in METHODS:
        with pytest.raises(InputError, match=r"\|cos q_r0\|"):
            tune(make_model("unitau", 2), method, 0.1, q_r0)


def test_angle_threshold_is_at_min_cos() -> None:
    model = make_model("unitau", 1)
    edge = float(np.arccos(0.1))
    tune(model, "place", 0.1, edge - 1e-3)  # |cos| just above 0.1: accepted
    with pytest.raises(InputError):
        tune(model, "place", 0.1, edge + 1e-3)


def test_uncontrollable_mode_is_an_error() -> None:
    """With the angle check disabled, q_r0 = 90 deg leaves every mode unreachable (PBH)."""
    model = make_model("unitau", 2)
    with pytest.raises(DesignError, match="uncontrollable"):
        tune(model, "place", 0.1, np.pi / 2, DesignOptions(min_cos_angle=1e-30))


@pytest.mark.parametrize("kwargs", [
    {"joint_damping": 1.0}, {"joint_bandwidth": -1.0}, {"lqr_modes": "some"}, {"grid_points": 1},
    {"mass_range": (2.0, 1.0)}, {"target_frequencies": (0.0,)}, {"lmi_solver": "MOSEK"},
    {"joint_bandwidth_ratio": float("nan")},
])
def test_bad_options(kwargs: dict) -> None:
    with pytest.raises(InputError, match=r"options\."):
        DesignOptions(**kwargs)


def test_bad_method_and_mismatched_options() -> None:
    model = make_model("unitau", 2)
    with pytest.raises(InputError, match="method"):
        tune(model, "h-infinity", 0.1)
    with pytest.raises(InputError, match="target_frequencies"):
        tune(model, "imsc", 0.1, options=DesignOptions(target_frequencies=(10.0,)))
    with pytest.raises(InputError, match="joint_bandwidth"):
        tune(model, "imsc", 0.1, options=DesignOptions(joint_bandwidth=100.0))


def test_margins_use_python_control(designs) -> None:
    res = designs("unitau", 1, "lmi")
    lin = linearize(make_model("unitau", 1), 0.0, "design")
    gm, pm, *_ = ct.stability_margins(ct.ss(lin.A, lin.B, res.K[None, :], 0))
    assert res.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert res.gain_margin == pytest.approx(gm, rel=1e-6) or (np.isinf(gm) and np.isinf(res.gain_margin))


def test_lmi_gains_do_not_depend_on_earlier_solves() -> None:
    # Same inputs -> same gains: the parametrised SDP is re-solved for each target, and a
    # solver workspace carried over between solves once moved K by ~1e-8 relative.
    model = make_model("unitau", 2)
    first = tune(model, "lmi", 0.1).K
    for z in (0.05, 0.3):
        tune(model, "lmi", z)
    np.testing.assert_array_equal(tune(model, "lmi", 0.1).K, first)


def test_design_model_holds_its_linear_model() -> None:
    """``prepare`` keeps the labelled design model it scaled; ``A``, ``B`` are its matrices."""
    model = make_model("heavy", 2)
    dm = prepare(model, 0.4, DesignOptions())
    lin = linearize(model, 0.4, "design")
    assert dm.linear.kind == "design" and dm.linear.q_r0 == 0.4 and dm.linear.inputs == ("ddq_r",)
    assert dm.linear.states == lin.states and dm.A is dm.linear.A and dm.B is dm.linear.B
    np.testing.assert_array_equal(dm.A, lin.A)
    np.testing.assert_array_equal(dm.B, lin.B)
    # the scaling undone: round-off times cond(T) ~ 1e3 (measured 2e-16 relative); 1e-12 is ample
    np.testing.assert_allclose(dm.T @ dm.At @ dm.Tinv, dm.A, atol=1e-12 * np.abs(dm.A).max())
