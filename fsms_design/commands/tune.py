"""``fsms-design tune``: gains for a target damping ratio, by IMSC, pole placement, LQR, LMIs, or optimised
over the rig's sampled loop (``--method optimize``)."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from ..checks import check_angle, check_zeta
from ..cli import add_common, add_modes, rig_from_args
from ..design import OPTIMIZE, TUNE_METHODS, DesignOptions, DesignResult, tune
from ..design.optimize import optimize
from ..design.optimized import MAX_SCENARIOS, MAX_VALIDATION, OptimizedDesign, RobustSpec
from ..design.servo_opt import SERVO_RANGE
from ..errors import InputError
from ..estimator import ESTIMATORS
from ..gains import gains_record
from ..gains import rig_prediction as rig_prediction  # where it was
from ..io import dumps, write_json_atomic
from ..model import FsmsModel, state_names
from ..prediction import LoopPrediction


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="gains for a target damping ratio (imsc, place, lqr, lmi, optimize)",
                       description="Synthesise the feedback u = ddq_r = -K x (and the paper's G_P, G_D) that "
                                   "damps the beam to a target ratio; report the realised closed loop.")
    add_common(p)
    add_modes(p)
    p.add_argument("--zeta", type=float, required=True, help="target damping ratio of the beam modes, in (0, 1)")
    p.add_argument("--method", choices=TUNE_METHODS, required=True,
                   help="design method (optimize: the gains optimised over the sampled loop's exact prediction)")
    p.add_argument("--angle", type=float, default=0.0, metavar="RAD", help="joint angle q_r0 [rad]")
    p.add_argument("--out", default=None, metavar="FILE", help="write the gains (the --json object) to FILE")
    o = p.add_argument_group("optimize")
    o.add_argument("--sample-time", type=float, default=None, metavar="TS",
                   help="controller sample time of the loop optimised for [s] (default control.sample_time)")
    o.add_argument("--estimator", choices=ESTIMATORS, default="kalman", help="estimator of the loop (default kalman)")
    o.add_argument("--realistic", action="store_true",
                   help="also simulate the design and its classical start in the realistic nonlinear loop and fit "
                        "the damping (realised_zeta)")
    o.add_argument("--robust", action="store_true",
                   help="raise the worst case over scenario plants of the robustness uncertainty to the target; "
                        "report the minimum on a fresh validation set beside the nominal design's")
    o.add_argument("--scenarios", type=int, default=RobustSpec.scenarios,
                   help=f"--robust: training scenarios (1..{MAX_SCENARIOS}, default {RobustSpec.scenarios})")
    o.add_argument("--validation", type=int, default=RobustSpec.validation,
                   help=f"--robust: validation samples (200..{MAX_VALIDATION}, default {RobustSpec.validation})")
    o.add_argument("--servo", action="store_true",
                   help=f"optimise the joint servo's PID gains (Kp, Ki, Kd, each within {SERVO_RANGE:g}x of the "
                        "designed ones) together with K; the gains file carries them and simulate/loop --gains use "
                        "them")
    o.add_argument("--seed", type=int, default=0, help="seed of the scenarios and of the simulation's noise")
    p.set_defaults(func=run)


def design_from_flags(model: FsmsModel, gains: str | None, method: str, zeta: float) -> DesignResult:
    """The gains of ``--gains FILE`` (for the model's mode count), else a ``method`` design for ``zeta``."""
    if gains is None:
        return tune(model, method, zeta)
    from ..design import load_gains
    from ..design.optimized import recorded_servo

    res = load_gains(gains)
    if res.n != model.n:
        raise InputError("--gains", gains, f"gains for {model.n} mode(s), not {res.n} (use --modes {res.n})")
    try:
        recorded_servo(res)  # a malformed servo block: refused here, naming the file
    except InputError as exc:
        raise InputError(f"--gains = {gains!r}: {exc}") from None
    return res


def _optimize(model: FsmsModel, zeta: float, angle: float, args: argparse.Namespace) -> OptimizedDesign:
    """``--method optimize`` with its flags (checked here, so an error names the flag)."""
    from ..checks import SAMPLE_TIME, check_value

    ts = None if args.sample_time is None else check_value("--sample-time", args.sample_time, SAMPLE_TIME)
    robust = None
    if args.robust:
        for flag, lo, hi in (("scenarios", 1, MAX_SCENARIOS), ("validation", 200, MAX_VALIDATION)):
            v = getattr(args, flag)
            if not lo <= v <= hi:
                raise InputError(f"--{flag}", v, f"an integer in [{lo}, {hi}]")
        if args.seed < 0:
            raise InputError("--seed", args.seed, "an integer >= 0")
        robust = RobustSpec(scenarios=args.scenarios, validation=args.validation, seed=args.seed)
    return optimize(model, zeta, q_r0=angle, sample_time=ts, estimator=args.estimator, robust=robust,
                    realistic=args.realistic, seed=max(0, args.seed), servo=args.servo)


def run(args: argparse.Namespace) -> int:
    zeta = check_zeta(args.zeta, "--zeta")
    angle = check_angle(args.angle, DesignOptions().min_cos_angle, "--angle")
    rig = rig_from_args(args)
    model = FsmsModel(rig)
    opt = None
    if args.method == OPTIMIZE:
        opt = _optimize(model, zeta, angle, args)
        res = opt.design
    else:
        _optimize_flags_unused(args)
        res = tune(model, args.method, zeta, angle)
    # the design, its loop prediction, the rig and the code version (optimize: plus its own loop facts)
    pred, obj = gains_record(model, res, sample_time=args.sample_time, estimator=args.estimator,
                             base=None if opt is None else opt.to_json())
    if args.out:
        write_json_atomic(args.out, obj)
    if args.json:
        print(dumps(obj))
    else:
        print_table(res, rig.name, args.out)
        print_rig_prediction(pred, obj["loop_prediction"])
        if opt is not None:
            print_optimized(opt)
    return 0


def _optimize_flags_unused(args: argparse.Namespace) -> None:
    """The optimisation's flags with another method: an error naming the flag."""
    for flag in ("realistic", "robust", "servo"):
        if getattr(args, flag):
            raise InputError(f"--{flag}", True, "only with --method optimize")


def print_optimized(opt: OptimizedDesign) -> None:
    """The optimisation's own lines: the loop's damping against the classical start's, effort, realised, robust."""
    s = opt.start
    tip = opt.design.info.get("prediction_basis") == "tip decay"
    what = (f"tip-decay fit zeta {opt.predicted_zeta:.5f} (the named design mode's {opt.predicted.design_zeta:.5f})"
            if tip else f"least design-mode zeta {opt.predicted_zeta:.5f}")
    print(f"optimised over the sampled loop: {what} (start {s.method}: "
          f"{opt.start_predicted.design_zeta:.5f}); {len(opt.history)} iterates in {opt.elapsed_s:.3g} s")
    print(f"effort: peak joint acceleration per mm {opt.design.peak_accel_per_mm:.4g} rad/s^2 (start "
          f"{s.peak_accel_per_mm:.4g}); in the loop {opt.design.info['loop_peak_accel_per_mm']:.4g} (start "
          f"{s.info['loop_peak_accel_per_mm']:.4g})")
    if opt.servo is not None:
        sv, dv = opt.servo["optimised"], opt.servo["designed"]
        print(f"servo optimised with K: Kp {sv['kp_v_per_rad']:.4g} V/rad, Ki {sv['ki_v_per_rad_s']:.4g} V/(rad s), "
              f"Kd {sv['kd_v_s_per_rad']:.4g} V s/rad (designed {dv['kp_v_per_rad']:.4g}, {dv['ki_v_per_rad_s']:.4g}, "
              f"{dv['kd_v_s_per_rad']:.4g}); law effort {opt.servo['effort_rel']:.4g} (K only: "
              f"{opt.servo['k_only_effort_rel']:.4g}, relative to the start)")
    for lab, r in (("optimised", opt.realised), (f"start {s.method}", opt.start_realised)):
        if r is not None:
            z = "n/a" if r["zeta"] is None else f"{r['zeta']:.5f}"
            why = f", {r['reason']}" if r["reason"] else ""
            print(f"realistic simulation, {lab}: fitted zeta {z} ({r['status']}{why})")
    if opt.robust is not None:
        v = opt.robust["validation"]
        print(f"robust: worst case over {opt.robust['scenarios']} scenarios {opt.robust['training_worst']:.5f}; "
              f"validation ({opt.robust['validation_samples']} fresh samples) minimum {v['robust']['min']:.5f} "
              f"(nominal optimised design {v['nominal']['min']:.5f})")


def print_rig_prediction(pred: LoopPrediction | None, obj: dict[str, Any]) -> None:
    """The printed loop prediction: one line per plant mode and the verdict."""
    from .loop import print_mode_table  # loop imports this module

    if pred is None:
        print(f"on the rig: no loop prediction ({obj['reason']})")
        return
    v = obj["verdict"]
    print(f"on the rig (truth plant of {pred.plant_modes} modes, sensors, {obj['info'].get('estimator', 'kalman')} "
          f"estimator, Ts = {pred.sample_time:g} s):")
    print_mode_table(pred)
    print(f"on the rig: {'stable' if pred.stable else 'UNSTABLE'}, least damped beam mode zeta "
          f"{pred.least_damped_zeta:.5f}; verdict {v['status']}" + (f" - {v['reason']}" if v["reason"] else ""))


def _fmt_margin(x: float, unit: str = "") -> str:
    return "inf" if not np.isfinite(x) else f"{x:.4g}{unit}"


def print_table(res: DesignResult, config: str, out: str | None) -> None:
    """The readable summary of a design."""
    print(f"{res.method} design for {config}: {res.n} mode(s), q_r0 = {res.q_r0:g} rad, target zeta = "
          f"{res.zeta_target:g}")
    print(f"{'mode':>4} {'omega [rad/s]':>14} {'zeta':>9}")
    for k in range(res.n):
        print(f"{k + 1:4d} {res.frequencies_rad_s[k]:14.6g} {res.damping_ratios[k]:9.5f}")
    joint = res.info.get("joint_eigenvalues", [])
    if joint:
        print("joint poles: " + ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in joint))
    state = "met" if res.target_met else "MISSED"
    print(f"least flexible damping {res.achieved_min_damping:.5f} (target {state})")
    verdict = res.verdict
    print(f"verdict: {verdict.status.value} ({verdict.reason})")
    print(f"margins at the plant input: gain {_fmt_margin(res.gain_margin)}, "
          f"phase {_fmt_margin(res.phase_margin_deg, ' deg')}")
    print(f"after a 1 mm tip pluck: peak joint acceleration {res.peak_accel_per_mm:.4g} rad/s^2, "
          f"peak joint angle {res.peak_angle_per_mm:.4g} rad")
    print("K (u = ddq_r = -K x):")
    for name, k in zip(state_names(res.n), res.K, strict=True):
        print(f"  {name:>6s} {k: .6e}")
    for w in res.info.get("warnings", []):
        print(f"warning: {w}")
    if out:
        print(f"gains written to {out}")
