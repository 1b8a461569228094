"""The rendered-page checks of report PDFs (fsms_design.report.pages): ink outside the text area, lost columns.

Each synthetic report is the workbench's own stylesheet (``templates.CSS``, its ``@page`` rules) rendered by
its own PDF path (``report.pdf.write_pdf``, WeasyPrint), then rasterised by PDFium as the checker does.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from fsms_design.cli import main as cli_main
from fsms_design.report import pages
from fsms_design.report.check import main as check_main
from fsms_design.report.check import parse_page
from fsms_design.report.pages import PageFrame, ink_problems, lost_headers, page_frame, rendered_page_problems
from fsms_design.report.pdf import write_pdf
from fsms_design.report.templates import A4_MM, CSS, PAGE_MARGINS_MM

pytest.importorskip("pypdfium2")

#: One pixel at the checker's resolution [mm]: the precision of a position the check reports.
PX_MM = 25.4 / pages.DPI


def _report(tmp_path: Path, body: str, name: str = "r") -> tuple[Path, dict[str, list[str]]]:
    """``body`` as a report page (title, stylesheet) rendered to ``name``.pdf; the page's ``<th>`` texts."""
    html = (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>T</title><style>{CSS}</style>'
            f"</head><body><h1>Synthetic report {name}</h1>{body}</body></html>")
    (tmp_path / f"{name}.html").write_text(html, "utf-8")
    write_pdf(html, tmp_path / f"{name}.pdf")
    return tmp_path / f"{name}.pdf", parse_page(tmp_path / f"{name}.html").headers


def _table(headers: list[str], rows: int = 3, style: str = "", cell: str = "1.23", ident: str = "table-t") -> str:
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f'<td class="num">{cell}</td>' for _ in headers) + "</tr>" for _ in range(rows))
    return f'<table id="{ident}" style="{style}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _bar(width: str) -> str:
    """A black bar ``width`` wide and 10 mm high: ink right up to where the text area ends (``100%``)."""
    return f'<div style="background:#000;height:10mm;width:{width}"></div>'


def test_a_report_that_fits_has_no_problems(tmp_path: Path) -> None:
    """Ink right up to the text area's edges (a full-width black bar, a full-width table, a landscape table),
    headers wrapped over several lines of a narrow column (and hyphenated at ``servo-loop``): no problem.
    So the margins the check uses are those the CSS lays the pages out with, on both orientations."""
    narrow = _table(["ζ servo-loop model [1]", "realised damping ratio [1]", "key"], ident="table-n",
                    style="width:40mm;table-layout:fixed")
    wide = _table([f"quantity {i} [ms]" for i in range(14)], cell="1234.5", ident="table-w")
    body = (_bar("100%") + _table(["a", "b"], style="width:100%") + narrow
            + f'<section class="landscape"><h3>wide</h3>{_bar("100%")}{wide}</section>')
    pdf, headers = _report(tmp_path, body)
    assert "quantity 13 [ms]" in headers["table-w"] and headers["table-n"][0] == "ζ servo-loop model [1]"
    assert rendered_page_problems(pdf, headers) == []


@pytest.mark.parametrize("landscape", [False, True])
def test_ink_beyond_the_text_area_is_found_where_it_is(tmp_path: Path, landscape: bool) -> None:
    """A bar 4 mm wider than the text area: ink in the right margin, reported 4 mm beyond the text area (to
    a pixel, 0.56 mm, the resolution of the rendered page) at the bar's height."""
    bar = _bar("calc(100% + 4mm)")
    pdf, headers = _report(tmp_path, f'<section class="landscape">{bar}</section>' if landscape else bar)
    problems = rendered_page_problems(pdf, headers)
    page = 2 if landscape else 1  # the landscape section starts a page after the title's
    assert len(problems) == 1 and f"page {page}:" in problems[0] and "right margin" in problems[0], problems
    assert ("landscape" in problems[0]) == landscape
    beyond = float(re.search(r"up to ([\d.]+) mm beyond", problems[0]).group(1))
    assert beyond == pytest.approx(4.0, abs=PX_MM + 0.05)  # + 0.05: the message rounds to 0.1 mm


def test_a_table_too_wide_for_the_page_is_reported(tmp_path: Path) -> None:
    """A cell that cannot wrap (``white-space:nowrap``) widens its table past the right margin."""
    cell = "unbreakable-" * 24
    pdf, headers = _report(tmp_path, _table(["case", "note"], cell=cell, style="white-space:nowrap"))
    problems = rendered_page_problems(pdf, headers)
    assert any("page 1: ink in the right margin" in p for p in problems), problems


