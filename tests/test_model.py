"""The CasADi-derived nonlinear model against the paper's closed forms (Eqs. 14–20) and physics.

Closed forms are written here from the rig's raw values (not from the model's helpers),
so a slip in the derivation or in a helper cannot cancel out.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given
from hypothesis import strategies as st

from fsms_design.config import Rig
from fsms_design.errors import ConfigError
from fsms_design.model import FsmsModel, equilibrium, state_names, state_units
from fsms_design.modes import AssumedModes
from tests.conftest import (
    RIG_NAMES,
    closed_form_mass,
    closed_form_stiffness,
    closed_form_velocity,
    joint_inertia,
    make_model,
    make_rig,
)


def random_state(rng: np.random.Generator, model: FsmsModel, spin: float = 3.0) -> np.ndarray:
    """A state with joint angle anywhere, tip deflection ~2 cm, joint rate ~spin rad/s."""
    n = model.n
    scale = 0.02 / np.abs(model.tip)  # each modal coordinate gives ~2 cm at the tip
    x = np.empty(2 * n + 2)
    x[0] = rng.uniform(-2 * np.pi, 2 * np.pi)
    x[1 : n + 1] = rng.normal(size=n) * scale
    x[n + 1] = rng.normal() * spin
    x[n + 2 :] = rng.normal(size=n) * scale * 20.0
    return x


# --------------------------------------------------------------------------- mass matrix
finite = {"allow_nan": False, "allow_infinity": False}


@given(
    name=st.sampled_from(RIG_NAMES),
    n=st.sampled_from([1, 3, 7, 12]),
    q_r=st.floats(min_value=-50.0, max_value=50.0, **finite),
    q_f=st.lists(st.floats(min_value=-1.0, max_value=1.0, **finite), min_size=12, max_size=12),
)
def test_mass_matrix_spd_and_closed_form(name: str, n: int, q_r: float, q_f: list[float]) -> None:
    """M(q) is symmetric positive definite, depends on q_r only, and equals Eqs. 15–17."""
    model = make_model(name, n)
    q = np.r_[q_r, q_f[:n]]
    m = model.mass_matrix(q)
    assert np.array_equal(m, m.T)
    ref = closed_form_mass(model.rig, n, q_r)
    # The derivation and the closed form add the same O(1) terms in a different order:
    # round-off of a few eps of the largest entry.
    np.testing.assert_allclose(m, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    # Cholesky succeeds iff SPD; the smallest eigenvalue relative to the largest stays far
    # above round-off (the link's point mass and the beam both carry inertia).
    sla.cholesky(m)
    ev = np.linalg.eigvalsh(m)
    assert ev[0] > 1e-12 * ev[-1]


def test_mass_blocks_and_helpers_consistent(rig: Rig) -> None:
    """The model's numeric blocks (M_rr, M_rf, M_ff_locked, coupling) agree with M(q)."""
    model = FsmsModel(rig, 4)
    for q_r in (0.0, 0.9, np.pi / 2, 2.5):
        m = model.mass_matrix(np.r_[q_r, np.zeros(4)])
        assert m[0, 0] == pytest.approx(model.M_rr, rel=1e-14)
        np.testing.assert_allclose(m[0, 1:], model.M_rf(q_r), rtol=1e-13, atol=1e-13 * model.coupling)
        np.testing.assert_allclose(m[1:, 1:], model.M_ff_locked, rtol=1e-13)
    assert model.coupling == pytest.approx(0.5 * rig.link.mass * rig.link.length, rel=1e-15)
    assert model.M_rr == pytest.approx(0.25 * rig.link.mass * rig.link.length**2 + joint_inertia(rig), rel=1e-15)
    assert rig.joint_inertia == pytest.approx(joint_inertia(rig), rel=1e-15)


