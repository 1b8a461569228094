"""Plant physics and the stiff-safe integrator: structure, energy balance, ETDRK4 order and stability."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fsms_design.errors import InputError
from fsms_design.model import FsmsModel
from fsms_design.numerics import ExponentialRK4, phi_functions, pluck_shape, substep_count
from fsms_design.plant import DisturbanceSpec, Plant, disturbance_signals, initial_mechanical_state

from .conftest import make_model, make_rig


# --------------------------------------------------------------------------- structure
@pytest.mark.parametrize("name", ["unitau", "heavy", "stiff", "point_link"])
@pytest.mark.parametrize("n", [1, 3])
def test_structured_dynamics_equal_model(name: str, n: int, rng: np.random.Generator) -> None:
    """The block solve reproduces ``model.f_dynamics`` / ``f_accel_dynamics`` at random states."""
    model = make_model(name, n)
    plant = Plant(model)
    assert plant.structured
    x = ca.SX.sym("x", 2 * n + 2)
    u = ca.SX.sym("u", 2)
    f = ca.Function("f", [x, u], [plant.mechanics(x, u[0], u[1]), plant.accel_mechanics(x, u[0], u[1])])
    for _ in range(5):
        xs = rng.uniform(-1, 1, 2 * n + 2) * np.r_[3.0, 0.01 * np.ones(n), 3.0, 0.1 * np.ones(n)]
        us = rng.uniform(-2, 2, 2)
        ddq, ddq_f = (np.asarray(v).ravel() for v in f(xs, us))
        ref = model.dynamics(xs, us[0], us[1])[n + 1 :]
        ref_acc = model.accel_dynamics(xs, us[0], us[1])[n + 2 :]
        # Both are exact solves of a system with cond(M) <~ 1e4: agreement to 1e-10 relative.
        np.testing.assert_allclose(ddq, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
        np.testing.assert_allclose(ddq_f, ref_acc, rtol=1e-10, atol=1e-10 * np.abs(ref_acc).max())



@pytest.mark.parametrize("name", ["unitau", "heavy", "point_link"])
@pytest.mark.parametrize("structured", [True, False])
def test_modal_plant_is_the_same_model_in_its_locked_modes(name: str, structured: bool,
                                                           rng: np.random.Generator) -> None:
    """``Plant(modal=True)``: the right-hand side in ``η`` (``q_f = Φ η``) is ``model.f_dynamics``
    transformed, on the block solve and on the generic fallback, with M_ff = I and diagonal
    K_ff, B_f (``Φ^T B_f Φ = diag(2ζω)`` by the construction of ``B_f``); the basis round trip is
    the identity."""
    n = 4
    model = make_model(name, n)
    plant = Plant(model, modal=True, _check=structured)
    if not structured:  # force the generic path: f_dynamics in physical coordinates, transformed
        plant.__dict__["structured"] = False
    phi, omega = model.locked_modes[1], model.locked_modes[0]
    # eigh's M-orthonormality holds to ~cond(M_ff) eps: cond(M_ff) = 1e5..6e5 at n = 4 on these rigs.
    np.testing.assert_allclose(phi.T @ model.M_ff_locked @ phi, np.eye(n), atol=1e-9)
    zeta = np.asarray(model.rig.beam.damping_ratios(n))
    # eigh's vectors are orthonormal to 1e-15 in M; K and B reduce to their diagonals to ~1e-12 relative.
    np.testing.assert_allclose(phi.T @ model.B_f @ phi, np.diag(2 * zeta * omega), atol=1e-10 * omega.max())
    x = ca.SX.sym("x", 2 * n + 2)
    u = ca.SX.sym("u", 2)
    f = ca.Function("f", [x, u], [plant.mechanics(x, u[0], u[1]), plant.accel_mechanics(x, u[0], u[1]),
                                  plant.to_physical(plant.to_internal(x))])
    inv = phi.T @ model.M_ff_locked
    for _ in range(5):
        xs = rng.uniform(-1, 1, 2 * n + 2) * np.r_[3.0, 0.01 * np.ones(n), 3.0, 0.1 * np.ones(n)]
        us = rng.uniform(-2, 2, 2)
        eta = xs.copy()
        eta[1 : n + 1], eta[n + 2 :] = inv @ xs[1 : n + 1], inv @ xs[n + 2 :]
        ddq, ddeta_acc, back = (np.asarray(v).ravel() for v in f(eta, us))
        # Round trip through Φ and Φ^T M_ff: cond(Φ) eps, cond(Φ) = 5e2..8e2 at n = 4 on these rigs.
        np.testing.assert_allclose(back, eta, rtol=0, atol=1e-12 * np.abs(eta).max())
        ref = model.dynamics(xs, us[0], us[1])[n + 1 :]
        ref_acc = model.accel_dynamics(xs, us[0], us[1])[n + 2 :]
        got = np.r_[ddq[0], phi @ ddq[1:]]
        # Exact solves of the same system in two bases (cond(M) <~ 1e4): 1e-9 relative.
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        np.testing.assert_allclose(phi @ ddeta_acc, ref_acc, rtol=1e-9, atol=1e-9 * np.abs(ref_acc).max())


def test_drive_torque_friction_amplifier() -> None:
    """``tau = n_m K_t i − F_c tanh(dq/v_c)``; amplifier clips at ``±voltage_limit``; current limit flags."""
    rig = make_rig("unitau").with_values(link={"coulomb_friction": 0.05}, motor={"current_limit": 1.5})
    plant = Plant(FsmsModel(rig, 1))
    i, w, v = ca.SX.sym("i"), ca.SX.sym("w"), ca.SX.sym("v")
    f = ca.Function("f", [i, w, v], [plant.joint_torque(i, w), plant.amplifier(v)])
    m = rig.motor
    tau, volt = f(2.0, 0.5, 3.0)
    expected = m.gear_ratio * m.torque_constant * 2.0 - 0.05 * math.tanh(0.5 / rig.simulation.coulomb_velocity)
    assert float(tau) == pytest.approx(expected, rel=1e-14)
    assert float(volt) == pytest.approx(m.amplifier_gain * 3.0)
    assert float(f(0.0, 0.0, 100.0)[1]) == m.voltage_limit
    assert float(f(0.0, 0.0, -100.0)[1]) == -m.voltage_limit
    xp = ca.SX.sym("xp", plant.n_states)
    lim = ca.Function("lim", [xp], list(plant.limit_current(xp)))
    state, flag = lim(np.r_[np.zeros(4), 2.0])
    assert float(state[-1]) == 1.5 and float(flag) == 1.0
    state, flag = lim(np.r_[np.zeros(4), -1.0])
    assert float(state[-1]) == -1.0 and float(flag) == 0.0


# --------------------------------------------------------------------------- energy
def _energy_rates(plant: Plant, xp: np.ndarray, volt: float) -> float:
    """Power into the mechanical + magnetic energy: ``V i − R i^2 − losses + (K_t − K_e) n_m i dq_r``."""
    model = plant.model
    n = model.n
    m = model.rig.motor
    x, cur = xp[: 2 * n + 2], xp[-1]
    dq_r, dq_f = x[n + 1], x[n + 2 :]
    loss = model.rig.link.viscous_friction * dq_r**2 + dq_f @ model.B_f @ dq_f
    emf_mismatch = (m.torque_constant - m.back_emf_constant) * m.gear_ratio * cur * dq_r
    return volt * cur - m.resistance * cur**2 - loss + emf_mismatch


@pytest.mark.parametrize("name", ["unitau", "heavy"])
def test_plant_energy_balance(name: str) -> None:
    """``E_mech + L i^2/2`` changes exactly by the electrical input minus copper and friction losses."""
    model = make_model(name, 2)
    plant = Plant(model)
    rig = model.rig
    n = model.n

    def volt(t: float) -> float:
        return 3.0 * math.sin(2 * math.pi * 3.0 * t)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        xp = y[:-1]
        dxp = np.asarray(plant.f_rhs(xp, volt(t), 0.0)).ravel()
        return np.r_[dxp, _energy_rates(plant, xp, volt(t))]

    x0 = initial_mechanical_state(model, DisturbanceSpec("pluck", 0.01))
    y0 = np.r_[x0, 0.0, 0.0]
    sol = solve_ivp(rhs, (0.0, 0.5), y0, method="DOP853", rtol=1e-11, atol=1e-13)
    assert sol.success
    stored = [model.energy(y[: 2 * n + 2]) + 0.5 * rig.motor.inductance * y[2 * n + 2] ** 2 for y in sol.y.T]
    balance = np.asarray(stored) - sol.y[-1]
    e0 = stored[0]
    # DOP853 at rtol 1e-11 keeps this balance to ~1e-10 of the initial energy.
    assert np.max(np.abs(balance - balance[0])) < 1e-8 * e0


# --------------------------------------------------------------------------- ETDRK4
def test_phi_functions() -> None:
    """``φ_k(0) = 1/k!``; series and recurrence agree across ``|z| = 1``; closed forms."""
    p0 = phi_functions(np.array([0.0]))
    np.testing.assert_allclose(p0[:, 0], [1.0, 1.0, 0.5, 1.0 / 6.0], rtol=1e-15)
    z = np.array([-1e3, -5.0, -1.0 - 1e-12, -1.0 + 1e-12, -0.3, 1e-8, 0.7])
    p = phi_functions(z)
    closed1 = np.expm1(z) / z
    closed2 = (np.expm1(z) - z) / z**2
    # Below |z| ~ 1e-2 the closed forms lose digits themselves; compare where they are accurate.
    ok = np.abs(z) > 1e-2
    np.testing.assert_allclose(p[1][ok], closed1[ok], rtol=1e-13)
    np.testing.assert_allclose(p[2][ok], closed2[ok], rtol=1e-12)
    np.testing.assert_allclose(p[1][~ok], 1 + z[~ok] / 2, rtol=1e-12)


def _rk4(f, y: np.ndarray, t: float, h: float) -> np.ndarray:
    k1 = f(y, t)
    k2 = f(y + 0.5 * h * k1, t + 0.5 * h)
    k3 = f(y + 0.5 * h * k2, t + 0.5 * h)
    k4 = f(y + h * k3, t + h)
    return y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_etdrk4_is_rk4_without_linear_part_and_exact_for_constant_forcing() -> None:
    """λ = 0 gives classical RK4 (to rounding); ``y' = λy + b`` is integrated exactly."""

    def f_np(y: np.ndarray, t: float) -> np.ndarray:
        return np.array([y[1], -np.sin(y[0]) + 0.3 * np.cos(2 * t)])

    def f_ca(y: ca.DM, t: float) -> ca.DM:
        return ca.vertcat(y[1], -ca.sin(y[0]) + 0.3 * ca.cos(2 * t))

    scheme = ExponentialRK4((0.0, 0.0), 0.05)
    y = np.array([0.4, -0.2])
    ours = np.asarray(scheme.step(f_ca, ca.DM(y), 0.3)).ravel()
    np.testing.assert_allclose(ours, _rk4(f_np, y, 0.3, 0.05), rtol=1e-15, atol=1e-15)
    for lam in (-1e6, -3.0, 2.0):
        sch = ExponentialRK4((lam,), 0.01)
        got = float(sch.step(lambda y_, t_: ca.DM([1.5]), ca.DM([0.7]), 0.0))
        exact = math.exp(lam * 0.01) * 0.7 + math.expm1(lam * 0.01) / lam * 1.5
        assert got == pytest.approx(exact, rel=1e-13)


