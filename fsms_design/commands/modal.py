"""``fsms-design modal``: natural frequencies, damping ratios and controllability of the modes."""

from __future__ import annotations

import argparse

from ..checks import check_angle
from ..cli import add_common, add_modes, rig_from_args
from ..io import dumps
from ..modal import modal_analysis
from ..model import FsmsModel


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("modal", help="modal analysis (frequencies, damping, exact reference)",
                       description="Modal analysis of the linearised rig with the joint locked or free.")
    add_common(p)
    add_modes(p)
    p.add_argument("--joint", choices=("locked", "free"), default="locked",
                   help="locked: ideal servo holds q_r; free: zero joint torque")
    p.add_argument("--angle", type=float, default=0.0, metavar="RAD", help="joint angle q_r0 [rad]")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    angle = check_angle(args.angle, key="--angle")
    rig = rig_from_args(args)
    res = modal_analysis(FsmsModel(rig), args.joint, angle)
    if args.json:
        out = res.to_json()
        out["config"] = rig.name
        print(dumps(out))
        return 0
    print(f"Modal analysis of {rig.name}: {res.n} assumed mode(s), joint {res.joint}, "
          f"q_r0 = {res.q_r0:g} rad, tip mass {res.tip_mass_kg:.4g} kg")
    print(f"{'mode':>4} {'omega [rad/s]':>14} {'f [Hz]':>10} {'zeta':>8} {'exact [rad/s]':>14} "
          f"{'error':>9} {'kappa':>8}")
    for k in range(res.n):
        err = res.undamped_rad_s[k] / res.exact_rad_s[k] - 1.0
        print(f"{k + 1:4d} {res.frequencies_rad_s[k]:14.6g} {res.frequencies_hz[k]:10.5g} "
              f"{res.damping_ratios[k]:8.4g} {res.exact_rad_s[k]:14.6g} {100 * err:8.3f}% "
              f"{res.coupling_factor[k]:8.3g}")
    print("error: assumed modes vs exact cantilever with that tip mass (converges from above); "
          "kappa: joint-to-mode coupling b_k^2/M_rr")
    return 0
