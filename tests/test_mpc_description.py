"""MPC problem description: scaling, exact discretisation, motor-derived limits, weights, validation.

Every check recomputes its reference independently (scipy's ``cont2discrete``,
python-control's ``dlqr``, the energy from ``M_ff``/``K_ff``, the motor equations from the
rig's raw values) on the default rig and on rigs that are not presets.
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import control as ct
import numpy as np
import pytest
import scipy.signal as sig

from fsms_design.config import Mpc, load_rig
from fsms_design.errors import ConfigError
from fsms_design.io import dumps
from fsms_design.linearize import LinearModel, linearize
from fsms_design.model import FsmsModel
from fsms_design.mpc import MpcDescription
from fsms_design.numerics import pluck_state
from tests.conftest import make_model, make_rig

CASES = [("unitau", 1), ("unitau", 3), ("heavy", 2), ("stiff", 2), ("point_link", 2)]


@pytest.fixture(scope="module", params=CASES, ids=[f"{r}-n{n}" for r, n in CASES])
def desc(request: pytest.FixtureRequest) -> MpcDescription:
    rig, n = request.param
    return MpcDescription.from_rig(make_model(rig, n), joint_limit=0.3, horizon=20)


def test_scaling_is_modal_energy(desc: MpcDescription, rng: np.random.Generator) -> None:
    """``S S⁻¹ = I`` and the beam energy is ``E_ref |s_beam|²`` for random states."""
    m = desc.model
    n = m.n
    # S⁻¹ is built from Φ, not by inversion; cond(S) ≲ 1e6 here, so 1e-9 is ~1e3 ulps of it.
    assert np.allclose(desc.scaling @ desc.unscaling, np.eye(desc.nx), atol=1e-9)
    x = rng.normal(size=(20, desc.nx)) * np.r_[0.1, 1e-3 * np.ones(n), 1.0, 1e-2 * np.ones(n)]
    q_f, dq_f = x[:, 1 : n + 1], x[:, n + 2 :]
    energy = 0.5 * np.einsum("ki,ij,kj->k", dq_f, m.M_ff_locked, dq_f) + 0.5 * np.einsum(
        "ki,ij,kj->k", q_f, m.K_ff, q_f)
    s = desc.to_scaled(x)
    beam = np.r_[1 : n + 1, n + 2 : 2 * n + 2]
    # Both sides are sums of O(1) products; the mass-normalised modes are exact to ~1e-13.
    assert np.allclose(desc.energy_scale * np.sum(s[:, beam] ** 2, axis=1), energy, rtol=1e-9)
    assert np.allclose(desc.to_physical(s), x, rtol=1e-9, atol=1e-15)


def test_reference_pluck_energy(desc: MpcDescription) -> None:
    """``E_ref`` is the strain energy of the static pluck of size ``deflection_scale``."""
    m = desc.model
    x = pluck_state(m, desc.deflection_scale_value, desc.q_r0)
    assert m.tip_deflection(x) == pytest.approx(desc.deflection_scale_value, rel=1e-12)
    _, v = m.f_energy(x)
    assert float(v) == pytest.approx(desc.energy_scale, rel=1e-9)


def test_scaled_model_is_exact_zoh(desc: MpcDescription) -> None:
    """The scaled model equals scipy's ZOH of the design linearisation, transformed by S."""
    lm = linearize(desc.model, desc.q_r0, "design")
    nx = desc.nx
    ad, bd, *_ = sig.cont2discrete((lm.A, lm.B, np.eye(nx), np.zeros((nx, 1))), desc.settings.sample_time, "zoh")
    a, b = desc.scaled_model.A, desc.scaled_model.B
    ref_a = desc.scaling @ ad @ desc.unscaling
    ref_b = desc.scaling @ bd[:, 0] * desc.input_scale
    # Two expm implementations on the same matrix: agreement to ~1e-12 of the entries' size.
    assert np.allclose(a, ref_a, atol=1e-10 * np.abs(ref_a).max())
    assert np.allclose(b[:, 0], ref_b, atol=1e-10 * np.abs(ref_b).max())
    n = desc.n
    joint = [0, n + 1]
    beam = np.r_[1 : n + 1, n + 2 : 2 * n + 2]
    # The joint is a double integrator of u: the beam does not enter its rows.
    assert np.abs(a[np.ix_(joint, beam)]).max() < 1e-12
    assert a[0, n + 1] == pytest.approx(desc.settings.sample_time * desc.variable_scales[1] / desc.variable_scales[0],
                                        rel=1e-10)


