"""Linearisation at a joint angle, three ways (locked, free, design), against finite differences
of the nonlinear model and against the closed-form matrices of Eqs. 14–20."""

from __future__ import annotations

import numpy as np
import pytest

from fsms_design.config import Rig
from fsms_design.errors import InputError
from fsms_design.linearize import GAUGE_FRACTIONS, linearize
from fsms_design.model import FsmsModel, equilibrium, state_names
from fsms_design.modes import AssumedModes
from tests.conftest import closed_form_mass, closed_form_stiffness, make_model

ANGLES = (0.0, 0.8, -2.3)
EPS = np.finfo(float).eps


def _fd_jacobians(f, x0: np.ndarray, u0: np.ndarray, hx: np.ndarray, hu: np.ndarray):
    """Central finite differences of f(x, u) (4th order) with per-coordinate steps."""

    def diff(g, z0, h):
        cols = []
        for i in range(len(z0)):
            e = np.zeros_like(z0)
            e[i] = h[i]
            cols.append((-g(z0 + 2 * e) + 8 * g(z0 + e) - 8 * g(z0 - e) + g(z0 - 2 * e)) / (12 * h[i]))
        return np.array(cols).T

    return diff(lambda x: f(x, u0), x0, hx), diff(lambda u: f(x0, u), u0, hu)


def _steps(model: FsmsModel) -> np.ndarray:
    """Steps of ~1e-3 of each coordinate's natural size (rad, modal metres giving ~mm at the tip)."""
    q_f = 1e-3 / np.abs(model.tip)
    return np.r_[1e-3, q_f, 1e-3, q_f * 10.0]


@pytest.mark.parametrize("joint", ["design", "locked", "free"])
@pytest.mark.parametrize("q_r0", ANGLES)
def test_jacobians_match_finite_differences(rig: Rig, joint: str, q_r0: float) -> None:
    """A and B equal finite differences of the nonlinear dynamics at the rest state."""
    n = 3
    model = FsmsModel(rig, n)
    lin = linearize(model, q_r0, joint)
    x0 = equilibrium(n, q_r0)
    h = _steps(model)
    if joint == "free":
        a_fd, b_fd = _fd_jacobians(lambda x, u: model.dynamics(x, *u), x0, np.zeros(2), h, np.array([1e-3, 1e-3]))
        keep = np.arange(2 * n + 2)
    else:
        a_fd, b_fd = _fd_jacobians(lambda x, u: model.accel_dynamics(x, *u), x0, np.zeros(2), h,
                                   np.array([1e-3, 1e-3]))
        if joint == "design":
            b_fd, keep = b_fd[:, :1], np.arange(2 * n + 2)
        else:
            b_fd, keep = b_fd[:, 1:], np.r_[1 : n + 1, n + 2 : 2 * n + 2]
    a_fd, b_fd = a_fd[np.ix_(keep, keep)], b_fd[keep]
    # 4th-order differences of a smooth function with 1e-3 steps: truncation ~1e-12 of the
    # scale (the dynamics are quadratic in velocities, trigonometric in q_r), rounding
    # ~eps*|f|/h ~ 1e-13*|A|.  1e-7 of each column's size is a safe bound.
    col_a = np.maximum(np.abs(lin.A).max(axis=0), np.abs(lin.A).max())
    col_b = np.abs(lin.B).max(axis=0)
    assert np.all(np.abs(lin.A - a_fd) <= 1e-7 * col_a)
    assert np.all(np.abs(lin.B - b_fd) <= 1e-7 * col_b)


def _solve_tol(m: np.ndarray) -> float:
    """Relative round-off of M^-1 (.) computed by two different solvers: ~eps cond(M).

    The Eq. 2 functions are far from orthogonal, so M_ff is ill-conditioned (cond ~ 2.5e5
    at n = 4, 6e8 at n = 12): CasADi's and LAPACK's solves legitimately differ by ~eps cond.
    """
    return 20 * EPS * np.linalg.cond(m)


