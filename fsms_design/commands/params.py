"""``fsms-design check-params``: the parameter audit."""

from __future__ import annotations

import argparse

from ..audit import audit, findings_json
from ..cli import add_common, add_modes, rig_from_args
from ..io import dumps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-params", help="audit a rig's parameters for consistency",
                       description="Consistency checks on a rig: section vs I, density vs mass "
                                   "per length, frequencies, sampling, motor.")
    add_common(p)
    add_modes(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rig = rig_from_args(args)
    findings = audit(rig)
    if args.json:
        print(dumps(findings_json(rig, findings)))
        return 0
    print(f"Parameter audit of {rig.name} ({rig.model.modes} mode(s))")
    for f in findings:
        print(f"  {f.level.upper():8s} {f.key}: {f.message}")
    if rig.assumptions:
        print(f"  {len(rig.assumptions)} value(s) are assumptions (not from the paper):")
        for k, why in rig.assumptions.items():
            print(f"    {k}: {why}")
    return 0
