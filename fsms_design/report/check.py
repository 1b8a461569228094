"""Checks of generated reports (run by the tests and by CI after ``make studies QUICK=1``).

For every study folder (one with a ``data.json``) and for ``reports/index.html``:

- the HTML parses (``html.parser``) with balanced tags and unique ids, and every link
  and reference resolves: relative files exist, ``#fragments`` name an id on the page,
  no resource is loaded from outside;
- every figure is inline (one ``<svg>`` per figure) and its SVG (valid XML) and PNG files
  exist; the page's sections are those listed in ``data.json``;
- every number shown in a table equals the value in ``data.json`` (as formatted) and the
  CSV file holds exactly the ``data.json`` values; the one-line result matches;
- the text agrees with the tables (:func:`text_table_problems`): a number the headline, a finding
  or the executive answer states right after a table column's name (``peak voltage 12.3 V``,
  ``solve max = 37.1 ms``) must equal a cell of that column to the precision the text shows;
- the PDF opens (pypdf), has the recorded number of pages and its outline lists every section;
- its rendered pages (:mod:`.pages`, pypdfium2) have no ink in the margins outside the running header and footer,
  and show every column header of the page's tables (a note says when pypdfium2 is missing);
- the index links every study and shows its one-line result and its verdict.

``python -m fsms_design.report.check [DIR]`` (or ``fsms-design study --check --out DIR``)
prints the problems and exits 1 if there are any.
"""

from __future__ import annotations

import csv
import json
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from html.parser import HTMLParser
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from .pages import pages_note, rendered_page_problems
from .writer import csv_cell, fmt

_VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}
_PNG = b"\x89PNG\r\n\x1a\n"