# --------------------------------------------------------------------------- velocity terms
@given(
    name=st.sampled_from(RIG_NAMES),
    n=st.sampled_from([1, 2, 5]),
    q_r=st.floats(min_value=-20.0, max_value=20.0, **finite),
    dq_r=st.floats(min_value=-10.0, max_value=10.0, **finite),
    seed=st.integers(0, 2**31),
)
def test_velocity_terms_closed_form(name: str, n: int, q_r: float, dq_r: float, seed: int) -> None:
    """N(q, dq) dq equals Eq. 18: only −1/2 m_r L_r φ(L) sin q_r dq_r^2 in the beam rows.

    The joint row has no velocity term and nothing depends on q_f or dq_f.
    """
    model = make_model(name, n)
    rng = np.random.default_rng(seed)
    q = np.r_[q_r, rng.normal(size=n) * 0.05]
    dq = np.r_[dq_r, rng.normal(size=n)]
    got = model.velocity_terms(q, dq)
    ref = closed_form_velocity(model.rig, n, q_r, dq_r)
    scale = model.coupling * np.abs(model.tip).max() * max(dq_r**2, 1.0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * scale)
    assert got[0] == 0.0 or abs(got[0]) <= 1e-14 * scale


# --------------------------------------------------------------------------- stiffness and damping
def test_stiffness_equals_eq20_closed_form(rig: Rig) -> None:
    """K_ff of the model equals Eq. 20 in closed form (I from width*thickness^3/12 or area_moment)."""
    for n in (1, 4, 12):
        model = FsmsModel(rig, n)
        ref = closed_form_stiffness(rig, n)
        np.testing.assert_allclose(model.K_ff, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
        assert np.array_equal(model.stiffness[1:, 1:], model.K_ff)
        assert not model.stiffness[0].any() and not model.stiffness[:, 0].any()


def test_beam_damping_is_modal(rig: Rig) -> None:
    """B_f is symmetric PSD and diagonal in the locked modes with 2 ζ_k ω_k (the configured ratios)."""
    n = 6
    model = FsmsModel(rig, n)
    omega, phi = model.locked_modes
    zeta = np.asarray(rig.beam.damping_ratios(n))
    modal = phi.T @ model.B_f @ phi
    # round-off of three matrix products with condition ~ (ω_n/ω_1)^2: 1e-9 of the largest term
    np.testing.assert_allclose(modal, np.diag(2 * zeta * omega), rtol=0, atol=1e-9 * (2 * zeta * omega).max())
    np.testing.assert_allclose(phi.T @ model.M_ff_locked @ phi, np.eye(n), atol=1e-10)
    assert np.array_equal(model.B_f, model.B_f.T)
    assert np.linalg.eigvalsh(model.B_f).min() >= -1e-12 * np.abs(model.B_f).max()
    assert model.damping[0, 0] == rig.link.viscous_friction
    assert not model.damping[0, 1:].any()


def test_too_few_damping_ratios_refused() -> None:
    """A per-mode damping list shorter than n cannot build B_f: a ConfigError naming the key."""
    rig = make_rig("unitau").with_values(beam={"damping_ratio": [0.01, 0.02]})
    FsmsModel(rig, 2).B_f  # noqa: B018 - two ratios for two modes are fine
    with pytest.raises(ConfigError, match=r"beam\.damping_ratio"):
        FsmsModel(rig, 3).B_f  # noqa: B018


# --------------------------------------------------------------------------- equations of motion
@pytest.mark.parametrize("n", [1, 3])
def test_dynamics_solve_eq14(rig: Rig, n: int, rng: np.random.Generator) -> None:
    """dynamics() returns ddq with M ddq + N dq + B dq + K q = [tau_r, F_tip φ(L)] (Eqs. 13–14)."""
    model = FsmsModel(rig, n)
    for _ in range(5):
        x = random_state(rng, model)
        tau, force = rng.normal(size=2)
        q, dq = x[: n + 1], x[n + 1 :]
        dx = model.dynamics(x, tau, force)
        np.testing.assert_array_equal(dx[: n + 1], dq)
        ddq = dx[n + 1 :]
        m = closed_form_mass(rig, n, q[0])
        lhs = m @ ddq + closed_form_velocity(rig, n, q[0], dq[0]) + model.damping @ dq
        lhs[1:] += closed_form_stiffness(rig, n) @ q[1:]
        rhs = np.r_[tau, force * model.tip]
        scale = np.abs(m @ ddq).max() + np.abs(rhs).max()
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-11 * scale)


