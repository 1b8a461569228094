"""``optimize(..., servo=True)``: the joint servo's PID gains optimised together with ``K``.

The loop with explicit servo gains is the loop; the affine form of the map in the servo's gains and the
derivatives through it are checked against the map itself; the optimised loop is checked on its target, its
effort against the K-only optimum, and the realistic nonlinear simulation (with the optimised servo) against the
prediction.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.controller import ServoGains, design_servo
from fsms_design.design import load_gains
from fsms_design.design.optimize import TARGET_TOL, optimize
from fsms_design.design.optimized import recorded_servo
from fsms_design.design.servo_opt import SERVO_RANGE, servo_loop
from fsms_design.errors import InputError
from fsms_design.model import FsmsModel
from fsms_design.prediction import one_period_map, predict_loop
from fsms_design.sim import servo_rate

from .conftest import make_model, make_rig


@pytest.fixture(scope="module")
def servo_10ms():
    """unitau, n = 1, Ts = 10 ms, target 0.1, servo optimised, realistic check (and the K-only optimum beside it)."""
    model = make_model("unitau", 1)
    return optimize(model, 0.1, sample_time=1e-2, servo=True, realistic=True), optimize(model, 0.1, sample_time=1e-2)


@pytest.mark.parametrize("ts", [1e-3, 1e-2])
def test_explicit_designed_servo_is_the_default_prediction(ts: float) -> None:
    """The prediction with explicit servo gains equal to design_servo's is the default one: the same map entry by
    entry (1e-12 of its largest entry; measured: identical, the same arithmetic) and the same damping per mode."""
    model = make_model("unitau", 2)
    k = np.array([0.5, -3.0, 40.0, 0.2, -1.0, 6.0])
    sv = design_servo(model, servo_rate(model, ts)[0])
    a = predict_loop(model, k, sample_time=ts)
    b = predict_loop(model, k, sample_time=ts, servo=sv)
    assert np.max(np.abs(a.matrix.A - b.matrix.A)) <= 1e-12 * np.max(np.abs(a.matrix.A))
    for ma, mb in zip(a.modes, b.modes, strict=True):
        assert mb.damping_ratio == pytest.approx(ma.damping_ratio, abs=1e-12)
    # another servo is another loop (a 20 % stiffer proportional gain moves the first mode's damping)
    c = predict_loop(model, k, sample_time=ts, servo=sv.with_pid(1.2 * sv.kp, sv.ki, sv.kd))
    assert abs(c.modes[0].damping_ratio - a.modes[0].damping_ratio) > 1e-5


def test_map_is_affine_in_the_servo_gains_and_the_tangent_is_exact() -> None:
    """One servo sample per period: M(K, g) = M(K, g0) + Σ (g - g0)_j F_j with F independent of K (no product of
    the law's demand with a PID gain in the map), so the servo family's M at any (p, s) is the map built block by
    block (1e-11 of its largest entry: sums of products in another order, gains changed by up to 50 %); the
    tangent family at x reproduces M(x) to the same tolerance."""
    model = make_model("unitau", 1)
    from fsms_design.design.analysis import prepare
    from fsms_design.design.loop_family import loop_family, ready_family
    from fsms_design.design.options import DesignOptions

    dm = prepare(model, 0.0, DesignOptions())
    fam = ready_family(loop_family(model, FsmsModel(model.rig, 4), np.asarray(dm.Tinv), sample_time=1e-2),
                       np.array([8.0, -1.5, 12.0, -10.0]), 0.3)
    loop = servo_loop(fam, 20.0)
    assert loop.affine is not None
    x = np.r_[8.0, -1.5, 12.0, -10.0, 20.0 * np.array([0.3, -0.4, 0.25])]
    ref = one_period_map(loop.parts(x))
    fs = loop.family_at(loop.log_gains(x))
    scale = np.max(np.abs(ref))
    assert np.max(np.abs(fs.matrix(x[:4]) - ref)) <= 1e-11 * scale
    with_law, _ = loop.tangent(x)
    assert np.max(np.abs(with_law.matrix(x) - ref)) <= 1e-11 * scale


def test_servo_optimum_meets_the_target_at_no_more_effort(servo_10ms) -> None:
    """The servo+K optimum: the loop prediction built independently with the optimised servo is stable with the
    least design-mode damping on the target (2e-3, TARGET_TOL, as the K-only test); the law's effort is at most the
    K-only optimum's (more freedom; the stage falls back to it otherwise) and here below it (measured 0.53 vs 0.77
    of the start's); the servo stays within its box with K_d >= 0 and the servo alone keeps its margins."""
    res, k_only = servo_10ms
    sv = recorded_servo(res.design)
    assert isinstance(sv, ServoGains)
    again = predict_loop(make_model("unitau", 1), np.asarray(res.design.K), sample_time=1e-2, servo=sv)
    assert again.stable and again.design_zeta == pytest.approx(0.1, rel=TARGET_TOL)
    assert res.predicted_zeta == pytest.approx(again.design_zeta, rel=1e-9)
    b = res.servo
    assert b["k_only_effort_rel"] == pytest.approx(k_only.design.info["effort_rel"], rel=1e-12)
    assert b["effort_rel"] < 0.9 * b["k_only_effort_rel"]
    des = design_servo(make_model("unitau", 1), 1e-2)
    for name in ("kp", "ki", "kd"):
        ratio = (getattr(sv, name) + (des.b_v if name == "kd" else 0)) / (getattr(des, name) +
                                                                          (des.b_v if name == "kd" else 0))
        assert 1 / SERVO_RANGE * (1 - 1e-9) <= ratio <= SERVO_RANGE * (1 + 1e-9)
    assert sv.kd >= 0 and sv.kv == des.kv and sv.ka == des.ka
    assert b["alone_slowest_rate_1_s"] >= b["sigma_servo_1_s"] * (1 - TARGET_TOL)
    assert all(z > 0 for z in b["alone_zeta"]) and all(p[0] < 0 for p in b["optimised"]["rigid_joint_poles"])
    assert res.history[-1]["stage"].startswith("servo") and "servo_log_gains" in res.history[-1]


def test_realistic_loop_with_the_optimised_servo_matches_its_prediction(servo_10ms) -> None:
    """The realistic nonlinear simulation runs with the optimised servo (its info says so) and the damping fitted to
    the tip decay is the prediction's least-damped beam mode... of the design modes, mode 1, within 5 % (the
    issue's bound; measured 2.4 %: the quantisation floor and the fit over a few cycles)."""
    res, _ = servo_10ms
    real = res.realised
    assert real["status"] == "ok" and real["predicted_mode"] == 1
    assert real["zeta"] == pytest.approx(res.predicted.modes[0].damping_ratio, rel=0.05), real


def test_gains_file_round_trip_and_cli(tmp_path, capsys) -> None:
    """``tune --method optimize --servo --out``: the file carries the servo, reads back to the same ServoGains;
    ``loop --gains`` predicts the optimised loop (the file's predicted zeta, 1e-9) and ``simulate --gains`` runs it;
    ``--servo`` with another method and a malformed servo block are one line on stderr, exit 2."""
    out = tmp_path / "g.json"
    assert main(["tune", "--method", "optimize", "--zeta", "0.1", "--sample-time", "0.01", "--servo", "--json",
                 "--out", str(out)]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["servo"]["optimised"]["kp_v_per_rad"] != obj["servo"]["designed"]["kp_v_per_rad"]
    assert obj["loop_prediction"]["design_zeta"] == pytest.approx(obj["predicted_zeta"], rel=1e-9)
    sv = recorded_servo(load_gains(out))
    assert sv is not None and sv.kp == obj["servo"]["optimised"]["kp_v_per_rad"]
    assert main(["loop", "--gains", str(out), "--sample-time", "0.01", "--json"]) == 0
    loop = json.loads(capsys.readouterr().out)
    assert loop["design_zeta"] == pytest.approx(obj["predicted_zeta"], rel=1e-9)
    assert loop["info"]["servo"]["kp_v_per_rad"] == sv.kp
    # simulate --gains: the realistic loop runs with the file's servo (its prediction is the file's, 1e-9) and the
    # damping fitted to the tip decay is that prediction within 5 % (measured 2.5 %, as the realistic check)
    assert main(["simulate", "--controller", "lqr", "--gains", str(out), "--sample-time", "0.01", "--duration", "8",
                 "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["predicted"]["design_zeta"] == pytest.approx(obj["predicted_zeta"], rel=1e-9)
    assert sim["estimated_damping_ratio"] == pytest.approx(obj["predicted_zeta"], rel=0.05)
    assert main(["tune", "--zeta", "0.1", "--servo", "--method", "lqr"]) == 2
    text, err = capsys.readouterr()
    assert text == "" and len(err.splitlines()) == 1 and "--servo" in err
    bad = json.loads(out.read_text())
    bad["info"]["servo"]["gains"]["kp"] = -1.0
    out.write_text(json.dumps(bad))
    assert main(["loop", "--gains", str(out), "--sample-time", "0.01"]) == 2
    assert "info.servo.gains.kp" in capsys.readouterr().err
    del bad["info"]["servo"]["gains"]["kp"]  # a misspelt gain is refused, not ignored for a missing one's error
    bad["info"]["servo"]["gains"]["kpp"] = 23.7
    out.write_text(json.dumps(bad))
    assert main(["loop", "--gains", str(out), "--sample-time", "0.01"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "info.servo.gains.kpp = 23.7: expected one of the servo's fields" in err


def test_servo_changes_the_simulation_function_key() -> None:
    """The servo's gains are constants of the compiled sample function: explicit gains other than the designed ones
    give another structure key; none gives the key of before."""
    from fsms_design.sim import SimulationSpec
    from fsms_design.sim.run import build_loop

    model = make_model("unitau", 1)
    base = SimulationSpec(model, duration=0.1, sample_time=1e-2)
    sv = design_servo(model, 1e-2)
    other = replace(sv, kp=1.1 * sv.kp)
    keys = [build_loop(SimulationSpec(model, duration=0.1, sample_time=1e-2, servo=s)).structure_key()
            for s in (None, other)]
    assert keys[0] == build_loop(base).structure_key() and keys[0] != keys[1]
    with pytest.raises(InputError):
        SimulationSpec(model, duration=0.1, servo={"kp": 1.0})


def test_a_rig_not_in_the_repository() -> None:
    """unitau with a 0.4 kg link and a 1.0 m beam at 10 ms: the servo+K loop reaches the target (2e-3) at no more
    effort than the K-only optimum, confirmed by the independently built prediction with the optimised servo."""
    rig = make_rig("unitau").with_values(link={"mass": 0.4}, beam={"length": 1.0})
    model = FsmsModel(rig, 1)
    res = optimize(model, 0.08, sample_time=1e-2, servo=True)
    again = predict_loop(model, np.asarray(res.design.K), sample_time=1e-2, servo=recorded_servo(res.design))
    assert again.stable and again.design_zeta == pytest.approx(0.08, rel=TARGET_TOL)
    assert res.servo["effort_rel"] <= res.servo["k_only_effort_rel"] * (1 + 1e-12)


def test_library_tune_and_simulate_use_the_optimised_servo() -> None:
    """``fd.tune(model, "optimize", zeta, servo=True)``: ``fd.simulate`` of the design runs the realistic loop with
    the optimised servo (the run's info names its gains) and ``fd.predict`` predicts that loop (1e-9)."""
    import fsms_design as fd

    design = fd.tune(fd.Model(modes=1), "optimize", 0.1, sample_time=1e-2, servo=True)
    sv = recorded_servo(design.result)
    assert sv is not None
    sim = fd.simulate(design, duration=0.5)
    assert sim.result.info["servo"]["kp_v_per_rad"] == pytest.approx(sv.kp, rel=1e-15)
    assert fd.predict(design, sample_time=1e-2).design_zeta == pytest.approx(design.optimized.predicted_zeta, rel=1e-9)
    with pytest.raises(InputError):
        fd.tune(fd.Model(modes=1), "lqr", 0.1, servo=True)


def test_two_servo_samples_per_period_derivatives_and_optimum() -> None:
    """A servo at 5 ms in a 10 ms loop (m = 2): the map is a polynomial in the PID gains, so the servo family is
    rebuilt at each servo and differentiated by central differences of the map.  The tangent family reproduces the
    map at x (1e-11 relative), and its exact-formula damping gradient in the servo variables agrees with central
    differences of the damping from the map itself (step 1e-3 in u: truncation ~1e-6 of the gradient, the map's
    own differences ~1e-8; tolerance 1e-4 of the row's largest entry).  The optimum meets the target (2e-3) at no
    more effort than the K-only optimum (measured 0.54 vs 6.9 of the start's: the softer servo damps the beam)."""
    from fsms_design.design.analysis import prepare
    from fsms_design.design.loop_family import loop_family, ready_family
    from fsms_design.design.options import DesignOptions

    model = FsmsModel(make_rig("unitau").with_values(servo={"sample_time": 0.005}), 1)
    dm = prepare(model, 0.0, DesignOptions())
    p = np.array([8.0, -1.5, 12.0, -10.0])
    fam = ready_family(loop_family(model, FsmsModel(model.rig, 4), np.asarray(dm.Tinv), sample_time=1e-2), p, 0.3)
    loop = servo_loop(fam, 20.0)
    assert loop.affine is None and fam.parts.servo_steps == 2
    x = np.r_[p, 20.0 * np.array([0.2, -0.3, 0.1])]
    with_law, _ = loop.tangent(x)
    ref = one_period_map(loop.parts(x))
    assert np.max(np.abs(with_law.matrix(x) - ref)) <= 1e-11 * np.max(np.abs(ref))
    ev = with_law.evaluate(x)
    h = 1e-3
    for j in range(4, 7):
        dx = np.zeros(7)
        dx[j] = h
        up = loop.tangent(x + dx)[0].evaluate(x + dx, grad=False).zeta
        dn = loop.tangent(x - dx)[0].evaluate(x - dx, grad=False).zeta
        fd = (up - dn) / (2 * h)
        assert np.allclose(ev.zeta_grad[:, j], fd, rtol=0.0, atol=1e-4 * np.max(np.abs(fd))), (j, fd)
    res = optimize(model, 0.05, sample_time=1e-2, servo=True)
    again = predict_loop(model, np.asarray(res.design.K), sample_time=1e-2, servo=recorded_servo(res.design))
    assert again.stable and again.design_zeta == pytest.approx(0.05, rel=TARGET_TOL)
    assert res.servo["effort_rel"] <= res.servo["k_only_effort_rel"] * (1 + 1e-12)


def test_regress_rederives_the_optimised_servo(tmp_path, capsys) -> None:
    """``regress`` on a ``--servo`` gains file optimises K and the servo again on the recorded loop: same code and
    rig, so the gains, the servo's PID gains (compared as gains) and the loop modes repeat to round-off far below the
    default tolerance (SLSQP is deterministic)."""
    from fsms_design.gains import DEFAULT_RTOL

    path = tmp_path / "servo.json"
    assert main(["tune", "--method", "optimize", "--zeta", "0.1", "--sample-time", "0.01", "--servo", "--out",
                 str(path)]) == 0
    capsys.readouterr()
    assert main(["regress", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["ok"] and rep["moved"] == [] and rep["largest"]["relative"] < 1e-3 * DEFAULT_RTOL
    from fsms_design.gains import compare, read_record, rederive, rig_prediction

    rec = read_record(path)
    model, new = rederive(rec)
    rows = {r.name: r for r in compare(rec, new, rig_prediction(model, new)[1])}
    assert all(rows[f"servo {k}"].relative < 1e-3 * DEFAULT_RTOL for k in ("K_p", "K_i", "K_d"))


def test_robust_with_the_servo() -> None:
    """unitau at 10 ms, target 0.05, 3 scenarios: the servo's gains shared by every scenario plant; the worst case
    over the scenarios is on the target (2e-3), the law's effort at most the K-only robust optimum's, and the
    validation set is the K-only robust design's own (the same fresh samples: the nominal design's values repeat
    exactly), the servo design's minimum stated beside the K-only one."""
    from fsms_design.design.optimized import RobustSpec

    model = make_model("unitau", 1)
    spec = RobustSpec(scenarios=3, validation=200, seed=3)
    res = optimize(model, 0.05, sample_time=1e-2, robust=spec, servo=True)
    k_only = optimize(model, 0.05, sample_time=1e-2, robust=spec)
    rb = res.robust
    assert rb["met"] and rb["training_worst"] >= 0.05 * (1 - TARGET_TOL)
    assert res.servo["effort_rel"] <= res.servo["k_only_effort_rel"] * (1 + 1e-12)
    assert res.servo["k_only_effort_rel"] == pytest.approx(k_only.design.info["effort_rel"], rel=1e-12)
    assert rb["validation"]["nominal"]["values"] == k_only.robust["validation"]["nominal"]["values"]
    assert rb["k_only"]["validation_min"] == k_only.robust["validation"]["robust"]["min"]
    assert rb["validation"]["robust"]["stable_share"] == 1.0


def test_a_servo_optimised_at_one_rate_is_not_run_at_another(servo_10ms, tmp_path, capsys) -> None:
    """The PID gains are discrete-time gains of one servo sample time: a design whose servo was optimised at 10 ms is
    refused (one line naming the recorded rate and the flag that runs it, exit 2) by a loop at the rig's 1 ms, and
    runs at 10 ms with its own servo; the ideal loop has no servo to set."""
    import fsms_design as fd
    from fsms_design.design.optimized import loop_servo
    from fsms_design.gains import gains_record

    res, _ = servo_10ms
    model = make_model("unitau", 1)
    assert loop_servo(res.design, model, 1e-2) == recorded_servo(res.design)
    assert loop_servo(res.design, model, 1e-3, ideal=True) is None
    with pytest.raises(InputError, match=r"info\.servo\.sample_time_s = 0\.01: .*0\.001 s"):
        loop_servo(res.design, model, None)  # the rig's default, 1 ms
    design = fd.Design(res.design, fd.Model(modes=1), res)
    with pytest.raises(InputError, match="sample_time_s"):
        fd.predict(design)
    out = tmp_path / "g.json"
    out.write_text(json.dumps(gains_record(model, res.design, sample_time=1e-2)[1]))
    assert main(["loop", "--gains", str(out)]) == 2
    text, err = capsys.readouterr()
    assert text == "" and len(err.splitlines()) == 1 and "--sample-time 0.01" in err
    assert main(["loop", "--gains", str(out), "--sample-time", "0.01"]) == 0


def test_absurd_servo_gains_give_a_verdict_not_a_traceback() -> None:
    """A servo derivative gain 1e20 times the designed one (a corrupted gains file): the loop is predicted unstable
    and its JSON is valid.  Where no eigenvalue is a designed beam mode any more (seen with the optimised law of
    such a file), the design damping is NaN, null in JSON (which has no NaN), and the verdict says why, for a
    stable loop too, instead of ``min()`` of nothing raising."""
    from fsms_design.design import tune

    model = make_model("unitau", 1)
    ts = 1e-2
    sv = design_servo(model, servo_rate(model, ts)[0])
    k = tune(model, "imsc", 0.05).K
    pred = predict_loop(model, k, sample_time=ts, servo=sv.with_pid(sv.kp, sv.ki, 1e20 * max(sv.kd, 1.0)))
    assert not pred.stable and pred.verdict(0.05).status.value in ("unstable", "spillover-unstable")
    json.dumps(pred.to_json(0.05), allow_nan=False)
    base = predict_loop(model, k, sample_time=ts)
    none = replace(base, modes=tuple(m for m in base.modes if not m.designed))
    assert math.isnan(none.design_zeta)
    doc = json.loads(json.dumps(none.to_json(0.05), allow_nan=False))
    assert doc["design_zeta"] is None and doc["verdict"]["status"] == "failed"
    assert "no eigenvalue of the loop is a designed beam mode" in doc["verdict"]["reason"]
