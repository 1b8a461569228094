"""``tune --method optimize``: gains optimised over the exact prediction of the sampled loop.

The optimiser works on the one-period map written as an affine function of the gains and on
eigenvalue derivatives; both are checked against the independent pieces (the prediction built
block by block, central differences).  The claim that matters is checked in the realistic
nonlinear simulation: the damping fitted to the tip decay after a pluck is the target.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fsms_design.cli import main
from fsms_design.design import DesignOptions, load_gains
from fsms_design.design.analysis import prepare
from fsms_design.design.loop_check import realised_damping
from fsms_design.design.loop_family import fixed_poles, loop_family, ready_family
from fsms_design.design.optimize import optimize
from fsms_design.design.optimized import RobustSpec
from fsms_design.errors import InputError
from fsms_design.model import FsmsModel
from fsms_design.prediction import predict_loop

from .conftest import make_model, make_rig


def test_affine_loop_and_its_derivatives_match_the_prediction() -> None:
    """``M_0 + Σ p_i E_i`` is the one-period map of :func:`predict_loop` at an arbitrary gain (1e-12 of its largest
    entry: the same products summed in another order), and the exact damping gradient agrees with central differences.
    Step 1e-3 of the largest gain: the truncation error O(h²) is ~1e-5 of the gradient (measured: halving h changes
    the difference quotient by less), the rounding error ~1e-13 / h ~1e-11 absolute; a smaller step is worse (at
    1e-6 the rounding of the eigen-decomposition, ~1e-13 in ζ, already shows at 3e-3 relative).  Tolerance 1e-4 of
    the row's largest entry."""
    model = make_model("unitau", 1)
    dm = prepare(model, 0.0, DesignOptions())
    plant = FsmsModel(model.rig, 5)
    fam = loop_family(model, plant, np.asarray(dm.Tinv), sample_time=1e-3)
    p = np.array([8.0, -1.5, 12.0, -10.0])
    k = p @ np.asarray(dm.Tinv)
    ref = predict_loop(model, k, sample_time=1e-3, plant_modes=5)
    m_ref = ref.matrix.A
    assert np.max(np.abs(fam.matrix(p) - m_ref)) <= 1e-12 * np.max(np.abs(m_ref))
    fam = ready_family(fam, p, 0.3)
    ev = fam.evaluate(p)
    assert np.allclose(ev.zeta, [m.damping_ratio for m in ref.modes], rtol=1e-9)
    h = 1e-3 * np.max(np.abs(p))
    fd = np.zeros((ev.zeta.size, p.size))
    for j in range(p.size):
        dp = np.zeros(p.size)
        dp[j] = h
        fd[:, j] = (fam.evaluate(p + dp, False).zeta - fam.evaluate(p - dp, False).zeta) / (2 * h)
    for row in range(ev.zeta.size):
        scale = np.max(np.abs(fd[row]))
        assert np.allclose(ev.zeta_grad[row], fd[row], rtol=0.0, atol=1e-4 * scale), (row, ev.zeta_grad[row], fd[row])
    assert fixed_poles(fam, p).size > 0  # the estimator's error poles: no gain moves them


