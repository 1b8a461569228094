"""``fsms-design tune``: gains for a target damping ratio, by IMSC, pole placement, LQR or LMIs."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from ..checks import check_angle, check_zeta
from ..cli import add_common, add_modes, rig_from_args
from ..design import METHODS, DesignOptions, DesignResult, tune
from ..errors import InputError
from ..gains import gains_record
from ..gains import rig_prediction as rig_prediction  # where it was
from ..io import dumps, write_json_atomic
from ..model import FsmsModel, state_names
from ..prediction import LoopPrediction


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="gains for a target damping ratio (imsc, place, lqr, lmi)",
                       description="Synthesise the feedback u = ddq_r = -K x (and the paper's G_P, G_D) that "
                                   "damps the beam to a target ratio; report the realised closed loop.")
    add_common(p)
    add_modes(p)
    p.add_argument("--zeta", type=float, required=True, help="target damping ratio of the beam modes, in (0, 1)")
    p.add_argument("--method", choices=METHODS, required=True, help="design method")
    p.add_argument("--angle", type=float, default=0.0, metavar="RAD", help="joint angle q_r0 [rad]")
    p.add_argument("--out", default=None, metavar="FILE", help="write the gains (the --json object) to FILE")
    p.set_defaults(func=run)


def design_from_flags(model: FsmsModel, gains: str | None, method: str, zeta: float) -> DesignResult:
    """The gains of ``--gains FILE`` (for the model's mode count), else a ``method`` design for ``zeta``."""
    if gains is None:
        return tune(model, method, zeta)
    from ..design import load_gains

    res = load_gains(gains)
    if res.n != model.n:
        raise InputError("--gains", gains, f"gains for {model.n} mode(s), not {res.n} (use --modes {res.n})")
    return res


def run(args: argparse.Namespace) -> int:
    zeta = check_zeta(args.zeta, "--zeta")
    angle = check_angle(args.angle, DesignOptions().min_cos_angle, "--angle")
    rig = rig_from_args(args)
    model = FsmsModel(rig)
    res = tune(model, args.method, zeta, angle)
    pred, obj = gains_record(model, res)  # the design, its loop prediction, the rig and the code version
    if args.out:
        write_json_atomic(args.out, obj)
    if args.json:
        print(dumps(obj))
    else:
        print_table(res, rig.name, args.out)
        print_rig_prediction(pred, obj["loop_prediction"])
    return 0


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
