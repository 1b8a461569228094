"""Reports: a study's tables, figures and data written under ``reports/<study>/``.

Every file is written atomically.  The HTML page is self-contained (figures embedded as
SVG) and lists the full rig parameters with units and which values are assumptions.
"""

from __future__ import annotations

import csv
import datetime as _dt
import html
import io
import platform
import subprocess
from pathlib import Path
from typing import Any

from jinja2 import Environment, select_autoescape

from . import __version__
from .config import load_rig
from .io import dumps, write_atomic, write_text_atomic
from .studies import StudyResult, Table

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{ r.title }}</title>
<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}
table{border-collapse:collapse;font-size:0.85em;margin:1em 0}td,th{border:1px solid #bbb;padding:2px 6px}
th{background:#eee}.assume{color:#a05000}figure{margin:1em 0}</style></head><body>
<h1>{{ r.title }}</h1>
<p><b>Result:</b> {{ r.summary }}</p>
<p>Study <code>{{ r.name }}</code>; run {{ date }}; run time {{ '%.2f'|format(r.runtime_s) }} s;
fsms-design {{ version }}; git {{ commit }}; Python {{ python }}.</p>
{% for name, svg in figures %}<figure id="fig-{{ name }}">{{ svg|safe }}<figcaption>{{ name }}
 (<a href="{{ name }}.svg">SVG</a>, <a href="{{ name }}.png">PNG</a>)</figcaption></figure>{% endfor %}
{% for t in r.tables %}<h2 id="table-{{ t.name }}">{{ t.title }}</h2>
<p><a href="{{ t.name }}.csv">{{ t.name }}.csv</a></p>
<table><tr>{% for c in t.columns %}<th>{{ c }}</th>{% endfor %}</tr>
{% for row in t.rows %}<tr>{% for v in row %}<td>{{ fmt(v) }}</td>{% endfor %}</tr>{% endfor %}</table>
{% endfor %}
<h2>Rig parameters</h2>
{% for rig in rigs %}<h3>{{ rig.name }}</h3><table><tr><th>key</th><th>value</th><th>unit</th>
<th>description</th><th>assumption</th></tr>{% for row in rig.rows %}<tr><td>{{ row.key }}</td>
<td>{{ fmt(row.value) }}</td><td>{{ row.unit }}</td><td>{{ row.description }}</td>
<td class="assume">{{ row.assumption or '' }}</td></tr>{% endfor %}</table>{% endfor %}
<p>Data: <a href="data.json">data.json</a></p>
</body></html>
"""


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


def git_commit() -> str:
    """Short commit of the working tree, or ``unknown``."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=False)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _svg(fig: Any) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _csv(table: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table.columns)
    for row in table.rows:
        w.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row])
    return buf.getvalue()


def write_report(res: StudyResult, out_dir: str | Path) -> Path:
    """Write ``index.html``, figures (SVG, PNG), tables (CSV) and ``data.json``; return the page path."""
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = []
    for name, fig in res.figures.items():
        svg = _svg(fig)
        write_text_atomic(out / f"{name}.svg", svg)
        write_atomic(out / f"{name}.png", lambda fh, f=fig: f.savefig(fh, format="png", dpi=110))
        figures.append((name, svg))
        plt.close(fig)
    for t in res.tables:
        write_text_atomic(out / f"{t.name}.csv", _csv(t))
    data = {"study": res.name, "summary": res.summary, "runtime_s": res.runtime_s,
            "tables": {t.name: {"columns": list(t.columns), "rows": [list(r) for r in t.rows]}
                       for t in res.tables},
            "data": res.data}
    write_text_atomic(out / "data.json", dumps(_nan_to_none(data)) + "\n")
    rigs = [{"name": name, "rows": load_rig(name).describe()} for name in res.rigs]
    env = Environment(autoescape=select_autoescape(default=True))
    page = env.from_string(_PAGE).render(
        r=res, figures=figures, rigs=rigs, fmt=_fmt, version=__version__, commit=git_commit(),
        python=platform.python_version(), date=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    )
    return write_text_atomic(out / "index.html", page)


def _nan_to_none(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _nan_to_none(obj.tolist())
    if isinstance(obj, float) and obj != obj:
        return None
    return obj


def write_index(entries: list[tuple[str, str, str]], out_dir: str | Path) -> Path:
    """``reports/index.html`` linking each study (name, title, one-line result)."""
    rows = "\n".join(
        f'<tr><td><a href="{html.escape(n)}/index.html">{html.escape(n)}</a></td>'
        f"<td>{html.escape(t)}</td><td>{html.escape(s)}</td></tr>" for n, t, s in entries)
    page = ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>fsms-design reports"
            "</title></head><body><h1>fsms-design reports</h1><table border=\"1\"><tr><th>study</th>"
            f"<th>title</th><th>result</th></tr>{rows}</table></body></html>\n")
    return write_text_atomic(Path(out_dir) / "index.html", page)