def _plant_stepper(plant: Plant, sample_time: float, substeps: int) -> ca.Function:
    xp = ca.SX.sym("xp", plant.n_states)
    v = ca.SX.sym("v")
    t = ca.SX.sym("t")
    h = sample_time / substeps
    sch = ExponentialRK4(tuple(plant.lam), h)
    y, _ = plant.integrate(sch, xp, t, v, lambda tt: 0.0, substeps)
    return ca.Function("step", [xp, v, t], [y])


def _held_voltage(k: int) -> float:
    return 2.0 * math.sin(0.02 * k) + (0.5 if k % 7 < 3 else -0.5)


def _reference(plant: Plant, x0: np.ndarray, ts: float, steps: int) -> np.ndarray:
    """SUNDIALS CVODES (BDF, Newton, rtol 1e-12) sample by sample with the voltage held.

    An independent stiff reference: it integrates the plain right-hand side ``plant.rhs``
    (current coordinates, no splitting, no exponential weights).
    """
    xs, vs = ca.SX.sym("x", plant.n_states), ca.SX.sym("v")
    ref = ca.integrator("reference", "cvodes", {"x": xs, "p": vs, "ode": plant.rhs(xs, vs, 0.0)}, 0.0, ts,
                        {"abstol": 1e-15, "reltol": 1e-12, "max_num_steps": 100000})
    y = x0.copy()
    for k in range(steps):
        y = np.asarray(ref(x0=y, p=_held_voltage(k))["xf"]).ravel()
    return y


