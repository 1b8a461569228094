"""``fsms-design loop``: the exact linear prediction of the sampled loop on the truth plant."""

from __future__ import annotations

import argparse
from typing import Any

from ..checks import SAMPLE_TIME, check_zeta
from ..cli import add_common, add_modes, check_flag, rig_from_args
from ..controller import law_from_design
from ..estimator import ESTIMATORS
from ..io import dumps
from ..model import FsmsModel
from ..plant import truth_plant_modes
from ..prediction import LoopPrediction, predict
from .tune import design_from_flags


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "loop", help="exact linear prediction of the sampled loop (truth plant, sensors, estimator, servo)",
        description="Predict the poles of the realistic sampled loop — the truth plant with more modes than the "
                    "design, motor, PID servo, sensors and anti-alias filters, converters' hold, estimator and "
                    "law — linearised at rest: per beam mode its frequency and damping ratio, which modes the "
                    "design knows, the other poles, stability.  Quantisation and noise are left out.")
    add_common(p)
    add_modes(p)
    p.add_argument("--plant-modes", type=int, default=None, metavar="P",
                   help="assumed modes of the truth plant (default: every mode below the Nyquist frequency, at "
                        "least n + 3, at most 12)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--gains", default=None, metavar="FILE", help="gains written by `tune --out`")
    src.add_argument("--method", default=None, choices=("imsc", "place", "lqr", "lmi"),
                     help="design the gains first (with --zeta)")
    p.add_argument("--zeta", type=float, default=0.05, help="target damping ratio for --method (default 0.05)")
    p.add_argument("--sample-time", type=float, default=None, metavar="TS",
                   help="controller sample time [s] (default the rig's control.sample_time)")
    p.add_argument("--estimator", choices=ESTIMATORS, default="kalman", help="state estimator (default kalman)")
    p.add_argument("--ideal", action="store_true", help="the ideal loop (perfect servo, ideal sensing) instead")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..sim import SimulationSpec

    args.zeta = check_zeta(args.zeta, "--zeta")
    check_flag(args, "sample_time", SAMPLE_TIME, "s")
    model = FsmsModel(rig_from_args(args))
    if args.plant_modes is not None:  # checked first, naming the flag
        truth_plant_modes(model.rig, model.n, args.sample_time or model.rig.control.sample_time, args.plant_modes,
                          key="--plant-modes")
    from ..design.optimized import loop_servo

    design = design_from_flags(model, args.gains, args.method, args.zeta)
    spec = SimulationSpec(model, law_from_design(design, q_r0=design.q_r0), estimator=args.estimator,
                          sample_time=args.sample_time, plant_modes=args.plant_modes, ideal=args.ideal,
                          q_r0=design.q_r0, duration=args.sample_time or model.rig.control.sample_time,
                          servo=loop_servo(design, model, args.sample_time, args.ideal))
    pred = predict(spec)
    obj = {"config": model.rig.name, "method": design.method, "zeta_target": design.zeta_target,
           **pred.to_json(design.zeta_target)}
    if args.json:
        print(dumps(obj))
    else:
        print_prediction(pred, obj)
    return 0


def print_prediction(pred: LoopPrediction, obj: dict[str, Any]) -> None:
    """The readable table of a loop prediction."""
    v = obj["verdict"]
    print(f"loop prediction for {obj['config']}: {obj['method']} design of {pred.design_modes} mode(s) for zeta "
          f"{obj['zeta_target']:g}, truth plant of {pred.plant_modes} modes, Ts = {pred.sample_time:g} s "
          f"({obj['info'].get('loop', '')})")
    print_mode_table(pred)
    slow = sorted(pred.other_poles, key=lambda z: z.real, reverse=True)[:4]
    print("slowest other poles [1/s]: " + ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in slow))
    print(f"stable: {'yes' if pred.stable else 'NO'} (spectral radius {pred.spectral_radius:.8f}); least damped "
          f"beam mode zeta {pred.least_damped_zeta:.5f}; design modes {pred.design_zeta:.5f}")
    print(f"verdict: {v['status']}" + (f" - {v['reason']}" if v["reason"] else ""))


def print_mode_table(pred: LoopPrediction) -> None:
    """One line per plant mode: design or unmodelled, frequency, damping ratio, open-loop frequency."""
    print(f"{'mode':>4} {'':>11} {'omega [rad/s]':>14} {'zeta':>9} {'open loop [rad/s]':>18}")
    for m in pred.modes:
        kind = "design" if m.designed else "unmodelled"
        alias = " (above Nyquist)" if m.aliased else ""
        print(f"{m.index:4d} {kind:>11} {m.frequency_rad_s:14.5g} {m.damping_ratio:9.5f} "
              f"{m.open_loop_rad_s:18.5g}{alias}")
