"""The exact linear prediction of the sampled loop: its pieces against the nonlinear models they linearise."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fsms_design.config import load_rig
from fsms_design.errors import InputError
from fsms_design.model import FsmsModel, equilibrium
from fsms_design.modes import cantilever_tip_mass_frequencies
from fsms_design.plant import MAX_PLANT_MODES, Plant, truth_plant_modes
from fsms_design.prediction import plant_chain_model
from fsms_design.sensors import SensorSuite

from .conftest import make_model, make_rig


@pytest.mark.parametrize("name", ["unitau", "heavy", "stiff"])
@pytest.mark.parametrize(("p", "q_r0"), [(1, 0.0), (4, 0.3)])
def test_plant_chain_model_is_the_jacobian_of_the_nonlinear_plant(name: str, p: int, q_r0: float) -> None:
    """``A``, ``B`` of :func:`plant_chain_model` equal the CasADi Jacobian of the simulated right-hand side.

    The simulator integrates ``Plant.rhs`` (mechanics of Eq. 14, motor) and the sensor chain's
    ``λ ∘ ζ + N``; their Jacobian at rest at ``q_r0`` is the linear model the prediction uses.
    Both are exact, so they agree to round-off of the 1e3..1e8-scaled entries (rtol 1e-9).
    Coulomb friction is zero on these rigs (the prediction leaves it out by design).
    """
    plant = make_model(name, p)
    sensors = SensorSuite(plant, 1e-3, 5e-4)
    lin = plant_chain_model(plant, sensors, q_r0)
    pl = Plant(plant)
    nx = 2 * p + 2
    xi = ca.SX.sym("xi", nx + 1 + sensors.n_chain)
    v = ca.SX.sym("v")
    xp, zw = xi[: nx + 1], xi[nx + 1 :]
    n_plant, a_tip = pl.nonlinear(xp, v, 0.0)
    dxp = ca.DM(pl.lam) * xp + n_plant
    dzw = ca.DM(sensors.chain_lam) * zw + sensors.chain_nonlinear(xp[p + 1], xp[1 : p + 1], a_tip, xp[:nx], zw)
    rhs = ca.vertcat(dxp, dzw)
    jac = ca.Function("j", [xi, v], [ca.jacobian(rhs, xi), ca.jacobian(rhs, v)])
    x0 = np.zeros(xi.numel())
    x0[:nx] = equilibrium(p, q_r0)
    a, b = (np.asarray(m, float) for m in jac(x0, 0.0))
    np.testing.assert_allclose(lin.A, a, rtol=1e-9, atol=1e-9 * np.abs(a).max())
    np.testing.assert_allclose(lin.B, b, rtol=1e-9, atol=1e-12)
    # Outputs: the converter sees the anti-alias filters' last stages, in engineering units.
    out = ca.Function("y", [xi], [sensors.chain_outputs(xp[:nx], zw)])
    c = np.asarray(ca.Function("c", [xi], [ca.jacobian(out(xi), xi)])(x0), float)
    np.testing.assert_allclose(lin.C, c, atol=1e-15)


def test_antialias_filter_has_its_corner_and_order() -> None:
    """``k`` identical poles at ``ω_c / sqrt(2^{1/k} − 1)``: |H| = 1/√2 at the corner, −20k dB/decade far above."""
    rig = make_rig("unitau").with_values(sensors={"antialias_order": 3, "antialias_corner_ratio": 0.5})
    model = FsmsModel(rig, 1)
    s = SensorSuite(model, 0.01, 0.002)
    corners = s.antialias_corners
    # Potentiometer and tachometer are sampled by the servo (2 ms), the rest at 10 ms.
    np.testing.assert_allclose(corners, [125.0, 125.0, 25.0, 25.0, 25.0, 25.0])
    a, e_x, _, _, c = s.chain_model()

    def pot_gain(f: float) -> float:
        """|H| from the joint angle to the potentiometer channel the converter sees."""
        return abs(c[0] @ np.linalg.solve(2j * math.pi * f * np.eye(a.shape[0]) - a, e_x[:, 0]))

    pole = corners[0] / math.sqrt(2 ** (1 / 3) - 1)
    assert pot_gain(corners[0]) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert pot_gain(1e-6 * corners[0]) == pytest.approx(1.0, abs=1e-9)  # unit DC gain
    assert pot_gain(1e3 * corners[0]) == pytest.approx((pole / (1e3 * corners[0])) ** 3, rel=1e-3)
    assert s.n_antialias == 18 and len(s.antialias_names) == 18
    assert SensorSuite(model).n_antialias == 0  # a continuous chain has no anti-alias filter


def test_truth_plant_order_rule() -> None:
    """Every mode below π/Ts, at least n + 3, at most 12; the cap and what it leaves out are reported."""
    rig = load_rig("unitau")
    exact = cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, 20)
    for n, ts in [(1, 1e-3), (3, 1e-3), (2, 0.032), (1, 1e-4)]:
        order = truth_plant_modes(rig, n, ts)
        below = int(np.sum(exact < math.pi / ts))
        assert order.below_nyquist == below
        assert order.modes == min(MAX_PLANT_MODES, max(below, n + 3))
        assert order.capped == (max(below, n + 3) > MAX_PLANT_MODES)
        if order.capped:
            np.testing.assert_allclose(order.left_out_rad_s, exact[MAX_PLANT_MODES:below])
            assert "capped at 12" in order.describe()
    assert truth_plant_modes(rig, 2, 1e-3, given=2).modes == 2
    with pytest.raises(InputError, match=r"plant_modes = 1: expected an integer in \[2, 12\]"):
        truth_plant_modes(rig, 2, 1e-3, given=1)


# --------------------------------------------------------------------------- the command
def test_loop_command_reports_every_plant_mode(capsys: pytest.CaptureFixture[str]) -> None:
    """``loop --json``: one entry per truth-plant mode (design / unmodelled), the poles' stability and a verdict
    that follows from the numbers (target missed where the design modes fall short of the target)."""
    import json

    from fsms_design.cli import main

    assert main(["loop", "--modes", "2", "--method", "lqr", "--zeta", "0.05", "--sample-time", "0.01",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant_modes"] == 5 and [m["mode"] for m in out["modes"]] == [1, 2, 3, 4, 5]
    assert [m["designed"] for m in out["modes"]] == [True, True, False, False, False]
    assert out["stable"] and out["spectral_radius"] < 1.0
    assert out["design_zeta"] == min(m["damping_ratio"] for m in out["modes"][:2])
    assert out["least_damped_zeta"] == min(m["damping_ratio"] for m in out["modes"])
    expected = "target-missed" if out["design_zeta"] < 0.99 * 0.05 else "ok"
    assert out["verdict"]["status"] == expected
    assert out["info"]["truth_plant"]["modes"] == 5 and not out["info"]["truth_plant"]["given"]


@pytest.mark.parametrize(("argv", "needle"), [
    (["--method", "imsc", "--plant-modes", "0"], "--plant-modes = 0: expected an integer in [1, 12]"),
    (["--modes", "3", "--method", "lqr", "--plant-modes", "2"], "--plant-modes = 2: expected an integer in [3, 12]"),
    (["--method", "imsc", "--gains", "x.json"], "not allowed with argument"),
])
def test_loop_command_bad_input(argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    """One line on stderr naming the flag, exit 2, nothing on stdout."""
    from fsms_design.cli import main

    with pytest.raises(SystemExit) as ex:
        code = main(["loop", *argv])
        raise SystemExit(code)
    err = capsys.readouterr()
    assert ex.value.code == 2 and needle in err.err and len(err.err.strip().splitlines()) == 1 and err.out == ""