def _ours(plant: Plant, x0: np.ndarray, ts: float, steps: int, substeps: int) -> np.ndarray:
    f = _plant_stepper(plant, ts, substeps)
    y = x0.copy()
    for k in range(steps):
        y = np.asarray(f(y, _held_voltage(k), k * ts)).ravel()
    return y


def test_plant_step_converges_at_fourth_order() -> None:
    """Halving the substep divides the error of the motor + beam step by ~16 (ETDRK4 is order 4)."""
    model = make_model("unitau", 3)
    plant = Plant(model)
    ts, steps = 1e-3, 30
    x_mech = initial_mechanical_state(model, DisturbanceSpec("pluck", 0.02))
    x_mech[model.n + 2 :] = [0.05, -0.02, 0.01]  # excite the higher modes too
    x0 = np.r_[x_mech, 0.0]
    ref = _reference(plant, x0, ts, steps)
    errs = [np.max(np.abs(_ours(plant, x0, ts, steps, s) - ref)) for s in (1, 2, 4)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    # Fourth order: ratios near 16 (12..22 leaves room for the pre-asymptotic constants).
    assert all(12.0 < r < 22.0 for r in ratios), (errs, ratios)


@pytest.mark.parametrize("n", [3, 6])
def test_default_substep_resolves_every_mode(n: int) -> None:
    """At the default substep RK4 (ETDRK4 with λ = 0) keeps each mode's frequency and decay rate.

    One step of a linear system is the matrix polynomial ``R(hA) = Σ_{k<=4} (hA)^k/k!``; its
    eigenvalues ``μ`` against the exact ``e^{hλ}`` give the numerical frequency ``arg μ / h`` and
    decay rate ``−ln|μ| / h`` of every locked-joint mode.
    """
    model = make_model("unitau", n)
    from fsms_design.linearize import linearize

    a = linearize(model, 0.0, "locked").A
    h = 1e-3 / substep_count(model, 1e-3)
    ha = h * a
    r = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 5):
        term = term @ ha / k
        r = r + term
    lam = np.linalg.eigvals(a)
    mu = np.linalg.eigvals(r)
    lam = lam[lam.imag > 0][np.argsort(lam[lam.imag > 0].imag)]
    mu = mu[mu.imag > 0][np.argsort(np.angle(mu[mu.imag > 0]))]
    freq_err = np.abs(np.angle(mu) / h / lam.imag - 1.0)
    decay_err = np.abs(-np.log(np.abs(mu)) / h / -lam.real - 1.0)
    # Frequencies within 1e-4 (RK4: (hω)^4/120 at hω <= 0.5 is 5e-4 only at the cap, our modes sit
    # below it) and decay rates within 2 % of the configured damping (numerical damping (hω)^5/144).
    assert freq_err.max() < 5e-4, freq_err
    assert decay_err.max() < 0.02, decay_err