@pytest.mark.parametrize("n", [1, 4])
def test_accel_dynamics_solve_eq22(rig: Rig, n: int, rng: np.random.Generator) -> None:
    """With ddq_r prescribed: M_ff ddq_f + M_fr ddq_r + B_f dq_f + N_fr dq_r + K_ff q_f = F_tip φ(L)."""
    model = FsmsModel(rig, n)
    for _ in range(5):
        x = random_state(rng, model)
        a, force = rng.normal(size=2) * 3
        dx = model.accel_dynamics(x, a, force)
        assert dx[n + 1] == a
        np.testing.assert_array_equal(dx[: n + 1], x[n + 1 :])
        m = closed_form_mass(rig, n, x[0])
        ddq_f = dx[n + 2 :]
        lhs = (m[1:, 1:] @ ddq_f + m[1:, 0] * a + model.B_f @ x[n + 2 :]
               + closed_form_velocity(rig, n, x[0], x[n + 1])[1:] + closed_form_stiffness(rig, n) @ x[1 : n + 1])
        rhs = force * model.tip
        scale = np.abs(m[1:, 1:] @ ddq_f).max() + abs(a) * np.abs(m[1:, 0]).max() + np.abs(rhs).max()
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-11 * scale)
        # Consistency: the torque that produces this acceleration gives the same beam motion.
        tau = m[0] @ np.r_[a, ddq_f] + rig.link.viscous_friction * x[n + 1]
        np.testing.assert_allclose(model.dynamics(x, tau, force), dx, rtol=1e-9, atol=1e-9 * np.abs(dx).max())


def test_energy_is_quadratic_form(rig: Rig, rng: np.random.Generator) -> None:
    """T = 1/2 dq^T M(q) dq and V = 1/2 q_f^T K_ff q_f (Eqs. 4–9)."""
    n = 3
    model = FsmsModel(rig, n)
    for _ in range(5):
        x = random_state(rng, model)
        t, v = (float(e) for e in model.f_energy(x))
        m = closed_form_mass(rig, n, x[0])
        dq = x[n + 1 :]
        assert t == pytest.approx(0.5 * dq @ m @ dq, rel=1e-12)
        assert v == pytest.approx(0.5 * x[1 : n + 1] @ closed_form_stiffness(rig, n) @ x[1 : n + 1], rel=1e-12)
        assert model.energy(x) == pytest.approx(t + v, rel=1e-15)


def _power_balance_residual(model: FsmsModel) -> ca.Function:
    """dE/dt − (tau dq_r + F φ(L)·dq_f − dq^T B dq), with dE/dt = ∇E · f(x, u) symbolically."""
    n = model.n
    x = ca.SX.sym("x", 2 * n + 2)
    u = ca.SX.sym("u", 2)
    t, v = model.f_energy(x)
    de_dt = ca.dot(ca.gradient(t + v, x), model.f_dynamics(x, u))
    dq = x[n + 1 :]
    power = u[0] * dq[0] + u[1] * ca.dot(ca.DM(model.tip), dq[1:]) - ca.bilin(ca.DM(model.damping), dq, dq)
    return ca.Function("res", [x, u], [de_dt - power, power])


