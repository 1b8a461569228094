"""``fsms-design study``: run studies declared in ``studies/*.toml`` and write their reports.

``fsms-design study NAME|FILE ... [--quick] [--jobs N] [--scheduler ADDRESS] [--out DIR]``,
``--all`` (every study), ``--list``, ``--check`` (check the reports under ``--out``).
Every study file is validated before anything runs (bad input: exit status 2).  A failed
case or study is written into its report and the index and the other cases and studies
go on; the exit status is then 1.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from ..checks import Check, check_value
from ..cli import add_common
from ..config import load_rig
from ..errors import InputError, one_line
from ..io import dumps, writable_folder

#: Exit status when a case or a study failed (reports written all the same).
EXIT_FAILED = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "study", help="run studies and write their reports under reports/",
        description="Run studies declared in studies/*.toml (cases in parallel, results cached) and write "
                    "reports/<study>/index.html, report.pdf, figures and data, and reports/index.html.")
    add_common(p, "preset name or TOML file: run the studies on this rig only (default: the rigs each study "
                  "file names)")
    p.add_argument("names", nargs="*", metavar="NAME|FILE", help="study names (studies/NAME.toml) or study files")
    p.add_argument("--list", action="store_true", help="list the studies and exit")
    p.add_argument("--all", action="store_true", help="run every study in studies/")
    p.add_argument("--quick", action="store_true", help="apply each study's [quick] overrides (reduced size, CI)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="local worker processes (default: the number of CPUs; 1: run in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the cases on a Dask distributed scheduler (e.g. tcp://host:8786)")
    p.add_argument("--out", default="reports", metavar="DIR", help="reports folder (default: reports)")
    p.add_argument("--cache", default=os.environ.get("FSMS_STUDY_CACHE", ".fsms-cache"), metavar="DIR",
                   help="study result cache folder (default: $FSMS_STUDY_CACHE or .fsms-cache)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p.add_argument("--force", action="store_true", help="recompute every case (the cache is refreshed)")
    p.add_argument("--check", action="store_true",
                   help="check the reports under --out (HTML, links, figures, numbers, PDF) and exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..studies import find_study, list_studies, load_study, plan_study, study_dir, study_files

    if args.list or args.all:
        _require_studies(study_dir())
    if args.list:
        studies = list_studies()
        if args.json:
            print(dumps(studies))
        else:
            for name, title in studies.items():
                print(f"{name:28s} {title}")
        return 0
    if args.check:
        return _check(args)
    if args.jobs is not None:
        check_value("--jobs", args.jobs, Check(low=1, integer=True), error=InputError)
    if args.all:
        paths = study_files()
    elif args.names:
        paths = [find_study(n) for n in args.names]
    else:
        raise InputError("study: expected study names, --all, --list or --check")
    rig = load_rig(args.config) if args.config else None
    studies = [load_study(p, quick=args.quick, rig=rig) for p in paths]
    seen: dict[str, str] = {}
    for s in studies:
        if s.name in seen:
            raise InputError(f"study name {s.name!r} used by both {seen[s.name]} and {s.source}")
        seen[s.name] = s.source
    plans = [plan_study(s) for s in studies]
    return _run_all(args, studies, plans)


def _require_studies(folder: Path) -> None:
    """Refuse ``--list`` and ``--all`` when the study folder holds no study file (not an empty success)."""
    if not any(folder.glob("*.toml")):
        raise InputError("studies", str(folder), "a folder of study files (*.toml): none found (run from a folder "
                                                 "with studies/, or install the package with its study definitions)")


def _run_all(args: argparse.Namespace, studies: list, plans: list) -> int:
    """Run the studies one after the other (cases in parallel); reports are written by local
    worker processes while the next study computes."""
    from ..report import ReportJob, finish_study, report_is_current, write_index
    from ..studies import CaseCache, Executors, compute_study, kind_of, planned_key

    out = writable_folder(args.out)  # refused in one line before any study runs
    cache = CaseCache(None if args.no_cache else args.cache)
    jobs = args.jobs or os.cpu_count() or 1
    command = shlex.join(["fsms-design", *sys.argv[1:]]) if sys.argv else ""
    results: dict[str, Any] = {}
    pending: list[tuple[str, Any]] = []
    with Executors(jobs, args.scheduler) as executors, Executors(min(jobs, 2)) as reporters:
        for study, plan in zip(studies, plans, strict=True):
            if not (args.force or args.no_cache) and report_is_current(out, study.name, planned_key(study, plan)):
                results[study.name] = {"status": "unchanged", "ok": True,
                                       "report": str(out / study.name / "index.html")}
                _say(args, f"{study.name}: unchanged, report kept -> {out / study.name / 'index.html'}")
                continue
            computed = compute_study(study, executors, cache, plan=plan, force=args.force)
            job = ReportJob(computed, kind_of(study.kind).plan, str(out), command)
            pool = reporters.get()
            if pool is None:
                _collect(args, results, study.name, lambda job=job: finish_study(job))
            else:
                pending.append((study.name, pool.submit(finish_study, job)))
        for name, fut in pending:
            _collect(args, results, name, fut.result)
    index = write_index(out)
    failures = sum(not r["ok"] for r in results.values())
    if args.json:
        print(dumps({"studies": results, "index": str(index), "failed": failures}))
    else:
        print(f"index: {index}")
    if failures:
        print(f"fsms-design study: {failures} stud{'y' if failures == 1 else 'ies'} with failures "
              "(see the reports)", file=sys.stderr)
    return EXIT_FAILED if failures else 0


def _collect(args: argparse.Namespace, results: dict[str, Any], name: str, get: Any) -> None:
    """Record (and print) one study's outcome; a failure to report it is recorded too."""
    try:
        r = get()
    except Exception as exc:  # one broken report must not stop the others
        r = {"study": name, "status": "failed", "ok": False, "error": f"report failed: {type(exc).__name__}: {exc}",
             "failed_cases": []}
        print(one_line(f"fsms-design study: error: {name}: {r['error']}"), file=sys.stderr)
        results[name] = r
        return
    results[name] = r
    verdict = r.get("verdict") or {}
    state = (r["status"] if verdict.get("status", "ok") == "ok" else
             f"{r['status']}, verdict {verdict['status']} ({_cut(one_line(verdict.get('reason', '')))})")
    state = state if not r["error"] else f"FAILED ({r['error']})"
    _say(args, f"{name}: {state}: {r['summary']} [{r['cases']} cases, {r['cached']} cached, "
               f"{len(r['failed_cases'])} failed; {r['wall_s']:.1f} s] -> {r['report']}")
    for c in r["failed_cases"]:
        print(one_line(f"fsms-design study: {name}: case {c['key']} failed: {c['error']}"), file=sys.stderr)


def _cut(text: str, limit: int = 160) -> str:
    """``text`` cut at ``limit`` characters with an ellipsis (the report has the whole reason)."""
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


def _say(args: argparse.Namespace, text: str) -> None:
    if not args.json:
        print(text)


def _check(args: argparse.Namespace) -> int:
    from ..report import check_reports
    from ..report.pages import pages_note

    out = Path(args.out)
    if not out.is_dir():
        raise InputError("--out", str(out), "a reports folder to check")
    problems = check_reports(out, expect=args.names)
    n = len(list(out.glob("*/data.json")))
    note = pages_note()
    if args.json:
        print(dumps({"reports": n, "problems": problems, "notes": [note] if note else []}))
    else:
        for p in problems:
            print(p)
        if note:
            print(note)
        print(f"checked {n} report(s) under {out}: {len(problems)} problem(s)")
    return EXIT_FAILED if problems else 0