@pytest.mark.parametrize("substeps", [1, 4])
def test_stiff_electrical_pole_is_stable_and_accurate(substeps: int) -> None:
    """With ``L_a/R_a = 0.5 µs`` (λh up to −1000) the plant step stays accurate; classical RK4 blows up.

    The held voltage changes every sample and starts a 0.5 µs current boundary layer; the graded
    first step resolves it (without it the error was first order, ~1 % here).
    """
    rig = make_rig("unitau").with_values(motor={"inductance": 1.0e-6})
    model = FsmsModel(rig, 1)
    plant = Plant(model)
    ts, steps = 5e-4, 20
    x0 = np.r_[initial_mechanical_state(model, DisturbanceSpec("pluck", 0.01)), 0.0]
    ref = _reference(plant, x0, ts, steps)
    ours = _ours(plant, x0, ts, steps, substeps)
    # Measured ~5e-8 relative; 1e-6 leaves margin (without the grading the error was ~1e-2).
    np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6 * np.abs(ref).max())
    xp = ca.SX.sym("xp", plant.n_states)
    v = ca.SX.sym("v")
    rk4 = ExponentialRK4(tuple(np.zeros(plant.n_states)), ts / substeps)  # the pole treated explicitly
    y_sym = xp
    for _ in range(substeps):
        y_sym = rk4.step(lambda yy, tt: plant.nonlinear(yy, v, 0.0)[0] + ca.DM(plant.lam) * yy, y_sym, 0.0)
    explicit = ca.Function("rk4", [xp, v], [y_sym])
    y = x0.copy()
    with np.errstate(all="ignore"):
        for k in range(steps):
            y = np.asarray(explicit(y, _held_voltage(k))).ravel()
    assert not np.all(np.isfinite(y)) or np.abs(y[-1]) > 1e6


def test_substep_count_follows_fastest_mode() -> None:
    """``h <= max_step`` and ``h ω_max <= step_frequency_ratio``."""
    for n in (1, 3, 6):
        model = make_model("unitau", n)
        ts = 1e-3
        s = substep_count(model, ts)
        h = ts / s
        sim = model.rig.simulation
        assert h <= sim.max_step * (1 + 1e-12)
        assert h * model.locked_modes[0].max() <= sim.step_frequency_ratio * (1 + 1e-12)
        assert s == 1 or (ts / (s - 1) > sim.max_step or ts / (s - 1) * model.locked_modes[0].max()
                          > sim.step_frequency_ratio)