def _beam_blocks(model: FsmsModel, q_r0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rig, n = model.rig, model.n
    m = closed_form_mass(rig, n, q_r0)
    return m, closed_form_stiffness(rig, n), model.B_f


@pytest.mark.parametrize("q_r0", ANGLES)
def test_design_model_structure(rig: Rig, q_r0: float) -> None:
    """Design model: the joint is a double integrator and B = [0, 0, 1, −M_ff^-1 M_fr(q_r0)] (docs/model.rst)."""
    n = 4
    model = FsmsModel(rig, n)
    lin = linearize(model, q_r0, "design")
    m, k, b_f = _beam_blocks(model, q_r0)
    m_ff, m_fr = m[1:, 1:], m[1:, 0]
    a = np.zeros((2 * n + 2, 2 * n + 2))
    a[: n + 1, n + 1 :] = np.eye(n + 1)
    a[n + 2 :, 1 : n + 1] = -np.linalg.solve(m_ff, k)
    a[n + 2 :, n + 2 :] = -np.linalg.solve(m_ff, b_f)
    b = np.r_[np.zeros(n + 1), 1.0, -np.linalg.solve(m_ff, m_fr)]
    tol = _solve_tol(m_ff)
    np.testing.assert_allclose(lin.A, a, rtol=0, atol=tol * np.abs(a).max())
    np.testing.assert_allclose(lin.B[:, 0], b, rtol=0, atol=tol * np.abs(b).max())
    assert not lin.A[n + 1].any(), "ddq_r = u exactly: the joint row of A is zero"
    assert not lin.A[:, 0].any(), "nothing depends on the joint angle itself at rest"
    assert lin.B[n + 1, 0] == 1.0 and not lin.B[: n + 1].any()
    assert lin.states == tuple(state_names(n)) and lin.inputs == ("ddq_r",)


@pytest.mark.parametrize("q_r0", ANGLES)
def test_locked_and_free_models_match_closed_forms(rig: Rig, q_r0: float) -> None:
    """Locked: beam alone with M_ff, input F_tip; free: full M(q_r0) with inputs [tau_r, F_tip]."""
    n = 3
    model = FsmsModel(rig, n)
    m, k, b_f = _beam_blocks(model, q_r0)
    tip = AssumedModes(n, rig.beam.length).tip

    locked = linearize(model, q_r0, "locked")
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(m[1:, 1:], k), -np.linalg.solve(m[1:, 1:], b_f)]])
    tol = _solve_tol(m[1:, 1:])
    np.testing.assert_allclose(locked.A, a, rtol=0, atol=tol * np.abs(a).max())
    b = np.r_[np.zeros(n), np.linalg.solve(m[1:, 1:], tip)]
    np.testing.assert_allclose(locked.B[:, 0], b, rtol=0, atol=tol * np.abs(b).max())
    assert locked.states == tuple(state_names(n)[1 : n + 1] + state_names(n)[n + 2 :])

    free = linearize(model, q_r0, "free")
    kk = np.zeros((n + 1, n + 1))
    kk[1:, 1:] = k
    bb = np.zeros((n + 1, n + 1))
    bb[0, 0] = rig.link.viscous_friction
    bb[1:, 1:] = b_f
    a = np.block([[np.zeros((n + 1, n + 1)), np.eye(n + 1)], [-np.linalg.solve(m, kk), -np.linalg.solve(m, bb)]])
    g = np.zeros((n + 1, 2))
    g[0, 0] = 1.0
    g[1:, 1] = tip
    b = np.vstack([np.zeros((n + 1, 2)), np.linalg.solve(m, g)])
    tol = _solve_tol(m)
    np.testing.assert_allclose(free.A, a, rtol=0, atol=tol * np.abs(a).max())
    np.testing.assert_allclose(free.B, b, rtol=0, atol=tol * np.abs(b).max())
    assert free.inputs == ("tau_r", "F_tip") and free.input_units == ("N m", "N")


@pytest.mark.parametrize("joint", ["design", "free"])
def test_joint_input_cannot_reach_beam_at_right_angle(rig: Rig, joint: str) -> None:
    """At q_r0 = π/2, M_fr = 0: the joint input no longer reaches the beam (Eq. 16, cos q_r0 = 0)."""
    n = 3
    model = FsmsModel(rig, n)
    at_zero = linearize(model, 0.0, joint).B[n + 2 :, 0]
    at_right = linearize(model, np.pi / 2, joint).B[n + 2 :, 0]
    assert np.abs(at_zero).max() > 0
    # cos(π/2) = 6.1e-17 in floating point: the residual coupling is that fraction of q_r0 = 0's
    assert np.abs(at_right).max() <= 1e-15 * np.abs(at_zero).max()
    # nor do the joint states drive the beam rows: the beam is an autonomous subsystem
    lin = linearize(model, np.pi / 2, joint)
    beam = np.r_[1 : n + 1, n + 2 : 2 * n + 2]
    joint_states = [0, n + 1]
    assert np.abs(lin.A[np.ix_(beam, joint_states)]).max() <= 1e-15 * np.abs(lin.A).max()