@pytest.mark.parametrize(("ts", "zeta"), [(1e-3, 0.05), (1e-2, 0.1)])
def test_realised_damping_meets_the_target_in_the_nonlinear_loop(ts: float, zeta: float) -> None:
    """unitau, Kalman filter, default truth plant, 20 mm pluck: the damping fitted to the simulated tip decay is
    within 10 % of the target and 3 % of the optimiser's prediction; the classical start misses by more (its
    prediction, which the simulation confirms, is off the target)."""
    model = make_model("unitau", 1)
    res = optimize(model, zeta, sample_time=ts, realistic=True)
    assert res.predicted_zeta == pytest.approx(zeta, rel=2e-3)
    # independently: the returned gains in the loop prediction built block by block (same defaults: truth plant,
    # Kalman filter); 2e-3 is the optimiser's acceptance of its damping constraint (TARGET_TOL)
    again = predict_loop(model, np.asarray(res.design.K), sample_time=ts, estimator="kalman")
    assert again.stable and again.design_zeta == pytest.approx(zeta, rel=2e-3)
    assert res.design.achieved_min_damping == pytest.approx(again.design_zeta, rel=1e-9)
    assert res.predicted.stable and res.design.verdict.ok, res.design.verdict
    real = res.realised
    assert real["status"] == "ok" and real["predicted_mode"] == 1
    assert real["zeta"] == pytest.approx(zeta, rel=0.10)
    assert real["zeta"] == pytest.approx(res.predicted_zeta, rel=0.03), real
    # one pole pair carries the first mode here: the linear loop's tip decay fits the named mode's damping (measured
    # within 0.2 %; 1 % for the fit over a few cycles), and no warning says otherwise
    assert res.design.info["linear_fit_zeta"] == pytest.approx(res.predicted_zeta, rel=0.01)
    assert not any("tip decay" in w for w in res.design.info["warnings"])
    start = res.start_realised
    assert abs(res.start_predicted.design_zeta / zeta - 1) > 0.04  # the classical design misses on the loop
    assert abs(start["zeta"] / zeta - 1) > abs(real["zeta"] / zeta - 1)
    # each unmodelled mode keeps 95 % of its damping without the law; every mode stable
    ol = res.design.info["open_loop_zeta"]
    assert all(m.damping_ratio >= 0.95 * ol[m.index - 1] * (1 - 1e-3) for m in res.predicted.modes if not m.designed)
    hist = res.history
    assert hist[0]["stage"] == "nominal" and hist[-1]["violation"] < 2e-3


def test_unreachable_targets_state_the_range() -> None:
    """At 10 ms the servo alone gives the first mode ζ ≈ 0.03: a target of 0.02 is below what the loop gives
    with zero vibration gain; the error states the range with numbers."""
    model = make_model("unitau", 1)
    with pytest.raises(InputError) as exc:
        optimize(model, 0.02, sample_time=1e-2)
    msg = str(exc.value)
    assert msg.startswith("zeta = 0.02: expected a target in the reachable range [0.0299")
    low = float(msg.split("[")[1].split(",")[0])
    ol = predict_loop(model, np.zeros(4), sample_time=1e-2)
    assert low == pytest.approx(ol.design_zeta, rel=1e-3)