# --------------------------------------------------------------------------- disturbances
def test_pluck_is_the_static_tip_deflection() -> None:
    """The pluck shape solves ``K_ff q = φ(L) F`` and has the requested tip deflection."""
    model = make_model("heavy", 3)
    q = pluck_shape(model)
    assert float(model.tip @ q) == pytest.approx(1.0, rel=1e-13)
    force = model.K_ff @ q
    np.testing.assert_allclose(force / force[0] * model.tip[0], model.tip, rtol=1e-9)
    x0 = initial_mechanical_state(model, DisturbanceSpec("pluck", 0.015), q_r0=0.2)
    assert float(model.tip_deflection(x0)) == pytest.approx(0.015, rel=1e-13)
    assert x0[0] == 0.2 and np.all(x0[model.n + 1 :] == 0)


@pytest.mark.parametrize("kind", ["doublet", "tip-doublet"])
def test_doublet_shape(kind: str) -> None:
    """Two raised-cosine pulses of opposite sign; derivatives consistent; zero outside."""
    spec = DisturbanceSpec(kind, 0.3, 0.2, 0.1)
    t = ca.SX.sym("t")
    sig = disturbance_signals(spec, t)
    f = ca.Function("d", [t], [sig["q_d"], sig["dq_d"], sig["ddq_d"], sig["f_tip"]])
    ts = np.linspace(0, 0.6, 60001)
    vals = np.array([np.asarray(v).ravel() for v in f.map(ts.size)(ts[None, :])])
    main = vals[0] if kind == "doublet" else vals[3]
    assert main.max() == pytest.approx(0.3, rel=1e-6) and main.min() == pytest.approx(-0.3, rel=1e-6)
    assert np.all(main[(ts < 0.1) | (ts > 0.5)] == 0.0)
    assert spec.end_time == pytest.approx(0.5)
    if kind == "doublet":
        dt = ts[1] - ts[0]
        # Away from the pulse edges (where ddq_d jumps) central differences on a 1e-5 s grid
        # are accurate to O(dt^2 dddq) ~ 1e-8 of the peak.
        inner = (np.abs(ts - 0.1) > 1e-3) & (np.abs(ts - 0.3) > 1e-3) & (np.abs(ts - 0.5) > 1e-3)
        np.testing.assert_allclose(np.gradient(vals[0], dt)[inner], vals[1][inner], atol=1e-4 * np.abs(vals[1]).max())
        np.testing.assert_allclose(np.gradient(vals[1], dt)[inner], vals[2][inner], atol=1e-3 * np.abs(vals[2]).max())
        assert np.all(vals[3] == 0.0)
    else:
        assert np.all(vals[0] == 0.0)


@pytest.mark.parametrize("kind", ["none", "pluck", "doublet", "tip-doublet"])
def test_a_symbolic_amplitude_scales_the_unit_signals(kind: str) -> None:
    """``amplitude=`` (the simulator's input) gives the signals of a spec with that amplitude."""
    t, amp = ca.SX.sym("t"), ca.SX.sym("a")
    scaled = disturbance_signals(DisturbanceSpec(kind, 99.0, 0.2, 0.1), t, amp)  # 99 is replaced
    f = ca.Function("s", [t, amp], [ca.vertcat(*scaled.values())])
    for a in (0.3, -1.7):
        g = ca.Function("r", [t], [ca.vertcat(*disturbance_signals(DisturbanceSpec(kind, a, 0.2, 0.1), t).values())])
        for tt in (0.05, 0.13, 0.27, 0.41):
            # a·(1·p) against a·p: the same product up to one rounding
            np.testing.assert_allclose(np.asarray(f(tt, a)).ravel(), np.asarray(g(tt)).ravel(), rtol=1e-15, atol=0)


def test_disturbance_defaults_and_bad_input() -> None:
    model = make_model("stiff", 1)
    d = model.rig.disturbance
    r = DisturbanceSpec("doublet").resolved(model)
    assert (r.amplitude, r.width, r.start) == (d.doublet_amplitude, d.pulse_width, d.start)
    assert DisturbanceSpec("pluck").resolved(model).amplitude == d.pluck_deflection
    for bad in ({"kind": "kick"}, {"amplitude": float("nan")}, {"width": 0.0}, {"start": -1.0}):
        with pytest.raises(InputError):
            DisturbanceSpec(**bad)  # type: ignore[arg-type]