@pytest.mark.parametrize("n", [1, 3])
def test_power_balance_pointwise(rig: Rig, n: int, rng: np.random.Generator) -> None:
    """dE/dt = tau_r dq_r + F_tip dw_tip − dq^T B dq at random states and inputs (dissipation = dq^T B dq)."""
    model = FsmsModel(rig, n)
    res = _power_balance_residual(model)
    for _ in range(8):
        x = random_state(rng, model)
        u = rng.normal(size=2)
        r, p = (float(v) for v in res(x, u))
        # the residual is a cancellation of terms as large as the kinetic-energy rate
        rate = np.abs(model.dynamics(x, *u)).max() * np.abs(model.mass_matrix(x[: n + 1])).max()
        scale = abs(p) + rate * np.abs(x[n + 1 :]).max()
        assert abs(r) <= 1e-11 * scale


# --------------------------------------------------------------------------- integration
def _integrate(model: FsmsModel, x0: np.ndarray, t_end: float, points: int, torque=None, force=None):
    """CVODES (BDF, abstol = reltol = 1e-12) on the model with state feedback inputs.

    Adds the input/dissipated work W(t) = ∫ (tau dq_r + F dw_tip − dq^T B dq) dt as a state.
    """
    n = model.n
    x = ca.SX.sym("x", 2 * n + 2)
    work = ca.SX.sym("w")
    tau = torque(x) if torque else ca.SX(0)
    f_tip = force(x) if force else ca.SX(0)
    dq = x[n + 1 :]
    power = tau * dq[0] + f_tip * ca.dot(ca.DM(model.tip), dq[1:]) - ca.bilin(ca.DM(model.damping), dq, dq)
    ode = ca.vertcat(model.f_dynamics(x, ca.vertcat(tau, f_tip)), power)
    grid = np.linspace(0.0, t_end, points)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 500000}
    integ = ca.integrator("sim", "cvodes", {"x": ca.vertcat(x, work), "ode": ode}, 0.0, grid, opts)
    out = np.asarray(integ(x0=np.r_[x0, 0.0])["xf"])
    energy = np.array([model.energy(out[:-1, k]) for k in range(points)])
    return grid, out[:-1], energy, out[-1]


def _spinning_state(model: FsmsModel, rate: float, tip_deflection: float) -> np.ndarray:
    x0 = equilibrium(model.n, 0.3)
    x0[1] = tip_deflection / model.tip[0]
    x0[model.n + 1] = rate
    return x0


@pytest.mark.parametrize(("name", "n"), [("unitau", 2), ("heavy", 3), ("point_link", 2)])
def test_energy_conserved_undamped_large_motion(name: str, n: int) -> None:
    """Undamped, unforced, joint spinning several turns and the beam vibrating: E conserved.

    Tolerance 1e-6 relative over 10 s (the issue's bound); CVODES at 1e-12 gives ~1e-8.
    """
    model = make_model(name, n, "undamped")
    x0 = _spinning_state(model, rate=3.0, tip_deflection=0.03)
    _, xs, energy, _ = _integrate(model, x0, 10.0, 201)
    assert xs[0, -1] - x0[0] > 3 * 2 * np.pi  # more than three full turns
    tip = model.tip_deflection(xs.T)
    assert np.ptp(tip) > 0.03  # the beam keeps vibrating (and is driven by the spinning link)
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-6


@pytest.mark.parametrize(("name", "n"), [("unitau", 2), ("heavy", 2)])
def test_damped_energy_non_increasing_and_balanced(name: str, n: int) -> None:
    """With beam damping and joint friction and no input, E never increases and E(t) − E(0) = −∫ dq^T B dq."""
    model = make_model(name, n)
    x0 = _spinning_state(model, rate=2.0, tip_deflection=0.03)
    _, _, energy, work = _integrate(model, x0, 10.0, 401)
    # increases beyond the integrator's error (1e-12 relative per step, ~1e-10 accumulated) are violations
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])
    assert energy[-1] < 0.95 * energy[0]  # and something was actually dissipated
    np.testing.assert_allclose(energy - energy[0], work, rtol=0, atol=1e-8 * energy[0])


