"""``fsms-design study``: run studies declared in ``studies/*.toml`` and write their reports."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import add_common
from ..errors import InputError
from ..io import dumps
from ..report import write_index, write_report
from ..studies import find_study, list_studies, load_study, run_study


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="run a study and write its report under reports/",
                       description="Run studies declared in studies/*.toml.")
    add_common(p)
    p.add_argument("name", nargs="?", help="study name (studies/NAME.toml) or a study file")
    p.add_argument("--list", action="store_true", help="list the studies")
    p.add_argument("--all", action="store_true", help="run every study")
    p.add_argument("--quick", action="store_true", help="reduced size (for CI)")
    p.add_argument("--out", default="reports", metavar="DIR", help="report folder (default reports)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    studies = list_studies()
    if args.list:
        if args.json:
            print(dumps(studies))
        else:
            for name, title in studies.items():
                print(f"{name:28s} {title}")
        return 0
    if args.all:
        names = list(studies)
    elif args.name:
        names = [args.name]
    else:
        raise InputError("study: expected a study name, --all or --list")
    out = Path(args.out)
    entries = []
    results = {}
    for name in names:
        study = load_study(find_study(name), quick=args.quick)
        res = run_study(study)
        page = write_report(res, out / res.name)
        entries.append((res.name, res.title, res.summary))
        results[res.name] = {"report": str(page), "summary": res.summary, "runtime_s": res.runtime_s}
        if not args.json:
            print(f"{res.name}: {res.summary} ({res.runtime_s:.1f} s) -> {page}")
    if args.all:
        write_index(entries, out)
    if args.json:
        print(dumps(results))
    return 0
