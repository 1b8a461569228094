"""The closed-loop study kinds at tiny size: each asserts physics the study could get wrong.

Every study runs through :func:`fsms_design.studies.run_study` from a study file written here
(non-preset rigs where the kind allows it), so the planning, the cases and the assembly are
exercised together; the numbers checked come from the assembled result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fsms_design.controller import law_from_design
from fsms_design.design import tune
from fsms_design.model import FsmsModel
from fsms_design.plant import DisturbanceSpec, truth_plant_modes
from fsms_design.sim import SimulationSpec, simulate
from fsms_design.status import Status
from fsms_design.studies import load_study, run_study
from fsms_design.studies.kinds.eq28_drift import predicted_drift_rate
from fsms_design.studies.kinds.robustness import sensitivity

from .conftest import make_rig
from .test_studies import _inline

DEG = 180.0 / np.pi


def _run(tmp_path: Path, kind: str, body: str):
    path = tmp_path / f"{kind}.toml"
    path.write_text(f'[study]\nname = "{kind}"\nkind = "{kind}"\n{body}\n')
    run = run_study(load_study(path))
    assert run.ok, (run.error, [(o.key, o.error) for o in run.outcomes.failed])
    return run


def _table(run, name: str):
    t = next(t for t in run.result.tables if t.name == name)
    return [dict(zip(t.columns, r, strict=True)) for r in t.rows]


# --------------------------------------------------------------------------- eq28-drift
def test_literal_eq28_momentum_balance_holds_exactly() -> None:
    """Ideal loop, literal Eq. 28 on a non-preset rig with two modes: d/dt(cos q_r dq_r) = φ^T(G_D dq_f +
    G_P q_f)/(c|φ|²) integrates to cos q_r dq_r = φ^T G_D (q_f − q_f0)/(c|φ|²) (IMSC keeps the frequencies, so
    G_P = 0) at every sample. CVODES runs at rtol 1e-10, so 1e-6 of the drift rate is ample."""
    model = FsmsModel(make_rig("stiff"), 2)
    d = tune(model, "imsc", 0.05)
    assert np.max(np.abs(d.G_P)) <= 1e-9 * np.max(np.abs(d.G_D))
    res = simulate(SimulationSpec(model, law_from_design(d, "eq28", model=model), ideal=True,
                                  disturbance=DisturbanceSpec("pluck", 0.01), duration=1.0,
                                  plant_modes=model.n))  # the balance of the law's own model
    q_f = np.column_stack([res.column("q_f1"), res.column("q_f2")])
    lhs = np.cos(res.column("q_r")) * res.column("dq_r")
    tip = model.tip
    rhs = (q_f - q_f[0]) @ d.G_D.T @ tip / (model.coupling * float(tip @ tip))
    rate = predicted_drift_rate(model, d.G_P, d.G_D, q_f[0])
    assert abs(rate) > 0
    np.testing.assert_allclose(lhs, rhs, atol=1e-6 * abs(rate))


def test_eq28_drift_study_singular_vs_home(tmp_path: Path) -> None:
    """The literal law ends SINGULAR (a result) after drifting at the predicted rate; the regulated law and
    MPC bring the joint home."""
    run = _run(tmp_path, "eq28-drift", 'rigs = ["stiff"]\nduration_s = 6.0\nloops = ["ideal"]\n'
               f'pluck_mm = 5.0\n{_inline("stiff")}')
    rows = {r["law"]: r for r in _table(run, "runs")}
    lit, reg, mpc = rows["literal Eq. 28"], rows["Eq. 28 + joint regulation"], rows["MPC (joint limits)"]
    assert lit["status"] == Status.SINGULAR.value and lit["end time"] < 6.0
    # the median over the second half of the run still carries the decaying beam term φ^T G_D q_f(t):
    # with ζ = 0.05 at 38 rad/s it is below e^{-ζω t} ~ 1e-2 of the rate by then, so 2 %
    assert lit["drift rate"] == pytest.approx(lit["predicted drift rate"], rel=0.02)
    assert abs(lit["peak |q_r|"]) > 80.0  # ran into the ±87° singular band
    for r in (reg, mpc):
        assert r["status"] == "ok" and r["end time"] == pytest.approx(6.0)
        assert r["final |q_r|"] < 0.05 * r["peak |q_r|"]  # back home
        assert abs(r["drift rate"]) < 0.01 * abs(lit["drift rate"])
        assert r["predicted drift rate"] is None
    for r in rows.values():
        assert r["plant modes"] >= 1 + 3  # every law ran on the default truth plant (n = 1)
    assert mpc["MPC fallbacks"] == 0


# --------------------------------------------------------------------------- method-comparison
def test_method_comparison_spillover_in_the_sampled_loop_on_the_truth_plant(tmp_path: Path) -> None:
    """unitau, target ζ = 0.05, IMSC and placement for n = 1..3 through the rig's sensors (issue 11).

    The paper's one-gauge estimator keeps IMSC's unmodelled mode 2 stable (the issue measured ζ₂ ≈ +0.006
    with an ideal servo; here the PID servo's joint motion damps it further) while the estimator costs
    mode 1 some of its target; every plant has ``P >= n + 3`` modes; the servo-held loop (K = 0) is the same
    for every design.  Each design's least-damped mode, simulated in the realistic loop, decays or grows at
    the predicted rate: the prediction leaves out only the noise and the converters' rounding, whose
    scatter over noise seeds is 7 % rms for one run (module constants), so the mean of three seeds is held to
    10 % (2.5 standard errors).  n = 3 placement with the least-squares estimator drives plant mode 3
    unstable: the loop says so, and the nonlinear response grows at the predicted rate (0.2 % over six seeds)."""
    run = _run(tmp_path, "method-comparison", 'rigs = ["unitau"]\nmax_modes = 3\nmethods = ["imsc", "place"]\n'
               'estimators = ["static", "least-squares"]\nresponse_s = 1.5\nresponse_seeds = 3')
    loops = _table(run, "loops")
    assert {(r["n"], r["estimator"]) for r in loops} == {(1, "static"), (1, "least-squares"), (2, "least-squares"),
                                                          (3, "least-squares")}  # static: one mode only
    for r in loops:
        assert r["plant modes"] >= r["n"] + 3
    spill = _table(run, "spillover")
    held = {(r["n"], r["mode"]): r["ζ servo-held"] for r in spill}
    for r in spill:
        assert r["ζ servo-held"] == pytest.approx(held[(r["n"], r["mode"])], rel=1e-9)  # K = 0: the law's out
    static = {r["mode"]: r for r in spill if r["n"] == 1 and r["method"] == "imsc" and r["estimator"] == "static"}
    assert static[2]["modelled"] == "no" and static[2]["ζ closed loop"] > 0.0
    assert static[2]["spillover"] in ("no", "damping lost")
    # the law damps mode 1 well beyond the servo-held loop, short of the target (sampling, estimator lag)
    assert 5 * static[1]["ζ servo-held"] < static[1]["ζ closed loop"] < 0.05
    by = {(r["n"], r["method"]): r for r in _table(run, "responses")}
    for r in by.values():
        assert r["σ realised"] == pytest.approx(r["σ predicted"], rel=0.10)
        assert r["seeds"] == 3 and r["σ standard error"] < 0.05 * abs(r["σ predicted"])
    grow = by[(3, "place")]
    assert grow["ζ predicted"] < 0.0 and grow["σ realised"] > 0.0
    assert next(r for r in loops if r["n"] == 3 and r["method"] == "place")["verdict"] == Status.UNSTABLE.value
    assert {f.family for f in run.result.figures} == {"pole_map", "spillover", "responses"}


# --------------------------------------------------------------------------- damping-sweep
def test_damping_sweep_linear_ideal_realistic(tmp_path: Path) -> None:
    """Pole placement realises the target exactly in the linear column; the ideal nonlinear loop agrees to the
    accuracy of the decay fit (the nonlinear terms are O(q_r²) ~ 1e-3 here); the realistic loop loses a little
    to the servo's lag (≤ 5 %); the LMI design is at least as damped as asked; the realistic joint swing is
    the linear prediction to within the servo's tracking error (10 %)."""
    run = _run(tmp_path, "damping-sweep", f'rigs = ["stiff"]\nmodes = 1\nmethods = ["place", "lmi"]\n'
               f'targets = [0.05]\nmax_duration_s = 6.0\nresponse_target = 0.05\n{_inline("stiff")}')
    rows = {r["method"]: r for r in _table(run, "sweep")}
    place, lmi = rows["place"], rows["lmi"]
    assert place["linear ζ_1"] == pytest.approx(0.05, rel=1e-9)
    assert place["ideal ζ"] == pytest.approx(place["linear ζ_1"], rel=0.02)
    assert place["realistic ζ"] == pytest.approx(place["linear ζ_1"], rel=0.05)
    assert lmi["linear least ζ"] >= 0.05
    for r in rows.values():
        assert r["plant modes"] >= 1 + 3  # the default truth plant: at least n + 3 modes
        assert r["realistic status"] == "ok"
        assert r["realistic peak |q_r|"] == pytest.approx(r["linear peak |q_r|"], rel=0.10)
    # one target: no root locus over the targets (it needs two), the Bode plot and the tip response are there
    assert {f.family for f in run.result.figures} == {"realised_damping", "costs", "responses", "bode",
                                                      "tip_response"}
    margins = {r["method"]: r for r in _table(run, "margins")}
    assert set(margins) == {"place", "lmi"}
    for r in margins.values():  # a stable loop of a double integrator with lead: a positive phase margin
        assert 0.0 < r["phase margin"] < 180.0 and r["gain crossover ω"] > 0.0
    note = [f for f in run.result.findings if "loop at the plant input" in f.text]
    assert len(note) == 1 and note[0].status is None  # an observation, not a claim
    least = min(margins.values(), key=lambda r: r["phase margin"])
    assert f"phase margin {least['phase margin']:.3g} deg (least: {least['method']}" in note[0].text


# --------------------------------------------------------------------------- mpc-vs-linear
def test_mpc_keeps_the_joint_limit_where_the_lqr_does_not(tmp_path: Path) -> None:
    """A 60 mm pluck with a 0.05 rad joint limit: the saturated LQR of the same weights swings the joint past
    the limit, the MPC keeps it within 1 % (soft constraint, exact penalty) with no fallback."""
    run = _run(tmp_path, "mpc-vs-linear", 'modes = 1\nplucks_mm = [60.0]\nlaws = ["mpc", "lqr"]\n'
               'duration_s = 3.0\njoint_limit_rad = 0.05\nhorizon = 30')
    rows = {r["law"]: r for r in _table(run, "runs")}
    mpc, lqr = rows["MPC"], rows["saturated LQR (MPC weights)"]
    assert lqr["peak |q_r| / limit"] > 1.2
    assert mpc["peak |q_r| / limit"] <= 1.01
    assert mpc["MPC fallbacks"] == 0 and mpc["status"] == "ok"
    assert mpc["peak voltage"] <= 24.0 * 1.01
    assert mpc["ζ estimated"] > 0.02  # still damping the beam (open loop 0.0064)
    assert mpc["solve median"] is not None and lqr["solve median"] is None
    assert mpc["plant modes"] == lqr["plant modes"] >= 1 + 3  # both on the default truth plant


# --------------------------------------------------------------------------- sampling-servo
def test_sampling_servo_against_the_servo_loop_model(tmp_path: Path) -> None:
    """At 1 ms the realised damping matches the exact linear prediction of the sampled loop on the truth plant
    (noise, the quantisers and the fit: 3 %), open and closed loop, for each servo bandwidth, and the continuous
    servo-loop model of the design model less closely (it leaves out the unmodelled modes, filters and the
    estimator: 8 %); a soft servo damps the open loop more; the bandwidth in use is min(requested, 0.3/Ts)."""
    run = _run(tmp_path, "sampling-servo", 'sample_times_s = [0.001, 0.005]\nestimators = ["kalman"]\n'
               'servo_bandwidths = [30.0, 100.0]\nduration_s = 10.0')
    rows = _table(run, "runs")
    servo = [r for r in rows if r["experiment"] == "servo"]
    for r in servo:
        assert r["ζ realised"] == pytest.approx(r["ζ loop prediction"], rel=0.03)
        assert r["ζ realised"] == pytest.approx(r["ζ servo-loop model"], rel=0.08)
    opens = {r["servo bandwidth requested"]: r["ζ realised"] for r in servo if r["law"] == "open"}
    assert opens[30.0] > 2 * opens[100.0]
    rig = load_study(tmp_path / "sampling-servo.toml").rig("unitau")
    for r in rows:
        if r["experiment"] == "sampling":
            assert r["servo bandwidth in use"] == pytest.approx(min(100.0, 0.3 / (1e-3 * r["Ts"])), rel=1e-12)
        # the truth plant of each run: every beam mode below its Nyquist frequency, at least n + 3 (n = 1)
        assert r["plant modes"] == truth_plant_modes(rig, 1, 1e-3 * r["Ts"]).modes >= 4


# --------------------------------------------------------------------------- robustness
def test_robustness_study_batches_and_sensitivity(tmp_path: Path) -> None:
    """Batches add up to the requested samples; the table percentiles are those of the data; with only the
    payload spread, the sensitivity of ζ to the payload is the only non-zero slope (others have no spread)
    and it matches the finite difference of the nominal design.  The sampled loop runs on the truth plant
    (``P >= n + 3``) and its realistic-loop checks decay at the predicted rate."""
    body = ('rigs = ["stiff"]\nmodes = 1\nmethods = ["place"]\nsamples = 7\nbatch = 3\nchecks = 3\n'
            f'[study.spreads]\n"link.mass" = 0.2\n{_inline("stiff")}')
    run = _run(tmp_path, "robustness", body)
    assert len(run.outcomes) == 1 + 3
    dist = {r["loop"]: r for r in _table(run, "distribution")}
    assert dist["ideal servo"]["samples"] == 7 and dist["servo loop"]["fraction stable"] == 1.0
    rig = load_study(tmp_path / "robustness.toml").rig("stiff")
    k = tune(FsmsModel(rig, 1), "place", 0.05).K
    from fsms_design.robustness import evaluate, perturbed_rig

    servo_model = FsmsModel(rig, 1)
    from fsms_design.controller import design_servo

    sv = design_servo(servo_model, rig.control.sample_time)
    z = [evaluate(FsmsModel(perturbed_rig(rig, ("link.mass",), (f,)), 1), k, sv)["zeta_servo"] for f in (0.99, 1.01)]
    slope = (z[1] - z[0]) / 0.02
    sens = _table(run, "sensitivity")
    assert len(sens) == 1 and sens[0]["parameter"] == "link.mass"
    # a straight-line fit over ±20 % against the central difference: the curvature of ζ(m) over the range, ~10 %
    assert sens[0]["dζ per 100 %"] == pytest.approx(slope, rel=0.1)
    f = np.linspace(0.8, 1.2, 9)[:, None]
    assert sensitivity(f, 0.3 + 2.0 * (f[:, 0] - 1))[0] == pytest.approx(2.0, rel=1e-12)
    # the sampled loop on the truth plant: the nominal value is the library's loop prediction of the same gains
    from fsms_design.prediction import predict_loop

    pred = predict_loop(FsmsModel(rig, 1), k)
    loop = dist["sampled loop"]
    assert loop["plant modes"] == pred.plant_modes >= 1 + 3 and dist["servo loop"]["plant modes"] == 1
    # two assemblies of one eigenvalue problem (LoopPredictor and SimulationSpec -> predict): round-off
    assert loop["nominal ζ"] == pytest.approx(pred.least_damped_zeta, rel=1e-9)
    assert dist["sampled loop, modelled modes"]["nominal ζ"] == pytest.approx(pred.design_zeta, rel=1e-9)
    assert loop["min"] <= loop["P5"] <= loop["P50"] <= dist["sampled loop, modelled modes"]["P50"]
    checks = _table(run, "checks")
    assert len(checks) == 3 and len({r["sample"] for r in checks}) == 3  # one per batch (3 over 3), one design
    for r in checks:
        assert r["plant modes"] == pred.plant_modes
        # the realistic loop on the sampled truth plant decays at the predicted rate of its least-damped mode:
        # within 10 % or 3 standard errors of the two-seed mean (the noise scatter, method-comparison)
        assert abs(r["σ realised"] - r["σ predicted"]) <= max(0.10 * abs(r["σ predicted"]),
                                                               3.0 * r["σ standard error"])


# --------------------------------------------------------------------------- paper reproduction
def test_paper_reproduction_closed_loop(tmp_path: Path) -> None:
    """Figs. 4–7 in the realistic loop of the default rig: the open loop keeps about its configured damping
    (the stiff servo adds a little: +10 % measured with its poles placed armature included, 15 % allowed), the
    0.02 law realises 0.02 less the servo's lag (5 %), and the vibration is gone in well under half the
    open-loop time (the paper: 'half the time')."""
    run = _run(tmp_path, "paper-reproduction", 'rigs = ["unitau"]\nmodes = 1\nduration_s = 5.0\ndt_s = 0.01\n'
               'closed_loop_duration_s = 30.0')
    obs = {r["quantity"]: r["unitau"] for r in _table(run, "observations")}
    assert obs["ζ identified from the open-loop doublet response"] == pytest.approx(0.0064, rel=0.15)
    # the realised damping is the exact sampled-loop prediction's (noise, quantisers, the nonlinear plant and
    # the fit: 3 %); that prediction is 0.02 less what the servo's lag, the estimator and the unmodelled modes
    # of the truth plant take (measured −5 %, 10 % allowed)
    zeta_cl, zeta_pred = obs["ζ identified from the closed-loop response"], obs[
        "ζ of the closed loop, exact sampled-loop prediction"]
    assert zeta_cl == pytest.approx(zeta_pred, rel=0.03)
    assert zeta_pred == pytest.approx(0.02, rel=0.10) and zeta_pred < 0.02
    assert obs["closed-loop / open-loop decay time, realistic loop"] < 0.5
    assert obs["time of 1000 controller samples"] == pytest.approx(1.0)
    assert obs["truth plant of the realistic loop"] >= 1 + 3
    assert {f.name for f in run.result.figures if f.family == "closed_loop"} == {"closed_loop_unitau"}