def test_linearisation_is_periodic_in_angle() -> None:
    """Only cos q_r0 enters: q_r0 and q_r0 + 2π give the same model (to the round-off of cos)."""
    model = make_model("heavy", 3)
    a = linearize(model, 0.7, "design")
    b = linearize(model, 0.7 + 2 * np.pi, "design")
    np.testing.assert_allclose(a.A, b.A, rtol=1e-13, atol=1e-13 * np.abs(a.A).max())
    np.testing.assert_allclose(a.B, b.B, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_locked_damping_ratios_reproduced_exactly(rig: Rig, n: int) -> None:
    """The locked-joint eigenvalues have exactly the configured ratios (scalar or per-mode list)."""
    model = FsmsModel(rig, n)
    lin = linearize(model, 0.4, "locked")
    eig = np.linalg.eigvals(lin.A)
    upper = eig[eig.imag > 0]
    upper = upper[np.argsort(np.abs(upper))]
    zeta = -upper.real / np.abs(upper)
    # B_f = M Φ diag(2ζω) Φ^T M is exact up to round-off: measured |Δζ| <= 3e-13 for n <= 4.
    np.testing.assert_allclose(zeta, rig.beam.damping_ratios(n), rtol=0, atol=1e-12)
    # |λ| = ω exactly for modal damping: the undamped locked frequencies
    np.testing.assert_allclose(np.abs(upper), model.locked_modes[0], rtol=1e-11)


@pytest.mark.parametrize("n", [8, 12])
def test_locked_damping_ratios_many_modes(rig: Rig, n: int) -> None:
    """With many modes the ratios are still reproduced, to the eigenvalue round-off of A.

    The first-order A spans ω_1..ω_n, so a low mode's eigenvalue carries an error of order
    eps·ω_n/ω_1 relative: measured |Δζ| <= 240 eps ω_n/ω_1 (<= 9e-11) over the four rigs.
    """
    model = FsmsModel(rig, n)
    lin = linearize(model, 0.0, "locked")
    eig = np.linalg.eigvals(lin.A)
    upper = eig[eig.imag > 0]
    upper = upper[np.argsort(np.abs(upper))]
    omega = model.locked_modes[0]
    tol = 1000 * EPS * omega[-1] / omega[0]
    assert tol < 1e-9  # still "exact" for any engineering purpose
    np.testing.assert_allclose(-upper.real / np.abs(upper), rig.beam.damping_ratios(n), rtol=0, atol=tol)


# --------------------------------------------------------------------------- outputs and labels
def test_outputs_and_names(rig: Rig, rng: np.random.Generator) -> None:
    """C/D rows: joint, tip deflection and rate, end effector, strain gauges, tip acceleration."""
    n = 3
    model = FsmsModel(rig, n)
    q_r0 = 0.6
    lin = linearize(model, q_r0, "design")
    assert lin.outputs == ("q_r", "dq_r", "w_tip", "dw_tip", "y_ee", "strain_1", "strain_2", "strain_3", "a_tip")
    assert lin.output_units == ("rad", "rad/s", "m", "m/s", "m", "1", "1", "1", "m/s^2")
    assert lin.state_units == ("rad", "m", "m", "m", "rad/s", "m/s", "m/s", "m/s")
    x = rng.normal(size=2 * n + 2) * 1e-3
    u = rng.normal(size=1)
    y = lin.C @ x + lin.D @ u
    out = dict(zip(lin.outputs, y, strict=True))
    modes = AssumedModes(n, rig.beam.length)
    assert out["q_r"] == x[0] and out["dq_r"] == x[n + 1]
    assert out["w_tip"] == pytest.approx(modes.tip @ x[1 : n + 1], rel=1e-13)
    assert out["dw_tip"] == pytest.approx(modes.tip @ x[n + 2 :], rel=1e-13)
    # end of the link across the beam: w_tip + L_r sin q_r, linearised at q_r0
    assert out["y_ee"] == pytest.approx(out["w_tip"] + rig.link.length * np.cos(q_r0) * x[0], rel=1e-13)
    for k, frac in enumerate(GAUGE_FRACTIONS, start=1):
        strain = model.strain(frac * rig.beam.length, np.r_[x[: n + 1], x[n + 1 :]])
        assert out[f"strain_{k}"] == pytest.approx(float(strain), rel=1e-12)
    # tip acceleration = φ(L)·ddq_f of the linear dynamics (including the input feed-through)
    dx = lin.A @ x + lin.B @ u
    assert out["a_tip"] == pytest.approx(modes.tip @ dx[n + 2 :], rel=1e-10)
    assert lin.D[lin.outputs.index("a_tip"), 0] != 0.0
    # python-control carries the same names
    sys = lin.ss
    assert sys.state_labels == list(lin.states)
    assert sys.input_labels == list(lin.inputs)
    assert sys.output_labels == list(lin.outputs)
    np.testing.assert_array_equal(sys.A, lin.A)


def test_locked_outputs_drop_the_joint() -> None:
    lin = linearize(make_model("stiff", 2), 0.0, "locked")
    assert lin.outputs == ("w_tip", "dw_tip", "strain_1", "strain_2", "strain_3", "a_tip")
    assert lin.inputs == ("F_tip",) and lin.C.shape == (6, 4) and lin.D.shape == (6, 1)
    free = linearize(make_model("stiff", 2), 0.0, "free")
    assert "q_r" in free.outputs and "y_ee" in free.outputs and free.D.shape == (9, 2)


def test_matrices_are_read_only() -> None:
    lin = linearize(make_model("unitau", 1), 0.0)
    for arr in (lin.A, lin.B, lin.C, lin.D):
        with pytest.raises(ValueError):
            arr[0, 0] = 1.0


@pytest.mark.parametrize(("q_r0", "joint"), [(float("nan"), "design"), (float("inf"), "free"), (0.0, "clamped")])
def test_bad_requests_refused(q_r0: float, joint: str) -> None:
    with pytest.raises(InputError):
        linearize(make_model("unitau", 1), q_r0, joint)  # type: ignore[arg-type]
