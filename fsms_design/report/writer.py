"""Write a study run to ``reports/<study>/``: page, PDF, figures, tables and data.

Files of one study (all written atomically):

- ``index.html``: self-contained page (figures inline as SVG, no external resources);
- ``report.pdf``: the same HTML rendered by WeasyPrint;
- ``<figure>.svg`` and ``<figure>.png`` for every figure;
- ``<table>.csv`` for every table, ``cases.csv`` (every case: seed, status, time, error);
- ``data.json``: everything above as data plus the manifest the checker uses (files,
  sections, PDF page count, study key).  It is written last: a ``data.json`` means a
  complete report.

:func:`write_index` writes ``reports/index.html`` from every ``*/data.json`` found.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import platform
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import matplotlib
from jinja2 import Environment, select_autoescape

from .. import __version__
from ..audit import audit
from ..io import OutputSet, dumps, finite_jsonable, write_text_atomic
from ..provenance import git_commit, package_versions
from ..status import Status, Verdict, worst
from ..studies.cache import package_digest
from ..studies.core import SIG_FIGS, Executive, FigureOut, Override, Table, fmt_num
from ..studies.runner import Computed, StudyRun, assemble_study
from .templates import A4_MM, CSS, INDEX, PAGE_MARGINS_MM, STUDY

#: The report's h2 sections in order (the PDF outline must show the same); "Findings", "Figures" and
#: "Tables" only when the study has some.
SECTIONS_OK = ("Executive summary", "Findings", "Figures", "Tables", "Conclusion and caveats",
               "Appendix A. Values in force",
               "Appendix B. Cases", "Appendix C. Parameter audit", "Appendix D. Rig parameters",
               "Appendix E. Provenance")
_IDS = {"Executive summary": "executive", "Findings": "findings", "Figures": "figures", "Tables": "tables",
        "Conclusion and caveats": "conclusion",
        "Appendix A. Values in force": "in-force", "Appendix B. Cases": "cases",
        "Appendix C. Parameter audit": "audit", "Appendix D. Rig parameters": "rigs",
        "Appendix E. Provenance": "provenance"}
_SVG_RC = {"svg.fonttype": "none", "svg.hashsalt": "fsms-design", "svg.image_inline": True}
#: Page widths [mm] a table must fit: A4 portrait and landscape less the margins (184 and 271 mm).
PORTRAIT_MM = A4_MM[0] - PAGE_MARGINS_MM["portrait"][1] - PAGE_MARGINS_MM["portrait"][3]
LANDSCAPE_MM = A4_MM[1] - PAGE_MARGINS_MM["landscape"][1] - PAGE_MARGINS_MM["landscape"][3]


def fmt(v: Any) -> str:
    """How a cell is shown: numbers to three significant figures (:func:`~fsms_design.studies.core.fmt_num`),
    ``None`` as an en dash."""
    return fmt_num(v)


def csv_cell(v: Any) -> str:
    """A cell as written to CSV: floats with ``repr`` (round-trip exact), ``None`` empty."""
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


# --------------------------------------------------------------------------- provenance
def provenance(run: StudyRun, command: str = "") -> dict[str, Any]:
    """Date, run time, versions, commit and keys of a run."""
    return {
        "date": run.started.replace("+00:00", "Z"), "wall_s": run.wall_s,
        "cases_s": float(sum(o.runtime_s for o in run.outcomes.values())),
        "version": __version__, "code_version": package_digest(), "git": git_commit(),
        "source": run.study.source, "study_key": run.study_key, "command": command,
        "python": f"{platform.python_version()} ({platform.platform()})", "packages": package_versions(),
        "executor": run.executor,
    }


# --------------------------------------------------------------------------- pieces
def figure_svg(fig: Any) -> str:
    """SVG text of a figure (text as text, deterministic ids, no date)."""
    buf = io.StringIO()
    with matplotlib.rc_context(_SVG_RC):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def inline_svg(svg: str, prefix: str) -> str:
    """The ``<svg>`` element of an SVG file with every id prefixed, so several can share one page."""
    body = svg[svg.index("<svg"):]
    body = re.sub(r'\bid="([^"]+)"', lambda m: f'id="{prefix}-{m.group(1)}"', body)
    body = re.sub(r'href="#([^"]+)"', lambda m: f'href="#{prefix}-{m.group(1)}"', body)
    return re.sub(r"url\(#([^)]+)\)", lambda m: f"url(#{prefix}-{m.group(1)})", body)


def table_csv(table: Table) -> str:
    """CSV text of a table: the shown headers, then the rows."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table.headers)
    for row in table.rows:
        w.writerow([csv_cell(v) for v in row])
    return buf.getvalue()