@pytest.mark.parametrize(("name", "n"), [("unitau", 2), ("stiff", 2)])
def test_power_balance_with_joint_torque_and_tip_force(name: str, n: int) -> None:
    """With a joint torque and a tip force, dE/dt = tau dq_r + F dw_tip − dq^T B dq along a trajectory."""
    model = make_model(name, n)

    def torque(x):
        return 0.4 * ca.cos(2 * x[0]) - 0.8 * (x[0] - 1.0) - 0.05 * x[model.n + 1]

    def force(x):
        return 0.3 * ca.sin(3 * x[0])

    x0 = _spinning_state(model, rate=1.0, tip_deflection=0.01)
    _, _, energy, work = _integrate(model, x0, 8.0, 161, torque=torque, force=force)
    assert np.ptp(energy) > 0.05 * energy[0]  # the inputs do change the energy
    # E(t) − E(0) equals the accumulated input power to the integrator's accuracy
    np.testing.assert_allclose(energy - energy[0], work, rtol=0, atol=1e-8 * np.abs(energy).max())


# --------------------------------------------------------------------------- helpers and labels
def test_tip_deflection_and_strain_helpers(rig: Rig, rng: np.random.Generator) -> None:
    """w_tip = φ(L)^T q_f and strain = (h/2) φ''(x) q_f, for one state and a stack of states."""
    n = 4
    model = FsmsModel(rig, n)
    xs = np.stack([random_state(rng, model) for _ in range(6)]).reshape(2, 3, -1)
    modes = AssumedModes(n, rig.beam.length)
    np.testing.assert_allclose(model.tip_deflection(xs), xs[..., 1 : n + 1] @ modes.phi(rig.beam.length),
                               rtol=1e-13, atol=1e-16)
    pos = 0.3 * rig.beam.length
    expected = 0.5 * rig.beam.thickness * (xs[..., 1 : n + 1] @ modes.ddphi(pos))
    np.testing.assert_allclose(model.strain(pos, xs), expected, rtol=1e-12, atol=1e-18)
    assert model.strain(rig.beam.length, xs[0, 0]) == pytest.approx(0.0, abs=1e-12)


def test_free_joint_tip_mass(rig: Rig) -> None:
    """Reduced tip mass m_m + m_r − (m_r L_r cos q_r0 / 2)^2 / M_rr; at 0: m_m + m_r J_r/(J_r + m_r L_r^2/4)."""
    model = FsmsModel(rig, 2)
    m_r, l_r, m_m, j_r = rig.link.mass, rig.link.length, rig.link.hub_mass, joint_inertia(rig)
    at_zero = m_m + m_r * j_r / (j_r + m_r * l_r**2 / 4)
    assert model.free_joint_tip_mass(0.0) == pytest.approx(at_zero, rel=1e-13, abs=1e-15)
    for q in (0.4, 1.1, 2.0, -2.9):
        red = m_m + m_r - (0.5 * m_r * l_r * np.cos(q)) ** 2 / (0.25 * m_r * l_r**2 + j_r)
        assert model.free_joint_tip_mass(q) == pytest.approx(red, rel=1e-13, abs=1e-15)
    assert model.free_joint_tip_mass(np.pi / 2) == pytest.approx(m_m + m_r, rel=1e-13)


def test_state_labels() -> None:
    assert state_names(2) == ["q_r", "q_f1", "q_f2", "dq_r", "dq_f1", "dq_f2"]
    assert state_units(2) == ["rad", "m", "m", "rad/s", "m/s", "m/s"]
    np.testing.assert_array_equal(equilibrium(2, 0.7), [0.7, 0, 0, 0, 0, 0])


def test_model_mode_count() -> None:
    rig = make_rig("stiff")
    assert FsmsModel(rig).n == rig.model.modes
    assert FsmsModel(rig, 5).n == 5
    with pytest.raises(ConfigError, match="modes"):
        FsmsModel(rig, 13)
