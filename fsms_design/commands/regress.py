"""``fsms-design regress GAINS.json``: do today's code and rig still produce the gains a file records?

``regress GAINS.json [--config C] [--rtol R] [--update] [--json]`` reads a gains file written
by ``tune --out`` (method, target, modes, angle, options, the whole rig and the code version),
designs again with the same method, target, modes, angle and options — for the recorded rig,
or for the rig of ``--config`` — and compares every gain (``K``, ``G_P``, ``G_D``), every
realised pole (per flexible mode ``ζ`` and ``ω``, every eigenvalue of ``A - B K``) and, per
plant mode, the loop prediction (:mod:`fsms_design.gains`).

Exit status: 0 when every quantity is within ``--rtol`` (relative), 1 with a table of what
moved and by how much (also when the design cannot be made any more), 2 on bad input (an
unreadable or malformed file, a bad flag).  ``--update`` rewrites the file with the new
design, atomically, and exits 0.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..checks import Check, check_value
from ..cli import add_common
from ..config import Rig, load_rig
from ..errors import DesignError, InputError, one_line
from ..gains import DEFAULT_RTOL, Change, code_version, compare, gains_record, read_record, rederive, rig_prediction
from ..io import dumps, finite_jsonable, write_json_atomic

#: Exit status when something moved beyond the tolerance (or the design cannot be made).
EXIT_MOVED = 1
#: Range of ``--rtol``: a relative tolerance, positive and below 1.
RTOL = Check(low=0.0, high=1.0, low_open=True, high_open=True)
#: Rows of the printed table at most (the JSON lists every moved quantity).
MAX_ROWS = 40


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "regress", help="re-derive the design of a gains file and compare (exit 1 if anything moved)",
        description="Re-derive the design a `tune --out` file records (same method, target, modes, angle and "
                    "options; the recorded rig or --config) and compare gains, realised poles and the loop "
                    "prediction: exit 0 within --rtol, 1 with a table of what moved, 2 on bad input.")
    add_common(p)
    p.add_argument("gains", metavar="GAINS.json", help="a gains file written by `fsms-design tune --out`")
    p.add_argument("--rtol", type=float, default=DEFAULT_RTOL,
                   help=f"relative tolerance per quantity, in (0, 1) (default {DEFAULT_RTOL:g})")
    p.add_argument("--update", action="store_true", help="rewrite the file with the re-derived design (atomically)")
    p.set_defaults(func=run)


def _rig_changes(recorded: Rig | None, rig: Rig) -> list[str]:
    """``section.key: old -> new`` for every value of ``rig`` that differs from the recorded rig's."""
    if recorded is None:
        return []
    old, new = recorded.to_dict(), rig.to_dict()
    out = []
    for sec in sorted(set(old) | set(new)):
        a, b = old.get(sec, {}), new.get(sec, {})
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                out.append(f"{sec}.{key}: {a.get(key)!r} -> {b.get(key)!r}")
    return out


def run(args: argparse.Namespace) -> int:
    rtol = float(check_value("--rtol", args.rtol, RTOL, error=InputError))
    rec = read_record(args.gains)
    rig = load_rig(args.config, modes=rec.design.n) if args.config is not None else None  # the recorded modes
    if rig is None and rec.rig is None:
        raise InputError("gains", args.gains, "a gains file that records its rig (`tune --out` of this version), "
                                              "or a rig given with --config")
    rig_used = rig if rig is not None else rec.rig
    assert rig_used is not None
    report: dict[str, Any] = {
        "file": str(args.gains), "method": rec.design.method, "zeta_target": rec.design.zeta_target,
        "modes": rec.design.n, "q_r0": rec.design.q_r0, "rig": rig_used.name,
        "rig_changes": _rig_changes(rec.rig, rig_used), "rtol": rtol,
        "recorded_code_version": dict(rec.code_version), "code_version": code_version(),
    }
    try:
        model, new = rederive(rec, rig)
    except DesignError as exc:  # the design cannot be made any more: a regression, not bad input
        report.update(ok=False, design_error=one_line(str(exc)), compared=0, moved=[], largest=None, updated=False)
        _emit(args, report)
        return EXIT_MOVED
    _, pred = rig_prediction(model, new)
    rows = compare(rec, new, pred, rtol)
    moved = [r for r in rows if r.moved]
    finite = [r for r in rows if r.relative != float("inf")]
    largest = max(finite, key=lambda r: r.relative) if finite else None
    report.update(ok=not moved, design_error=None, compared=len(rows), moved=[r.to_json() for r in moved],
                  largest=None if largest is None else largest.to_json(), updated=False)
    if args.update:
        write_json_atomic(args.gains, gains_record(model, new)[1])
        report["updated"] = True
    _emit(args, report, moved)
    return 0 if not moved or args.update else EXIT_MOVED


def _emit(args: argparse.Namespace, report: dict[str, Any], moved: list[Change] | None = None) -> None:
    if args.json:
        print(dumps(finite_jsonable(report)))
        return
    old, now = report["recorded_code_version"], report["code_version"]
    print(f"regress {report['file']}: {report['method']} design, {report['modes']} mode(s), target zeta "
          f"{report['zeta_target']:g}, q_r0 = {report['q_r0']:g} rad, rig {report['rig']}")
    print(f"code: recorded with fsms-design {old.get('fsms_design', '?')} ({old.get('commit', '?')}), now "
          f"{now['fsms_design']} ({now['commit']})")
    for line in report["rig_changes"]:
        print(f"rig changed: {line}")
    if report["design_error"]:
        print(f"MOVED: the recorded design cannot be derived again: {report['design_error']}")
        return
    largest = report["largest"]
    worst = "" if largest is None else f" (largest relative change {largest['relative']:.2g}, {largest['name']})"
    if not moved:
        print(f"ok: all {report['compared']} quantities within rtol {report['rtol']:g}{worst}")
    else:
        print(f"MOVED: {len(moved)} of {report['compared']} quantities beyond rtol {report['rtol']:g}{worst}:")
        print(f"  {'quantity':34s} {'recorded':>13s} {'derived':>13s} {'change':>10s} {'relative':>10s}")
        for r in moved[:MAX_ROWS]:
            print(f"  {r.name:34s} {_num(r.recorded):>13s} {_num(r.derived):>13s} {_num(r.change, '.3g'):>10s} "
                  f"{_num(r.relative, '.3g'):>10s}")
        if len(moved) > MAX_ROWS:
            print(f"  ... and {len(moved) - MAX_ROWS} more (--json lists them all)")
    if report["updated"]:
        print(f"updated {report['file']} with the re-derived design")


def _num(v: float | str, fmt: str = ".6g") -> str:
    if isinstance(v, str):
        return v
    return "inf" if v == float("inf") else format(v, fmt)