def cases_csv(run: StudyRun) -> str:
    """Every case: key, status, seed, run time, cached, error."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["case", "status", "seed", "runtime [s]", "cached", "error"])
    for o in run.outcomes.values():
        w.writerow([o.key, "ok" if o.ok else "failed", o.seed, repr(float(o.runtime_s)), o.cached, o.error])
    return buf.getvalue()


def rig_rows(rigs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per parameter with every rig's value side by side; an assumption shared by every rig
    is shown once, otherwise each with its rig's label."""
    rows = []
    for i, first in enumerate(rigs[0]["rows"] if rigs else ()):
        cells = [r["rows"][i] for r in rigs]
        notes = [(r["label"], c["assumption"]) for r, c in zip(rigs, cells, strict=True) if c["assumption"]]
        if notes and len(notes) == len(rigs) and len({n for _, n in notes}) == 1:
            text = notes[0][1]
        else:
            text = "; ".join(f"{lab}: {n}" for lab, n in notes) if len(rigs) > 1 else "".join(n for _, n in notes)
        rows.append({"key": first["key"], "unit": first["unit"], "description": first["description"],
                     "cells": [c["value"] for c in cells], "assumption": text})
    return rows


def _rig_sections(run: StudyRun) -> list[dict[str, Any]]:
    out = []
    for label, rig in run.study.rigs:
        out.append({"label": label, "source": rig.name, "rows": rig.describe(),
                    "audit": [asdict(f) for f in audit(rig)], "parameters": rig.to_dict(),
                    "assumptions": dict(rig.assumptions)})
    return out


# --------------------------------------------------------------------------- verdict, executive, layout
def study_verdict(run: StudyRun) -> Verdict:
    """The study's status: the worst of its findings, ``failed`` if it or any of its cases failed."""
    if run.result is None:
        return Verdict(Status.FAILED, f"study failed: {run.error}")
    out = [run.result.verdict]
    failed = run.outcomes.failed
    if failed:
        out.append(Verdict(Status.FAILED, f"{len(failed)} of {len(run.outcomes)} cases failed "
                                          f"(first: {failed[0].key}: {failed[0].error})"))
    return worst(out)


def executive_of(run: StudyRun, verdict: Verdict) -> Executive:
    """The kind's executive block, or one written from the headline, findings and cases; the quick size and
    failed cases are always among the caveats."""
    res = run.result
    n, n_failed = len(run.outcomes), len(run.outcomes.failed)
    extra = []
    if run.study.quick:
        extra.append("Quick size: the study ran with its [quick] overrides (Appendix A), smaller than the full study.")
    if n_failed:
        extra.append(f"{n_failed} of {n} cases failed; the results that need them are missing (Appendix B).")
    if res is not None and res.executive is not None:
        e = res.executive
        return replace(e, caveats=(*e.caveats, *extra))
    claims = [f for f in (res.findings if res else ()) if f.status is not None]
    bad = [f for f in claims if f.status is not Status.OK]
    answer = res.summary if res else f"No answer: {run.error}"
    confidence = (f"{n - n_failed} of {n} cases completed; {len(claims) - len(bad)} of {len(claims)} claims "
                  f"checked ok; study verdict {verdict.status.value}.")
    caveats = tuple(f"{f.status.value}: {f.reason or f.text}" for f in bad)
    question = run.study.question or f"What does '{run.study.title}' find?"
    return Executive(question, answer, confidence, (*caveats, *extra))


def table_width_mm(table: Table, font_pt: float = 7.6) -> float:
    """Estimated width of a table whose cells wrap at spaces: each column as wide as its longest word or
    number (headers included), an average glyph of 0.55 em plus 3 mm of padding and rules."""
    char_mm = 0.55 * font_pt * 25.4 / 72.0
    total = 0.0
    for j, h in enumerate(table.headers):
        words = [len(w) for w in h.split()] + [len(w) for r in table.rows for w in fmt(r[j]).split()]
        total += min(max(words, default=1), 40) * char_mm + 3.0
    return total


def _table_layout(table: Table) -> dict[str, Any]:
    """A table with its layout: ``landscape`` when it does not fit a portrait page, ``wide`` (smaller type)
    when it would not fit a landscape page at the normal size either."""
    w = table_width_mm(table)
    return {"name": table.name, "title": table.title, "headers": table.headers, "rows": table.rows,
            "note": table.note, "landscape": w > PORTRAIT_MM, "wide": w > LANDSCAPE_MM}


