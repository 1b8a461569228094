"""``fsms-design bench``: benchmarks against python-control, scipy, DAQP, PIQP, OSQP, do-mpc and cvxpy (``bench``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..cli import add_common
from ..errors import InputError
from ..io import dumps, finite_jsonable

DEFAULT_OUT = Path("reports") / "bench"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench", help="benchmarks against the tools users would otherwise use",
        description="Time the workbench side by side with python-control, scipy, DAQP, PIQP, OSQP, do-mpc and cvxpy "
                    "on the same problems (continuous loop, sampled realistic loop, MPC per step, design "
                    "throughput) and write results.json and index.html.")
    add_common(p)
    p.add_argument("--quick", action="store_true", help="reduced sizes and repetitions (about a minute)")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help="comma-separated subset of: continuous, sampled, mpc, design")
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR", help="output folder (default reports/bench)")
    p.set_defaults(func=run)


def _progress(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from ..bench import parse_only, run_benchmarks, write_report
    from ..config import load_rig

    only = parse_only(args.only)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("--out", args.out, "a directory")
    load_rig(args.config)  # bad --config: one line and exit 2 before any benchmark runs
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with the bench extra
        report = run_benchmarks(args.quick, only, args.config, _progress)
    else:
        with threadpool_limits(limits=1):
            report = run_benchmarks(args.quick, only, args.config, _progress)
    paths = write_report(report, out)
    if args.json:
        print(dumps({**finite_jsonable(report), "files": paths}))
        return 0
    print(f"Benchmarks ({'quick' if args.quick else 'full'} size): {report['targets_met']} of "
          f"{report['targets_total']} targets met in {report['wall_s']:.1f} s")
    for t in report["targets"]:
        m = t["measured"]
        shown = "-" if m is None else f"{m:.4g} {t['unit']}"
        print(f"  [{'met' if t['met'] else 'MISSED'}] {t['name']}: {shown} (target {t['target']})")
    print(f"Wrote {paths['json']} and {paths['html']}")
    return 0