def test_motor_limits_meet_the_voltage_limit_exactly() -> None:
    """At the rate limit and a_max (with the reserve), V = R i + K_e n ω is the supply exactly."""
    rig = make_rig("heavy").with_values(motor={"voltage_limit": 12.0, "resistance": 3.0},
                                        link={"coulomb_friction": 0.02})
    m = FsmsModel(rig, 2)
    d = MpcDescription.from_rig(m, torque_margin=0.2)
    mot, link = rig.motor, rig.link
    omega = d.rate_limit_value
    # the default rate is half the usable one, where the torque less the 20 % reserve only
    # balances the joint friction (below V/(2 K_e n_m) = 6 rad/s once B_r > 0)
    usable = 2.0 * omega
    k_drive = mot.gear_ratio * mot.torque_constant
    spare = (0.8 * k_drive * (mot.voltage_limit - mot.back_emf_constant * mot.gear_ratio * usable) / mot.resistance
             - link.viscous_friction * usable - link.coulomb_friction)
    assert spare == pytest.approx(0.0, abs=1e-12 * k_drive * mot.voltage_limit / mot.resistance)
    assert omega < 0.5 * mot.voltage_limit / (mot.back_emf_constant * mot.gear_ratio)
    m_rr = 0.25 * link.mass * link.length**2 + link.inertia + mot.gear_ratio**2 * mot.rotor_inertia
    tau = m_rr * d.accel_limit_value + link.viscous_friction * omega + link.coulomb_friction
    current = tau / (0.8 * mot.gear_ratio * mot.torque_constant)  # 20 % reserve on top
    voltage = mot.resistance * current + mot.back_emf_constant * mot.gear_ratio * omega
    assert voltage == pytest.approx(mot.voltage_limit, rel=1e-12)


def test_motor_limits_with_current_limit() -> None:
    rig = make_rig("unitau").with_values(motor={"current_limit": 1.5})
    d = MpcDescription.from_rig(FsmsModel(rig, 1), rate_limit=2.0, torque_margin=0.0)
    assert d.motor_limits.current == pytest.approx(1.5)  # (24 − 2)/2 = 11 A > 1.5 A
    expected = (20 * 0.05 * 1.5 - rig.link.viscous_friction * 2.0) / FsmsModel(rig, 1).M_rr
    assert d.accel_limit_value == pytest.approx(expected, rel=1e-12)
    assert "current" in d.soft_names


@pytest.mark.parametrize(("rig", "n", "zeta"), [("unitau", 2, 0.1), ("heavy", 2, 0.3), ("stiff", 1, 0.05)])
def test_effort_weight_reaches_the_damping_target(rig: str, n: int, zeta: float) -> None:
    """The tuned LQR damps the first mode at the target; its gain matches python-control's dlqr."""
    d = MpcDescription.from_rig(make_model(rig, n), damping_target=zeta)
    a, b = d.scaled_model.A, d.scaled_model.B
    q, r = d.stage_weights
    k_ref, _, _ = ct.dlqr(a, b, q, np.array([[r]]))
    # Two DARE solvers on a problem of moderate conditioning: 1e-6 relative.
    assert np.allclose(d.lqr_gain, k_ref, rtol=1e-6, atol=1e-9 * np.abs(k_ref).max())
    lam = np.log(np.linalg.eigvals(a - b @ k_ref).astype(complex)) / d.settings.sample_time
    omega1 = d.model.locked_modes[0][0]
    pole = lam[np.argmin(np.abs(lam - 1j * omega1))]
    # Bisection to 50 halvings of one decade of r: ζ is continuous in r, so 1e-6 is loose.
    assert -pole.real / abs(pole) == pytest.approx(zeta, abs=1e-6)


def test_terminal_weight_solves_the_riccati_equation(desc: MpcDescription) -> None:
    a, b = desc.scaled_model.A, desc.scaled_model.B
    q, r = desc.stage_weights
    p = desc.terminal_weight
    g = b.T @ p @ a
    res = a.T @ p @ a - p - g.T @ np.linalg.solve(r + b.T @ p @ b, g) + q
    assert np.abs(res).max() < 1e-8 * np.abs(p).max()
    assert np.all(np.linalg.eigvalsh(p) > 0)


def test_variable_scales_within_limits(desc: MpcDescription) -> None:
    sq, sdq, su = desc.variable_scales
    assert 0.1 * desc.settings.joint_limit <= sq <= desc.settings.joint_limit
    assert 0.1 * desc.rate_limit_value <= sdq <= desc.rate_limit_value
    assert 0.1 * desc.accel_limit_value <= su <= desc.accel_limit_value
    assert desc.input_bound == pytest.approx(desc.accel_limit_value / su)


def test_soft_outputs_are_normalised_limits() -> None:
    """Soft outputs: q_r/limit, dq_r/rate, w_tip/limit, V/V_lim with V from the joint row of Eq. 14."""
    m = make_model("unitau", 2)
    d = MpcDescription.from_rig(m, joint_limit=0.4, tip_limit=0.05)
    assert d.soft_names == ("joint", "rate", "tip", "voltage")
    x = np.array([0.3, 1e-3, -2e-4, 0.5, 0.02, -0.1])
    u = 7.0
    y = np.asarray(d.soft_function(x, u)).ravel()
    dx = m.accel_dynamics(x, u)
    rig = m.rig
    tau = m.M_rr * u + m.M_rf(x[0]) @ dx[4:] + rig.link.viscous_friction * x[3]
    volts = rig.motor.resistance * tau / (20 * 0.05) + 0.05 * 20 * x[3]
    expected = [0.3 / 0.4, 0.5 / d.rate_limit_value, m.tip @ x[1:3] / 0.05, volts / 24.0]
    assert np.allclose(y, expected, rtol=1e-12)
    assert list(d.soft_mixed) == [False, False, False, True]