def servo_overrides(label: str, rig: Any) -> list[Override]:
    """The servo bandwidth in force when the sampling rule caps the rig's (``design_servo``)."""
    try:
        from ..controller import design_servo
        from ..model import FsmsModel
        from ..sim import servo_rate

        model = FsmsModel(rig, 1)
        ts = servo_rate(model, rig.control.sample_time)[0]
        w = float(design_servo(model, ts).bandwidth)
    except Exception:  # a rig the servo cannot be designed for: nothing in force to show
        return []
    if abs(w - rig.servo.bandwidth) <= 1e-9 * rig.servo.bandwidth:
        return []
    return [Override(label, "servo.bandwidth", w, "rad/s",
                     f"in force at the servo sample time {fmt(1e3 * ts)} ms: the servo design caps the rig's "
                     f"{fmt(rig.servo.bandwidth)} rad/s (servo.max_bandwidth_sampling / Ts and the motor's poles)")]


def study_parameters(run: StudyRun) -> list[dict[str, Any]]:
    """The kind's parameters as used, with where each came from (study file, default, ``[quick]``)."""
    import tomllib

    try:
        doc = tomllib.loads(Path(run.study.source).read_text("utf-8"))
    except (OSError, ValueError):
        doc = {}
    quick = set(doc.get("quick", {})) if run.study.quick else set()
    given = set(doc.get("study", {}))
    return [{"key": k, "value": v, "quick": k in quick, "source": "study file" if k in given else "default"}
            for k, v in run.study.params.items()]