def _squash(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


class PageParser(HTMLParser):
    """Collects what the checks need from one page: structure, ids, links, tables, headings."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.problems: list[str] = []
        self.ids: list[str] = []
        self.links: list[tuple[str, str, str]] = []  # (tag, attribute, value)
        self.svg_count = 0
        self.h2: list[str] = []
        self.title = ""
        self.tables: dict[str, list[list[str]]] = {}
        self.headers: dict[str, list[str]] = {}  # table -> texts of its <th> cells
        self.row_ids: dict[str, list[str]] = {}
        self.texts: dict[str, str] = {}  # id -> text of elements with an id (spans, tds)
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._capture: list[tuple[str, int, list[str]]] = []
        self._in: dict[str, list[str]] = {"h2": [], "title": []}
        self._active: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._start(tag, attrs)
        if tag not in _VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._start(tag, attrs)
        if tag not in _VOID:
            self._end_effects(tag)

    def _start(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: (v or "") for k, v in attrs}
        if "id" in a:
            self.ids.append(a["id"])
        for key in ("href", "xlink:href", "src"):
            if key in a:
                self.links.append((tag, key, a[key]))
        if tag == "svg" and "svg" not in self.stack:
            self.svg_count += 1
        if tag == "table":
            self._table = a.get("id") or f"#anon{len(self.tables)}"
            self.tables[self._table] = []
            self.headers[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
            self.row_ids.setdefault(self._table, []).append(a.get("id", ""))
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []
        if tag in self._in:
            self._in[tag] = []
            self._active.append(tag)
        if "id" in a and tag in ("span", "td", "p"):
            self._capture.append((a["id"], len(self.stack), []))

    def handle_endtag(self, tag: str) -> None:
        if tag in _VOID:
            return
        if not self.stack:
            self.problems.append(f"closing </{tag}> without an open tag")
            return
        if self.stack[-1] != tag:
            self.problems.append(f"</{tag}> closes <{self.stack[-1]}> (open: {'/'.join(self.stack[-4:])})")
            if tag in self.stack:
                while self.stack and self.stack[-1] != tag:
                    self.stack.pop()
        if self.stack:
            self.stack.pop()
        self._end_effects(tag)

    def _end_effects(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None and self._table is not None:
            rows = self.tables[self._table]
            if rows:
                rows[-1].append(_squash("".join(self._cell)))
            if tag == "th":
                self.headers[self._table].append(_squash("".join(self._cell)))
            self._cell = None
        elif tag == "table":
            self._table = None
        if tag in self._in and tag in self._active:
            self._active.remove(tag)
            text = _squash("".join(self._in[tag]))
            if tag == "h2":
                self.h2.append(text)
            else:
                self.title = text
        while self._capture and self._capture[-1][1] > len(self.stack):
            ident, _, buf = self._capture.pop()
            self.texts[ident] = _squash("".join(buf))

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)
        for tag in self._active:
            self._in[tag].append(data)
        for _, _, buf in self._capture:
            buf.append(data)

    def close(self) -> None:
        super().close()
        if self.stack:
            self.problems.append(f"unclosed tags at the end: {'/'.join(self.stack)}")


def parse_page(path: Path) -> PageParser:
    """Parse one HTML file."""
    p = PageParser()
    p.feed(path.read_text("utf-8"))
    p.close()
    return p


def _link_problems(page: PageParser, folder: Path, root: Path) -> list[str]:
    out = []
    ids = set(page.ids)
    dup = sorted({i for i in page.ids if page.ids.count(i) > 1})
    if dup:
        out.append(f"duplicate ids {dup[:5]}")
    for tag, attr, value in page.links:
        url = urlparse(value)
        if url.scheme in ("http", "https", "ftp", "file") or value.startswith("//"):
            if attr == "src" or tag in ("link", "script"):
                out.append(f"<{tag} {attr}={value!r}> loads an external resource (the page must be self-contained)")
            continue
        if url.scheme in ("data", "mailto"):
            continue
        if not url.path:
            if url.fragment and url.fragment not in ids:
                out.append(f"<{tag} {attr}={value!r}>: no element with id {url.fragment!r}")
            continue
        target = (folder / unquote(url.path)).resolve()
        if not target.is_file():
            out.append(f"<{tag} {attr}={value!r}>: {target} does not exist")
        elif not target.is_relative_to(root.resolve()):
            out.append(f"<{tag} {attr}={value!r}>: points outside the reports folder")
    return out


def _table_problems(name: str, spec: dict[str, Any], page: PageParser, folder: Path) -> list[str]:
    out = []
    rows_html = page.tables.get(f"table-{name}")
    if rows_html is None:
        return [f"table {name}: not on the page"]
    if not rows_html or rows_html[0] != spec["headers"]:
        out.append(f"table {name}: headers {rows_html[:1]} differ from data.json {spec['headers']}")
    body = rows_html[1:]
    if len(body) != len(spec["rows"]):
        out.append(f"table {name}: {len(body)} rows on the page, {len(spec['rows'])} in data.json")
    for i, (shown, row) in enumerate(zip(body, spec["rows"], strict=False)):
        want = [fmt(v) for v in row]
        if shown != want:
            out.append(f"table {name} row {i + 1}: page shows {shown}, data.json has {want}")
            break
    try:
        with open(folder / f"{name}.csv", newline="", encoding="utf-8") as fh:
            rows_csv = list(csv.reader(fh))
    except OSError as exc:
        return [*out, f"table {name}: CSV unreadable ({exc})"]
    if not rows_csv or rows_csv[0] != spec["headers"]:
        out.append(f"table {name}: CSV headers {rows_csv[:1]} differ from data.json")
    if [[csv_cell(v) for v in r] for r in spec["rows"]] != rows_csv[1:]:
        out.append(f"table {name}: CSV values differ from data.json")
    return out


_NUMBER = r"([-−+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"


def _tolerance(text: str) -> float:
    """Half a unit in the last digit ``text`` shows (``0.761`` -> 5e-4, ``2.98e-10`` -> 5e-13)."""
    mant, _, exp = text.lower().partition("e")
    decimals = len(mant.partition(".")[2])
    return 0.5 * 10.0 ** (-decimals + (int(exp) if exp else 0))


#: What follows a number when it is a dimensional quantity (SI units and their usual prefixes as the reports
#: print them): a dimensionless column does not state it.
_UNIT_WORD = r"(?:[mµnkM]?(?:s|m|V|A|N|W|Hz|kg|g|rad|deg|°)(?:/s2?|\^\d|²)?|rad/s|m\^4|kg/m|N/m|N s/m|kg m\^2)"


def stated_numbers(text: str, column: str, unit: str) -> list[str]:
    """Numbers ``text`` states for ``column``: the column's name, an optional ``=``, ``:``, ``≈``, ``of`` or
    ``is``, then a number not followed by another unit than ``unit`` (e.g. "peak voltage 12.3 V")."""
    pat = (re.escape(column) + r"(?![\w|])\s*(?:=|:|≈|of|is)?\s*" + _NUMBER
           + r"(?![\d.])\s*([^\s,;.)]*)")
    out = []
    for m in re.finditer(pat, text, flags=re.IGNORECASE):
        num, after = m.group(1), m.group(2)
        if unit and unit != "1" and after and after != unit and re.match(r"[A-Za-zµ°%]", after):
            continue  # another quantity (e.g. "settling 2 cycles" against a column in s)
        if unit in ("", "1") and after and re.fullmatch(_UNIT_WORD, after):
            continue  # a dimensionless column against a number with a unit ("first mode 15.3 rad/s")
        out.append(num.replace("−", "-"))
    return out


def text_table_problems(texts: Sequence[str], tables: dict[str, Any]) -> list[str]:
    """Numbers the text states for a table column that no cell of that column shows (see the module docstring).

    A text that names a row's key cells (its text cells before the first number, e.g. the rig
    and the law) is compared with those rows only; otherwise with every row.
    """
    out = []
    for name, spec in tables.items():
        rows = spec["rows"]
        cols, units = spec["columns"], spec["units"]
        numeric = [j for j in range(len(cols)) if any(isinstance(r[j], int | float) and not isinstance(r[j], bool)
                                                      for r in rows)]
        first_num = min(numeric, default=len(cols))
        for text in texts:
            low = text.lower()
            named = [r for r in rows if all(str(r[k]).lower() in low for k in range(first_num)
                                            if isinstance(r[k], str) and r[k])]
            candidates = named if named and first_num else rows
            for j in numeric:
                if len(cols[j]) < 4:  # "n", "ζ", "f": too short to be a label in running text
                    continue
                for num in stated_numbers(text, cols[j], units[j]):
                    value, tol = float(num), _tolerance(num)
                    cells = [r[j] for r in candidates if isinstance(r[j], int | float) and not isinstance(r[j], bool)]
                    if cells and not any(abs(c - value) <= tol * (1 + 1e-9) + 1e-12 * abs(value) for c in cells):
                        shown = ", ".join(fmt(c) for c in cells[:6])
                        out.append(f"text states {cols[j]} {num} but table {name} column "
                                   f"{spec['headers'][j]!r} shows {shown}: {text[:90]!r}")
    return out


def _pdf_problems(path: Path, data: dict[str, Any]) -> list[str]:
    try:
        from pypdf import PdfReader

        reader = PdfReader(str(path))
        pages = len(reader.pages)
        titles = [_squash(o.title) for o in _flat_outline(reader.outline)]
        first = _squash(reader.pages[0].extract_text() or "")
        # With PDFium the rendered-page check reads every page's text within its box (a stricter test of lost
        # columns, and ten times faster than pypdf's extraction); without it, pypdf's text of every page.
        every = None if pages_note() is None else \
            "".join(_squash(p.extract_text() or "") for p in reader.pages).replace(" ", "")
    except Exception as exc:  # any failure to read is the finding
        return [f"report.pdf does not open: {type(exc).__name__}: {exc}"]
    out = [f"report.pdf: {o}" for o in data.get("pdf_layout_problems", [])]
    if every is not None:
        out += _lost_columns(data, every)
    if data.get("pdf_pages") is not None and pages != data["pdf_pages"]:
        out.append(f"report.pdf has {pages} pages, data.json says {data['pdf_pages']}")
    missing = [s for s in data.get("sections", []) if s not in titles]
    if missing:
        out.append(f"report.pdf outline lacks the sections {missing}")
    if _squash(data["title"])[:40].replace(" ", "") not in first.replace(" ", ""):
        out.append("report.pdf: the first page does not show the study title")
    return out


def _lost_columns(data: dict[str, Any], text: str) -> list[str]:
    """Tables of ``data.json`` with a column header missing from ``text`` (the PDF's, spaces removed)."""
    out = []
    for name, spec in data.get("tables", {}).items():
        lost = [h for h in spec["headers"] if _squash(h).replace(" ", "") not in text]
        if lost:
            out.append(f"report.pdf: table {name} lacks the column(s) {lost} (cut at the page edge?)")
    return out


def _flat_outline(items: Sequence[Any]) -> list[Any]:
    out = []
    for it in items:
        if isinstance(it, list):
            out += _flat_outline(it)
        else:
            out.append(it)
    return out


def check_study_report(folder: str | Path, root: str | Path | None = None) -> list[str]:
    """Problems with one study report folder (empty list: all checks pass)."""
    folder = Path(folder)
    root = Path(root) if root else folder.parent
    try:
        data = json.loads((folder / "data.json").read_text("utf-8"))
    except (OSError, ValueError) as exc:
        return [f"{folder}/data.json: unreadable ({exc})"]
    out = []
    expected = {"index.html", "data.json", "cases.csv"}
    if data.get("pdf_pages") is not None:
        expected.add("report.pdf")
    expected |= {f"{f['name']}.{ext}" for f in data["figures"] for ext in ("svg", "png")}
    expected |= {f"{t}.csv" for t in data["tables"]}
    out += [f"{name}: listed or expected but missing" for name in sorted(expected | set(data["files"]))
            if not (folder / name).is_file()]
    page = parse_page(folder / "index.html")
    out += [f"index.html: {p}" for p in page.problems + _link_problems(page, folder, root)]
    if page.title != _squash(data["title"]):
        out.append(f"index.html: <title> {page.title!r} is not the study title")
    if page.h2 != data["sections"]:
        out.append(f"index.html: sections {page.h2} differ from data.json {data['sections']}")
    if page.svg_count != len(data["figures"]):
        out.append(f"index.html: {page.svg_count} inline SVG figures, data.json lists {len(data['figures'])}")
    for f in data["figures"]:
        if f"fig-{f['name']}" not in page.ids:
            out.append(f"index.html: figure {f['name']} is not on the page")
        out += _figure_file_problems(folder, f["name"])
    for name, spec in data["tables"].items():
        out += [f"index.html: {p}" for p in _table_problems(name, spec, page, folder)]
    if data.get("summary") and page.texts.get("summary-text") != _squash(data["summary"]):
        out.append(f"index.html: one-line result {page.texts.get('summary-text')!r} differs from data.json")
    texts = [data.get("summary", ""), *[f["text"] for f in data.get("findings", [])],
             (data.get("executive") or {}).get("answer", "")]
    out += text_table_problems([t for t in texts if t], data["tables"])
    out += _cases_problems(folder, data)
    if data.get("pdf_pages") is not None and (folder / "report.pdf").is_file():
        out += _pdf_problems(folder / "report.pdf", data)
        out += rendered_page_problems(folder / "report.pdf", page.headers)
    return [f"{folder.name}: {p}" for p in out]


def _figure_file_problems(folder: Path, name: str) -> list[str]:
    out = []
    try:
        ET.fromstring((folder / f"{name}.svg").read_bytes())
    except (OSError, ET.ParseError) as exc:
        out.append(f"{name}.svg: not valid SVG/XML ({exc})")
    try:
        if (folder / f"{name}.png").read_bytes()[:8] != _PNG:
            out.append(f"{name}.png: not a PNG file")
    except OSError as exc:
        out.append(f"{name}.png: unreadable ({exc})")
    return out


def _cases_problems(folder: Path, data: dict[str, Any]) -> list[str]:
    try:
        with open(folder / "cases.csv", newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        return [f"cases.csv unreadable ({exc})"]
    got = [(r["case"], r["status"] == "ok", int(r["seed"])) for r in rows]
    want = [(c["key"], c["ok"], c["seed"]) for c in data["cases"]]
    return [] if got == want else ["cases.csv differs from the cases in data.json"]


def check_index(root: str | Path) -> list[str]:
    """Problems with ``root/index.html``: every study linked, with its result and status."""
    root = Path(root)
    if not (root / "index.html").is_file():
        return [f"{root}/index.html: missing"]
    page = parse_page(root / "index.html")
    out = [f"index.html: {p}" for p in page.problems + _link_problems(page, root, root)]
    rows = dict(zip(page.row_ids.get("studies", []), page.tables.get("studies", []), strict=True))
    hrefs = {v for _, _, v in page.links}
    for p in sorted(root.glob("*/data.json")):
        try:
            d = json.loads(p.read_text("utf-8"))
        except (OSError, ValueError):
            out.append(f"{p}: unreadable")
            continue
        name = d["study"]
        if f"{name}/index.html" not in hrefs:
            out.append(f"index.html: no link to {name}/index.html")
        row = rows.get(f"study-{name}")
        if row is None:
            out.append(f"index.html: no row for study {name}")
            continue
        if row[3] != _squash(d.get("summary", "")):
            out.append(f"index.html: result of {name} {row[3]!r} differs from its data.json")
        want = (d.get("verdict") or {}).get("status")
        if row[1] != want:
            out.append(f"index.html: status of {name} {row[1]!r} but data.json says {want!r}")
        if d.get("status") != "ok" and row[1] == "ok":
            out.append(f"index.html: {name} shows ok but the study ended {d.get('status')!r}")
    if (root / "bench" / "index.html").is_file() and "bench/index.html" not in hrefs:
        out.append("index.html: no link to the benchmark report bench/index.html")
    return out


def check_reports(root: str | Path = "reports", expect: Sequence[str] = ()) -> list[str]:
    """Every problem under ``root``: the index and each study folder; ``expect``: study names that must exist."""
    root = Path(root)
    out = check_index(root)
    folders = sorted(p.parent for p in root.glob("*/data.json"))
    names = {f.name for f in folders}
    out += [f"{n}: no report (expected)" for n in expect if n not in names]
    for f in folders:
        out += check_study_report(f, root)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m fsms_design.report.check [DIR]``: print problems, exit 1 if any."""
    args = list(sys.argv[1:] if argv is None else argv)
    root = Path(args[0]) if args else Path("reports")
    problems = check_reports(root)
    for p in problems:
        print(p, file=sys.stderr)
    n = len(list(root.glob("*/data.json")))
    if note := pages_note():
        print(note)
    print(f"checked {n} report(s) under {root}: {len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