def test_a_column_pushed_off_the_page_is_lost(tmp_path: Path) -> None:
    """Fourteen unwrappable columns in portrait: the last ones are drawn beyond the page's right edge, where
    no reader sees them; their headers are missing from the text the pages show (the PDF still holds it)."""
    cols = [f"column{i}header" for i in range(14)]
    pdf, headers = _report(tmp_path, _table(cols, cell="123456.789", style="white-space:nowrap"))
    problems = rendered_page_problems(pdf, headers)
    lost = [p for p in problems if "is not in the PDF" in p]
    assert "report.pdf: column 'column13header' of table 'table-t' is not in the PDF" in lost, problems
    assert "column 'column0header'" not in " ".join(lost)
    assert any("right margin" in p for p in problems)


def test_lost_headers_normalises_line_breaks_and_hyphens() -> None:
    """A header broken over lines (PDFium's marks of a hyphen at a line end: U+0002, U+FFFE) still matches;
    a missing one is named with its table."""
    text = "ζ\r\nservo\x02loop\r\nmodel\r\n[1]\r\nrealised\r\ndamping servo\ufffeloop µs"
    assert lost_headers(text, {"t": ["ζ servo-loop model [1]", "realised damping", "servo-loop μs"]}) == []
    assert lost_headers(text, {"t": ["settling time", ""]}) == ["column 'settling time' of table 't' is not in "
                                                                 "the PDF"]


def test_ink_in_the_margins_on_a_synthetic_page() -> None:
    """Pixels placed on a blank A4 page: ink in the running header's band is allowed, in the margins not,
    and the reported position is the pixel's (x, y) to a pixel."""
    frame = page_frame(*A4_MM)
    px = pages.DPI / 25.4
    gray = np.full((round(A4_MM[1] * px), round(A4_MM[0] * px)), 255, np.uint8)

    def dot(x_mm: float, y_mm: float) -> list[str]:
        g = gray.copy()
        g[int(y_mm * px), int(x_mm * px)] = 0
        return ink_problems(g, frame)

    top, right, bottom, left = PAGE_MARGINS_MM["portrait"]
    assert frame.text == (left, top, A4_MM[0] - right, A4_MM[1] - bottom)
    assert dot(100, 100) == [] and dot(20, top / 2) == [] and dot(150, A4_MM[1] - bottom / 2) == []
    assert dot(left - 0.1, 50) == [] and dot(A4_MM[0] - right + 0.1, 50) == []  # within the border's slack
    (p,) = dot(5.0, 120.0)
    i, j = int(5.0 * px), int(120.0 * px)  # the pixel's column and row: where it is, to a pixel
    assert "left margin" in p and f"x {i / px:.1f}–{(i + 1) / px:.1f} mm" in p
    assert f"y {j / px:.1f}–{(j + 1) / px:.1f} mm" in p and f"up to {left - i / px:.1f} mm beyond" in p
    (p,) = dot(100.0, 2.0)  # above the running header
    assert "top margin outside the running header" in p
    (p,) = dot(100.0, A4_MM[1] - bottom + 2.0)  # between the text area and the footer's band
    assert "bottom margin outside the running footer" in p
    wide = page_frame(A4_MM[1], A4_MM[0])  # landscape: its own (smaller) top margin
    assert isinstance(wide, PageFrame) and wide.orientation == "landscape"
    assert wide.text[1] == PAGE_MARGINS_MM["landscape"][0] < top
    g = np.ascontiguousarray(gray.T)
    g[int(top * px - 1), 100] = 0  # in the text area of a landscape page, in the margin of a portrait one
    assert ink_problems(g, wide) == []
    g[int(1.0 * px), 100] = 0
    (p,) = ink_problems(g, wide)
    assert "top margin" in p and "landscape page" in p


def test_without_pypdfium2_the_check_says_it_skipped(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """No pypdfium2: the two checks are skipped (no problems from them) and the output says so in one line."""
    assert pages.pages_note() is None
    monkeypatch.setattr(pages, "_pdfium", lambda: None)
    assert rendered_page_problems(tmp_path / "absent.pdf", {"t": ["x"]}) == []
    (tmp_path / "index.html").write_text('<!DOCTYPE html><html><head><title>i</title></head><body>'
                                         '<table id="studies"><tbody></tbody></table></body></html>')
    assert check_main([str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and out[0].startswith("note: pypdfium2 is not installed") and "skipped" in out[0]
    assert cli_main(["study", "--check", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == out[0]
    assert cli_main(["study", "--check", "--json", "--out", str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out)["notes"] == [out[0]]