def test_cli_optimize_json_and_gains_file(tmp_path, capsys) -> None:
    """``tune --method optimize --json --out``: the gains contract plus predicted_zeta, start, history; the file
    reads back; an unreachable target is one line on stderr and exit 2."""
    out = tmp_path / "g.json"
    code = main(["tune", "--method", "optimize", "--zeta", "0.05", "--json", "--out", str(out)])
    text, err = capsys.readouterr()
    assert code == 0 and err == ""
    obj = json.loads(text)
    assert obj["method"] == "optimize" and obj["predicted_zeta"] == pytest.approx(0.05, rel=2e-3)
    assert obj["realised_zeta"] is None and obj["start"]["method"] in ("imsc", "place", "lqr")
    assert obj["history"] and obj["loop_prediction"]["design_zeta"] == pytest.approx(0.05, rel=2e-3)
    assert load_gains(out).method == "optimize"
    # --realistic: the realised damping of both designs is written, and the optimised one is the prediction's
    # (3 %: the bound between the fitted decay and the loop prediction)
    assert main(["tune", "--method", "optimize", "--zeta", "0.1", "--sample-time", "0.01", "--realistic",
                 "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["realised_zeta"] == pytest.approx(obj["predicted_zeta"], rel=0.03)
    assert obj["realised"]["status"] == "ok" and obj["start"]["realised_zeta"] is not None
    assert obj["start"]["predicted_zeta"] > 0 and obj["validation_min_zeta"] is None and obj["robust"] is None
    assert main(["tune", "--method", "optimize", "--zeta", "0.02", "--sample-time", "0.01"]) == 2
    text, err = capsys.readouterr()
    assert text == "" and len(err.splitlines()) == 1
    assert "zeta = 0.02" in err and "reachable range [0.0299, " in err


ROBUST = RobustSpec(scenarios=6, validation=200, seed=3)


@pytest.fixture(scope="module")
def robust_result():
    """unitau at 10 ms, target 0.05, robust over 6 scenarios (small: the claim is the ordering, not the size)."""
    return optimize(make_model("unitau", 1), 0.05, sample_time=1e-2, robust=ROBUST)


def test_robust_raises_the_validation_minimum(robust_result) -> None:
    """Worst case over 6 scenarios raised to the target: on 200 fresh samples the robust design's minimum
    design-mode damping is at or above the nominal optimised design's (strictly here: measured 0.0456 vs 0.0418)."""
    res = robust_result
    rb = res.robust
    assert rb["met"] and rb["training_worst"] >= 0.05 * (1 - 2e-3) > rb["training_worst_nominal_design"]
    val = rb["validation"]
    assert len(val["robust"]["values"]) == 200
    assert val["robust"]["min"] > val["nominal"]["min"], val
    assert res.to_json()["validation_min_zeta"] == val["robust"]["min"]
    assert len(val["nominal"]["values"]) == 200 and val["robust"]["stable_share"] == 1.0


def test_seeded_results_repeat(robust_result) -> None:
    """Same seed, same everything: the scenarios, the validation samples, the optimiser's path and the gains are
    bit-identical (no hidden global RNG); the realistic simulation's noise is seeded too."""
    model = make_model("unitau", 1)
    again = optimize(model, 0.05, sample_time=1e-2, robust=ROBUST)
    assert np.array_equal(again.design.K, robust_result.design.K)
    a, b = again.robust["validation"], robust_result.robust["validation"]
    assert a["robust"]["values"] == b["robust"]["values"] and a["nominal"]["values"] == b["nominal"]["values"]
    assert [h["objective"] for h in again.history] == [h["objective"] for h in robust_result.history]
    k = np.asarray(robust_result.design.K)
    r1, r2 = (realised_damping(model, k, robust_result.predicted, seed=7) for _ in range(2))
    assert r1["zeta"] == r2["zeta"] and r1["omega_d_rad_s"] == r2["omega_d_rad_s"]


def test_a_rig_not_in_the_repository() -> None:
    """unitau with a 0.4 kg link and a 1.0 m beam at 10 ms: the optimised loop reaches the target in the realistic
    nonlinear simulation (10 % of the target, 3 % of the prediction)."""
    rig = make_rig("unitau").with_values(link={"mass": 0.4}, beam={"length": 1.0})
    model = FsmsModel(rig, 1)
    res = optimize(model, 0.08, sample_time=1e-2, realistic=True)
    assert res.predicted_zeta == pytest.approx(0.08, rel=2e-3)
    assert res.realised["zeta"] == pytest.approx(0.08, rel=0.10)
    assert res.realised["zeta"] == pytest.approx(res.predicted_zeta, rel=0.03), res.realised


def test_optimised_tuning_study_at_tiny_size(tmp_path) -> None:
    """The study at one sample time and target (10 ms, ζ = 0.05) and a 2-scenario robust design: the optimised row's
    prediction is the target and the realised damping within the issue's bounds; the classical start misses on the
    loop (its prediction 23 % high, measured) and the simulation confirms its prediction (3 %), so the miss is the
    loop's, not the fit's; the matched classical design is on the target (Brent to 1e-7 in the design target, so
    1e-4 in the loop damping); the robust row's validation minimum is at or above the nominal design's."""
    from .test_studies_kinds import _run, _table

    run = _run(tmp_path, "optimised-tuning", 'sample_times_s = [0.01]\ntargets = [0.05]\nlow_multiples = []\n'
               'robust_sample_times_s = [0.01]\nscenarios = 2\nvalidation = 200')
    rows = {r["design"]: r for r in _table(run, "designs")}
    opt, start, matched = rows["optimised"], rows["classical start"], rows["classical, matched on the loop"]
    assert opt["ζ predicted"] == pytest.approx(0.05, rel=2e-3)
    assert abs(opt["realised vs target"]) <= 0.10 and abs(opt["realised vs predicted"]) <= 0.03
    assert abs(start["ζ predicted"] / 0.05 - 1) > 0.1 and abs(start["realised vs predicted"]) <= 0.03
    assert abs(opt["realised vs target"]) < abs(start["realised vs target"])
    # at 10 ms one pole pair carries the first mode: the decay fit of the linear loop's own response is the named
    # mode's damping (measured 0.1 %; 1 % allows the fit's few cycles and the other modes' residue)
    assert opt["ζ fitted, linear loop"] == pytest.approx(opt["ζ predicted"], rel=0.01)
    assert matched["method"] == start["method"] and matched["ζ predicted"] == pytest.approx(0.05, rel=1e-4)
    data = run.result.data["unitau/Ts=10ms/zeta=0.05"]
    again = predict_loop(make_model("unitau", 1), np.asarray(data["optimised"]["K"]), sample_time=0.01)
    assert again.design_zeta == pytest.approx(opt["ζ predicted"], rel=1e-9)
    rob = {r["design"]: r for r in _table(run, "robust")}
    assert rob["robust"]["validation samples"] == 200
    assert rob["robust"]["validation min"] >= rob["nominal optimised"]["validation min"]


def test_slow_sampling_design_is_confirmed_by_the_loop_prediction() -> None:
    """At 32 ms the capped servo (9.4 rad/s) and the first beam mode share the beam and the naming of "mode 1"
    switches near the optimum; the named mode's damping is not what the tip shows, so the prediction is the linear
    loop's tip fit.  At 1.5 ζ(K = 0) no design found shows it at the tip (the fits found: 0.29-0.43, and a fit
    of one pair measures at most 0.439): the result says target missed, with the numbers."""
    model = make_model("unitau", 1)
    low = predict_loop(model, np.zeros(4), sample_time=0.032).design_zeta
    res = optimize(model, 1.5 * low, sample_time=0.032)
    info = res.design.info
    again = predict_loop(model, np.asarray(res.design.K), sample_time=0.032)
    assert again.stable and info["prediction_basis"] == "tip decay"
    # the tip fit of that linear loop (the same fit as the simulation's) shows the mixture of the two pairs sharing
    # the beam, well below the named mode's damping (measured 0.426 against 0.514): the result says so
    fit = info["linear_fit_zeta"]
    assert fit is not None and fit < 0.9 * again.design_zeta and res.predicted_zeta == fit
    assert any(w.startswith("loop prediction: the tip decay of the linear loop") for w in info["warnings"])
    assert any("tip decay off the target" in w and "0.439" in w for w in info["warnings"])
    assert not res.design.target_met and res.design.verdict.status.value == "target-missed"


def test_slow_sampling_tip_decay_is_the_target() -> None:
    """32 ms, target 0.40 (inside [ζ(K = 0), 2 ζ(K = 0)] = [0.343, 0.685]): the design is searched until the linear
    loop's tip fit is the target (2 %, TIP_TOL; the named mode's damping is then ~0.52), and the realistic nonlinear
    simulation after a 20 mm pluck follows that fit (10 % of the target, 3 % of the prediction)."""
    model = make_model("unitau", 1)
    res = optimize(model, 0.40, sample_time=0.032, realistic=True)
    info = res.design.info
    assert info["prediction_basis"] == "tip decay"
    assert res.predicted_zeta == pytest.approx(0.40, rel=0.02) and res.design.target_met, info["warnings"]
    assert res.predicted.design_zeta > 1.1 * 0.40  # the named mode is not what the tip shows
    real = res.realised
    assert real["status"] == "ok" and real["zeta"] == pytest.approx(0.40, rel=0.10)
    assert real["zeta"] == pytest.approx(res.predicted_zeta, rel=0.03), real


def test_linear_pluck_response_is_the_small_pluck_simulation() -> None:
    """The linear loop released as the simulator releases a pluck (chain settled, estimator at the first reading) is
    the simulated tip of a rig without noise and with 24-bit converters at a 2 mm pluck (small: the nonlinearity is
    the joint's cos q_r).  Measured within 0.11 % of the pluck on the optimised ζ = 0.2 at 1 ms; 0.5 % allowed."""
    from fsms_design.controller import LinearLaw
    from fsms_design.design.loop_check import pluck_response
    from fsms_design.design.loop_family import loop_parts
    from fsms_design.plant import DisturbanceSpec
    from fsms_design.sim import SimulationSpec, simulate

    quiet = {"pot_noise": 0.0, "tach_noise": 0.0, "strain_noise": 0.0, "accel_noise": 0.0, "adc_bits": 24,
             "dac_bits": 24}
    k = np.asarray(optimize(make_model("unitau", 1), 0.2, sample_time=1e-3).design.K)
    model = FsmsModel(make_rig("unitau").with_values(sensors=quiet), 1)  # the loop the simulation runs
    plant = FsmsModel(model.rig, predict_loop(model, k, sample_time=1e-3).plant_modes)
    r = simulate(SimulationSpec(model, LinearLaw(k, np.zeros(4)), sample_time=1e-3, duration=2.0,
                                disturbance=DisturbanceSpec("pluck", 0.002), plant_modes=plant.n))
    tip = pluck_response(loop_parts(model, plant, k, sample_time=1e-3), plant, r.n_time, 0.002)
    assert np.max(np.abs(r.column("tip_deflection") - tip)) <= 0.005 * 0.002


def test_optimised_peak_acceleration_is_below_the_matched_classical() -> None:
    """10 ms, ζ = 0.05: the peak joint acceleration per mm of the optimised loop after a pluck is below that of the
    classical start's method retuned until its loop prediction is the target (measured 0.0654 against lqr's 0.0682;
    before the peak stage the least-‖p‖ design had 0.0721, +5.8 %)."""
    from fsms_design.design.loop_family import map_peak_accel
    from fsms_design.studies.kinds.optimised_tuning import matched_classical

    model = make_model("unitau", 1)
    res = optimize(model, 0.05, sample_time=1e-2)
    ours = map_peak_accel(res.predicted.matrix.A, FsmsModel(model.rig, res.predicted.plant_modes))
    matched = matched_classical(model, res.start.method, 0.05, 1e-2, "kalman", 0)
    assert matched["found"] and matched["predicted_zeta"] == pytest.approx(0.05, rel=1e-4)
    assert ours < matched["loop_peak_accel_per_mm"]
    assert res.predicted_zeta == pytest.approx(0.05, rel=2e-3) and res.history[-1]["stage"] == "peak"


def test_regress_rederives_an_optimised_gains_file(tmp_path, capsys) -> None:
    """``regress`` on a ``tune --method optimize --sample-time 0.01 --out`` file optimises again on the recorded loop
    (10 ms, Kalman, truth plant): same code and rig, so the gains, the poles and the loop modes (compared at the
    recorded 10 ms, not the rig's 1 ms) repeat to round-off far below the default tolerance (SLSQP is
    deterministic)."""
    from fsms_design.gains import DEFAULT_RTOL

    path = tmp_path / "opt.json"
    assert main(["tune", "--method", "optimize", "--zeta", "0.05", "--sample-time", "0.01", "--out", str(path),
                 "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["loop_prediction"]["sample_time_s"] == 0.01 and rec["predicted_zeta"] == pytest.approx(0.05, rel=2e-3)
    assert "rig" in rec and "code_version" in rec
    assert main(["regress", str(path), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["ok"] and rep["moved"] == [] and rep["largest"]["relative"] < 1e-3 * DEFAULT_RTOL


def test_an_unstable_loop_prediction_is_warned_with_the_tip_basis() -> None:
    """With the tip-decay basis the named mode's target-missed is moot (the fit is what is compared), but an unstable
    loop prediction must still be a warning: the design's verdict is not ``ok`` for a loop that diverges."""
    from fsms_design.design import tune
    from fsms_design.design.optimize import _warnings

    model = make_model("unitau", 1)
    k = np.asarray(tune(model, "lqr", 0.1).K)
    bad = predict_loop(model, 1e3 * k, sample_time=0.01)  # a thousand times the gain: the sampled loop diverges
    assert not bad.stable
    tip = {"met": True, "reason": ""}
    assert any("loop prediction: unstable" in w for w in _warnings(bad, 0.1, None, None, tip))
    good = predict_loop(model, k, sample_time=0.01)
    assert good.stable and not any("unstable" in w for w in _warnings(good, 0.1, None, None, tip))


def test_the_effort_findings_reason_names_the_stage_that_set_the_design() -> None:
    """Why the optimised design needs more peak acceleration than the matched classical one: the reason must say
    what happened, not a fixed text: a kept peak stage, the tip-decay search (no peak stage), or no lower peak."""
    from fsms_design.studies.kinds.optimised_tuning import _why_more

    matched = {"mode_zeta": [0.05, 0.01], "design_modes": 1, "realised_zeta": 0.05}
    case = {"matched": matched, "zero_gain_mode_zeta": [0.001, 0.01]}  # mode 2 keeps all of its damping

    def why(**opt: object) -> str:
        return _why_more({**case, "optimised": {"prediction_basis": "design mode", "realised_zeta": 0.05, **opt}})

    assert "found no lower peak" in why(peak_stage_kept=False)
    assert "lowered" in why(peak_stage_kept=True) and "found no lower peak" not in why(peak_stage_kept=True)
    assert "tip-decay search" in why(prediction_basis="tip decay", realised_zeta=None)