def _toc(sections: list[str], figures: list[dict[str, Any]], tables: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for s in sections:
        children = []
        if s == "Figures":
            children = [{"id": f"fig-{f['name']}", "title": f"Figure {i + 1}"} for i, f in enumerate(figures)]
        elif s == "Tables":
            children = [{"id": f"table-{t['name']}-title", "title": f"Table {i + 1}. {t['title'][:70]}"
                         + ("…" if len(t["title"]) > 70 else "")} for i, t in enumerate(tables)]
        out.append({"id": _IDS[s], "title": s, "children": children})
    return out


# --------------------------------------------------------------------------- the report
def write_report(run: StudyRun, out_dir: str | Path, *, command: str = "", pdf: bool = True) -> Path:
    """Write the report of ``run`` under ``out_dir/<study name>/``; return the page path.

    Parameters
    ----------
    run
        The study run (a failed study gets a report that says why).
    out_dir
        The reports folder.
    command
        The command line, recorded in the provenance.
    pdf
        Render ``report.pdf`` (WeasyPrint).
    """
    study = run.study
    out = Path(out_dir) / study.name
    files = OutputSet(out)  # the report's files appear together, or an earlier report stays whole
    figures, tables = _figure_and_table_files(run, files)
    ctx = report_context(run, figures, tables, command, pdf)
    env = Environment(autoescape=select_autoescape(default=True, default_for_string=True))
    html = env.from_string(STUDY).render(**ctx)
    files.add_text("index.html", html)
    pages, overflows = None, []
    if pdf:
        from .pdf import render_pdf

        writer, pages, overflows = render_pdf(html, base_url=out)
        files.add("report.pdf", writer)
    data = report_data(run, ctx, tables, pages, sorted([*files.paths(), "data.json"]))
    data["pdf_layout_problems"] = overflows
    files.add_text("data.json", dumps(data) + "\n")
    earlier = _earlier_files(out)
    files.commit()
    _remove_stale(out, earlier, set(data["files"]))
    return out / "index.html"


def _figure_and_table_files(run: StudyRun, files: OutputSet) -> tuple[list[dict[str, Any]], list[Table]]:
    """Add the selected figures (SVG, PNG; each closed once drawn), tables (CSV) and ``cases.csv`` to ``files``."""
    import matplotlib.pyplot as plt

    res, study = run.result, run.study
    figures = []
    for f in (res.figures if res else ()):
        if f.family in study.figures:
            figures.append(_add_figure(f, files))
        plt.close(f.figure)
    tables = [t for t in (res.tables if res else ()) if t.name in study.tables]
    for t in tables:
        files.add_text(f"{t.name}.csv", table_csv(t))
    files.add_text("cases.csv", cases_csv(run))
    return figures, tables


def study_overrides(run: StudyRun) -> list[Override]:
    """The values the study uses in place of its rigs' files: the kind's, then the servo bandwidths in force."""
    overrides = [*(run.result.overrides if run.result else ())]
    for label, rig in run.study.rigs:
        seen = {(x.rig, x.key) for x in overrides}
        overrides += [o for o in servo_overrides(label, rig) if (o.rig, o.key) not in seen]
    return overrides


def marked_rig_rows(run: StudyRun, rigs: list[dict[str, Any]], overrides: list[Override]) -> list[dict[str, Any]]:
    """The rig table's rows, those a study value replaces marked ``overridden`` (and listed first), their
    cells showing the file's value and the value in force (``0.785 (file) → 0.05 in force``)."""
    by_key = {(o.rig, o.key): o for o in overrides}
    labels = [lab for lab, _ in run.study.rigs]
    rows = rig_rows(rigs)
    for row in rows:
        found = [by_key.get((lab, row["key"])) or by_key.get(("", row["key"])) for lab in labels]
        row["overridden"] = any(found)
        row["cells"] = [v if o is None else f"{fmt(v)} (file) → {fmt(o.value)} in force"
                        for v, o in zip(row["cells"], found, strict=True)]
    rows.sort(key=lambda r: not r["overridden"])  # the values the study changes first
    return rows


def report_context(run: StudyRun, figures: list[dict[str, Any]], tables: list[Table], command: str,
                   pdf: bool) -> dict[str, Any]:
    """Everything the study template shows (also the source of ``data.json``)."""
    study, res = run.study, run.result
    findings = res.findings if res else ()
    sections = [s for s in SECTIONS_OK if (s != "Figures" or figures) and (s != "Tables" or tables)
                and (s != "Findings" or findings)]
    verdict = study_verdict(run)
    overrides = study_overrides(run)
    rigs = _rig_sections(run)
    laid = [_table_layout(t) for t in tables]
    return {
        "title": study.title, "name": study.name, "kind": study.kind, "quick": study.quick, "status": run.status,
        "error": run.error, "traceback": run.traceback, "summary": res.summary if res else "",
        "findings": findings, "description": study.description, "figures": figures, "sections": sections,
        "tables": laid, "cases": list(run.outcomes.values()), "failed": list(run.outcomes.failed),
        "n_cached": run.outcomes.cached, "executor": run.executor, "seed": study.seed, "rigs": rigs,
        "prov": provenance(run, command), "css": CSS, "fmt": fmt, "has_pdf": pdf,
        "rig_rows": marked_rig_rows(run, rigs, overrides), "verdict": verdict,
        "executive": executive_of(run, verdict), "overrides": overrides, "params": study_parameters(run),
        "toc": _toc(sections, figures, laid), "sig": SIG_FIGS,
    }


def report_data(run: StudyRun, ctx: dict[str, Any], tables: list[Table], pages: int | None,
                files: list[str]) -> dict[str, Any]:
    """``data.json``: what the report shows, at full precision."""
    study, res, verdict = run.study, run.result, ctx["verdict"]
    return {
        "study": study.name, "title": study.title, "kind": study.kind, "quick": study.quick,
        "status": run.status, "verdict": {"status": verdict.status.value, "reason": verdict.reason},
        "executive": asdict(ctx["executive"]), "error": run.error, "summary": ctx["summary"],
        "findings": [{"text": f.text, "status": None if f.status is None else f.status.value, "reason": f.reason}
                     for f in ctx["findings"]], "description": study.description,
        "seed": study.seed, "study_key": run.study_key, "provenance": ctx["prov"], "sections": ctx["sections"],
        "pdf_pages": pages, "files": files,
        "figures": [{k: f[k] for k in ("family", "name", "caption")} for f in ctx["figures"]],
        "tables": {t.name: {"title": t.title, "columns": list(t.columns), "units": list(t.units),
                            "headers": list(t.headers), "rows": [list(r) for r in t.rows],
                            "landscape": lay["landscape"]} for t, lay in zip(tables, ctx["tables"], strict=True)},
        "overrides": [asdict(o) for o in ctx["overrides"]],
        "cases": [{"key": o.key, "ok": o.ok, "seed": o.seed, "runtime_s": o.runtime_s, "cached": o.cached,
                   "error": o.error} for o in run.outcomes.values()],
        "rigs": {r["label"]: {k: r[k] for k in ("source", "parameters", "assumptions", "audit")} for r in ctx["rigs"]},
        "data": finite_jsonable(dict(res.data) if res else {}),
    }


def _add_figure(f: FigureOut, files: OutputSet) -> dict[str, Any]:
    svg = figure_svg(f.figure)
    png = io.BytesIO()
    f.figure.savefig(png, format="png", dpi=120)  # drawn now: the figure is closed before the set is written
    data = png.getvalue()
    files.add_text(f"{f.name}.svg", svg)
    files.add(f"{f.name}.png", lambda fh: fh.write(data))
    return {"family": f.family, "name": f.name, "caption": f.caption, "svg": inline_svg(svg, f"f-{f.name}")}


def _earlier_files(out: Path) -> list[str]:
    """The files an earlier report in ``out`` listed (none if there is no readable one)."""
    try:
        return list(json.loads((out / "data.json").read_text("utf-8")).get("files", []))
    except (OSError, ValueError, AttributeError):
        return []


def _remove_stale(out: Path, earlier: list[str], keep: set[str]) -> None:
    """Remove files an earlier report of this study wrote that this one does not."""
    for name in earlier:
        if isinstance(name, str) and name not in keep and "/" not in name and (out / name).is_file():
            (out / name).unlink(missing_ok=True)


def report_is_current(out_dir: str | Path, name: str, key: str) -> bool:
    """Whether ``out_dir/<name>/`` holds a complete, successful report with study key ``key``."""
    folder = Path(out_dir) / name
    try:
        data = json.loads((folder / "data.json").read_text("utf-8"))
    except (OSError, ValueError):
        return False
    return (data.get("study_key") == key and data.get("status") == "ok"
            and all((folder / f).is_file() for f in data.get("files", ())) and (folder / "report.pdf").is_file())


# --------------------------------------------------------------------------- a study's last steps
@dataclass(frozen=True)
class ReportJob:
    """Assemble and report a computed study, possibly in another (local) process.

    ``plan_fn`` is the kind's plan function: pickled by reference, it imports (and so
    registers) the kind in the worker.
    """

    computed: Computed
    plan_fn: Callable[..., Any]
    out_dir: str
    command: str = ""
    pdf: bool = True


def finish_study(job: ReportJob) -> dict[str, Any]:
    """Assemble the study and write its report; return what the command line prints.

    If writing the full report fails, a report of the failure (no figures, tables or
    PDF) is written instead, so the study still shows in the index with its error.
    """
    run = assemble_study(job.computed, job.plan_fn)
    try:
        write_report(run, job.out_dir, command=job.command, pdf=job.pdf)
    except Exception as exc:  # replaced by a report of the failure
        import traceback

        msg = f"writing the report failed: {type(exc).__name__}: {exc}"
        run = replace(run, result=None, error=msg, traceback=traceback.format_exc())
        write_report(run, job.out_dir, command=job.command, pdf=False)
    return {
        "study": run.study.name, "status": run.status, "ok": run.ok, "error": run.error,
        "verdict": study_verdict(run).to_json(),
        "summary": run.result.summary if run.result else "", "wall_s": run.wall_s, "cases": len(run.outcomes),
        "cached": run.outcomes.cached, "failed_cases": [{"key": o.key, "error": o.error} for o in run.outcomes.failed],
        "report": str(Path(job.out_dir) / run.study.name / "index.html"),
        "pdf": str(Path(job.out_dir) / run.study.name / "report.pdf"),
    }


# --------------------------------------------------------------------------- the index
def index_entries(out_dir: str | Path) -> list[dict[str, Any]]:
    """One entry per ``out_dir/*/data.json`` (sorted by study name)."""
    entries = []
    for p in sorted(Path(out_dir).glob("*/data.json")):
        try:
            d = json.loads(p.read_text("utf-8"))
        except (OSError, ValueError):
            continue
        verdict = d.get("verdict") or {"status": "failed", "reason": "the report has no verdict (written by an "
                                                                     "older version: run the study again)"}
        reason = one_line(verdict.get("reason", ""))
        entries.append({"name": d["study"], "title": d.get("title", d["study"]), "status": d.get("status"),
                        "verdict": verdict["status"], "reason": reason, "summary": d.get("summary", ""),
                        "quick": d.get("quick", False),
                        "wall_s": d.get("provenance", {}).get("wall_s", 0.0), "pdf": d.get("pdf_pages") is not None,
                        "date": d.get("provenance", {}).get("date", "")})
    return entries


def one_line(text: str, limit: int = 220) -> str:
    """``text`` on one line, cut at ``limit`` characters (with an ellipsis)."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


def write_index(out_dir: str | Path) -> Path:
    """``out_dir/index.html`` linking every study report found, with its one-line result and status."""
    env = Environment(autoescape=select_autoescape(default=True, default_for_string=True))
    date = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    bench = (Path(out_dir) / "bench" / "index.html").is_file()
    html = env.from_string(INDEX).render(entries=index_entries(out_dir), css=CSS, date=date, bench=bench)
    return write_text_atomic(Path(out_dir) / "index.html", html)