@pytest.mark.parametrize(("kw", "key"), [
    ({"horizon": 0}, "mpc.horizon"),
    ({"horizon": 2.5}, "mpc.horizon"),
    ({"sample_time": -0.01}, "mpc.sample_time"),
    ({"sample_time": math.nan}, "mpc.sample_time"),
    ({"sample_time": 0.5}, "mpc.sample_time"),  # above π/ω₁ ≈ 0.2 s
    ({"joint_limit": 2.0}, "mpc.joint_limit"),
    ({"q_r0": 0.9}, "mpc.q_r0"),  # outside the default ±π/4
    ({"beam_weight": -1.0}, "mpc.beam_weight"),
    ({"effort_weight": 0.0}, "mpc.effort_weight"),
    ({"damping_target": 1.5}, "mpc.damping_target"),
    ({"rate_limit": 30.0}, "mpc.rate_limit"),  # above the no-load speed, no torque left
    ({"amplifier_limits": "yes"}, "mpc.amplifier_limits"),
    ({"horizon": True}, "mpc.horizon"),
])
def test_bad_values_name_the_key(kw: dict, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        MpcDescription.from_rig(make_model("unitau", 1), **kw)
    assert str(exc.value).startswith(f"{key} = ")


def test_with_values_and_describe() -> None:
    d = MpcDescription.from_rig(make_model("unitau", 1))
    d2 = d.with_values(horizon=30, joint_limit=0.5)
    assert (d2.settings.horizon, d2.settings.joint_limit, d.settings.horizon) == (30, 0.5, 50)
    with pytest.raises(ConfigError, match=r"mpc\.nonsense"):
        d.with_values(nonsense=1)
    text = dumps(d.describe())
    assert '"accel_limit_used"' in text and '"variable_scales"' in text


def test_settings_are_the_config_section_in_one_format(tmp_path: Path) -> None:
    """The description holds the rig's ``[mpc]`` section itself, and a bad value in code fails
    exactly as the same value in a file does (one definition, one check)."""
    rig = make_rig("unitau")
    d = MpcDescription.from_rig(FsmsModel(rig, 1))
    assert d.settings == rig.mpc
    assert not {f.name for f in fields(d)} & {f.name for f in fields(Mpc)}
    cfg = tmp_path / "bad.toml"
    for key, value in (("horizon", 0), ("damping_target", 1.5), ("slack_l1", -1.0)):
        cfg.write_text(f"[mpc]\n{key} = {value}\n")
        with pytest.raises(ConfigError) as from_file:
            load_rig(cfg)
        with pytest.raises(ConfigError) as from_code:
            MpcDescription.from_rig(FsmsModel(rig, 1), **{key: value})
        assert str(from_code.value) == str(from_file.value)
        with pytest.raises(ConfigError) as direct:  # settings built without the loader are checked too
            MpcDescription(FsmsModel(rig, 1), Mpc(**{key: value}))
        assert str(direct.value) == str(from_file.value)


def test_none_means_derived_for_optional_settings_only() -> None:
    m = make_model("unitau", 1)
    d = MpcDescription.from_rig(m, rate_limit=2.0).with_values(rate_limit=None)
    assert d.settings.rate_limit is None and d.rate_limit_value == MpcDescription.from_rig(m).rate_limit_value
    with pytest.raises(ConfigError, match=r"^mpc\.horizon = None"):
        MpcDescription.from_rig(m, horizon=None)


def test_scaled_model_is_a_labelled_discrete_model(desc: MpcDescription) -> None:
    """``scaled_model`` is the project's LinearModel: discrete at ``Ts``, named scaled states, and
    block diagonal by mode in those names (Φ decouples the beam; the joint is a double integrator)."""
    lm = desc.scaled_model
    n = desc.n
    assert isinstance(lm, LinearModel) and lm.sample_time == desc.settings.sample_time
    assert lm.ss.dt == desc.settings.sample_time and lm.ss.nstates == desc.nx and lm.inputs == ("v",)
    assert lm.states[:2] == ("s_q_r", "s_eta1") and lm.states[n + 1 : n + 3] == ("s_dq_r", "s_deta1")
    assert np.array_equal(lm.C, np.eye(desc.nx)) and lm.outputs == lm.states
    for k in range(1, n + 1):
        block = [lm.states.index(f"s_eta{k}"), lm.states.index(f"s_deta{k}")]
        others = [i for i in range(desc.nx) if i not in block]
        # Coupled only through v: entries outside the 2x2 block are round-off of the modal decoupling.
        assert np.abs(lm.A[np.ix_(block, others)]).max() < 1e-10 * np.abs(lm.A[np.ix_(block, block)]).max()
