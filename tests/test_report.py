"""Reports: what a study folder holds, the checks CI runs on it (and that they catch damage), the plots."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fsms_design.decay import decay_time, peak_envelope
from fsms_design.plots import (
    DEFAULT_ZETAS,
    decay_envelope,
    distribution_figure,
    ecdf,
    line_figure,
    pole_map,
)
from fsms_design.report import check_reports, check_study_report, write_index, write_report
from fsms_design.report.check import parse_page
from fsms_design.report.writer import csv_cell, fmt, inline_svg
from fsms_design.studies import load_study, run_study

from .test_studies_toy import write_toy


@pytest.fixture(scope="module")
def reports(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One reports folder: a toy study with a failed case (two figures, a table) and its index."""
    root = tmp_path_factory.mktemp("reports")
    extra = 'count = 3\nfail = ["c2"]\nquestion = "Does the toy fail where told?"'
    run = run_study(load_study(write_toy(root.parent, "toyrep", extra=extra)))
    write_report(run, root / "out", command="fsms-design study toyrep")
    write_index(root / "out")
    return root / "out"


@pytest.fixture
def copy(reports: Path, tmp_path: Path) -> Path:
    """A private copy of the reports folder to damage."""
    return Path(shutil.copytree(reports, tmp_path / "out"))


def test_report_contents_and_checks_pass(reports: Path) -> None:
    folder = reports / "toyrep"
    data = json.loads((folder / "data.json").read_text())
    assert check_reports(reports, expect=["toyrep"]) == []
    assert data["status"] == "failed cases"
    assert sorted(data["files"]) == sorted(["cases.csv", "data.json", "index.html", "poles.png", "poles.svg",
                                            "report.pdf", "trace.png", "trace.svg", "values.csv"])
    html = (folder / "index.html").read_text()
    # self-contained: no stylesheet or image fetched, figures inline
    assert "<link" not in html and "<img" not in html and html.count("<svg") == 2
    # the failed case with its error and traceback; rig parameters with units and assumptions; provenance
    assert "deliberate failure of c2" in html and "Traceback of unitau/c2" in html
    assert "beam.length" in html and "kg m^2" in html and "not given; uniform rod" in html
    assert "numpy" in data["provenance"]["packages"] and data["provenance"]["git"]
    assert any(f["level"] == "warning" for f in data["rigs"]["unitau"]["audit"])
    assert [c["key"] for c in data["cases"]] == ["unitau/c0", "unitau/c1", "unitau/c2"]
    assert all(isinstance(c["seed"], int) for c in data["cases"])
    page = parse_page(folder / "index.html")
    assert page.h2 == data["sections"] == [
        "Executive summary", "Findings", "Figures", "Tables", "Conclusion and caveats",
        "Appendix A. Values in force", "Appendix B. Cases",
        "Appendix C. Parameter audit", "Appendix D. Rig parameters", "Appendix E. Provenance"]
    # a failed case makes the study's verdict failed, whatever its findings say; the executive block says so
    assert data["verdict"]["status"] == "failed" and "1 of 3 cases failed" in data["verdict"]["reason"]
    assert any("1 of 3 cases failed" in c for c in data["executive"]["caveats"])
    assert data["executive"]["question"] == "Does the toy fail where told?"  # the study file's own question
    for anchor in ('href="#executive"', 'href="#fig-trace"', 'href="#table-values-title"', 'href="#provenance"'):
        assert anchor in html  # the table of contents
    assert len(set(page.ids)) == len(page.ids)  # the two inline SVGs' ids were prefixed apart
    index = (reports / "index.html").read_text()
    assert "toyrep/index.html" in index and "1 of 3 cases failed" in index
    assert 'class="status status-failed">failed<' in index


def test_pdf_has_the_sections_and_pages(reports: Path) -> None:
    from pypdf import PdfReader

    data = json.loads((reports / "toyrep" / "data.json").read_text())
    reader = PdfReader(str(reports / "toyrep" / "report.pdf"))
    assert len(reader.pages) == data["pdf_pages"] >= 3
    titles = []
    stack = list(reader.outline)
    while stack:
        item = stack.pop(0)
        if isinstance(item, list):
            stack = item + stack
        else:
            titles.append(item.title)
    assert set(data["sections"]) <= set(titles)
    assert "Toy study toyrep" in reader.pages[0].extract_text()


@pytest.mark.parametrize("damage", ["csv", "html-number", "figure", "link", "pdf", "summary", "index", "dup-id",
                                    "verdict", "text-number", "lost-header"])
def test_checks_catch_damage(copy: Path, damage: str) -> None:
    """Each check can fail: damage one thing and the checker names it."""
    folder = copy / "toyrep"
    html = folder / "index.html"
    if damage == "csv":
        text = (folder / "values.csv").read_text().splitlines()
        cells = text[1].split(",")
        cells[1] = repr(float(cells[1]) * (1 + 1e-15) + 1e-12)
        (folder / "values.csv").write_text("\n".join([text[0], ",".join(cells), *text[2:]]) + "\n")
        want = "CSV values differ"
    elif damage == "html-number":
        data = json.loads((folder / "data.json").read_text())
        shown = fmt(data["tables"]["values"]["rows"][0][1])
        html.write_text(html.read_text().replace(f">{shown}<", ">0.123<", 1))
        want = "row 1"
    elif damage == "figure":
        (folder / "poles.png").unlink()
        want = "poles.png"
    elif damage == "link":
        html.write_text(html.read_text().replace('href="values.csv"', 'href="valuez.csv"'))
        want = "valuez.csv"
    elif damage == "pdf":
        raw = (folder / "report.pdf").read_bytes()
        (folder / "report.pdf").write_bytes(raw[: len(raw) // 3])
        want = "report.pdf"
    elif damage == "summary":
        html.write_text(html.read_text().replace('<span id="summary-text">', '<span id="summary-text">X', 1))
        want = "one-line result"
    elif damage == "index":
        index = copy / "index.html"
        index.write_text(index.read_text().replace("mean draw", "mean drawn"))
        want = "result of toyrep"
    elif damage == "verdict":
        index = copy / "index.html"
        index.write_text(index.read_text().replace('status-failed">failed<', 'status-ok">ok<'))
        want = "status of toyrep"
    elif damage == "text-number":
        data = json.loads((folder / "data.json").read_text())
        mass = data["tables"]["values"]["rows"][0][2]
        data["findings"].append({"text": f"unitau/c0: link mass {fmt(mass * 1.01)} kg", "status": None,
                                 "reason": ""})
        data["findings"].append({"text": f"unitau/c1: link mass = {fmt(mass)} kg", "status": None, "reason": ""})
        (folder / "data.json").write_text(json.dumps(data))
        want = "text states link mass"
        problems = check_reports(copy)
        assert sum(want in p for p in problems) == 1, problems  # the wrong one only
    elif damage == "lost-header":  # a column the page shows but the PDF does not (rendered-page check)
        pytest.importorskip("pypdfium2")
        html.write_text(html.read_text().replace("</body>", '<table id="extra"><thead><tr><th>ghost column</th>'
                                                 "</tr></thead></table></body>"))
        want = "report.pdf: column 'ghost column' of table 'extra' is not in the PDF"
    else:
        html.write_text(html.read_text().replace('id="executive"', 'id="tables"', 1))
        want = "duplicate ids"
    problems = check_reports(copy)
    assert any(want in p for p in problems), problems


def test_lost_column_without_pdfium_is_caught_by_pypdf(copy: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without pypdfium2 the lost-column check falls back to pypdf's text of every page (and says so)."""
    from fsms_design.report import pages

    monkeypatch.setattr(pages, "_pdfium", lambda: None)
    folder = copy / "toyrep"
    data = json.loads((folder / "data.json").read_text())
    data["tables"]["values"]["headers"].append("ghost column")
    (folder / "data.json").write_text(json.dumps(data))
    problems = check_study_report(folder, copy)
    assert any("lacks the column(s) ['ghost column']" in p for p in problems), problems


def test_unbalanced_html_is_caught(copy: Path) -> None:
    html = copy / "toyrep" / "index.html"
    html.write_text(html.read_text().replace("</table>", "", 1))
    assert any("closes" in p or "unclosed" in p for p in check_study_report(copy / "toyrep"))


def test_cell_formats_round_trip() -> None:
    for v in (0.1, 1 / 3, -2.5e-12, 6.02214076e23, 0.0, 0.00993824, 36.43, 9.996, 1234.5):
        assert float(csv_cell(v)) == v  # repr round-trips exactly
        assert float(fmt(v)) == pytest.approx(v, rel=5e-3, abs=0.5)  # 3 significant figures (integers whole)
    assert [fmt(v) for v in (0.00993824, 2.9762e-10, 36.43, 9.996, 1234.5, -0.5, 0.0)] == [
        "0.00994", "2.98e-10", "36.4", "10", "1234", "-0.5", "0"]
    assert fmt(None) == "–" and csv_cell(None) == "" and fmt(3) == "3" and fmt([0.5, 2]) == "0.5, 2"
    assert fmt(float("nan")) == "–"


def test_stated_numbers_and_tolerance() -> None:
    from fsms_design.report.check import _tolerance, stated_numbers

    assert stated_numbers("MPC: solve max 37.1 ms, peak voltage = 12 V", "solve max", "ms") == ["37.1"]
    assert stated_numbers("peak voltage 12 V", "peak voltage", "V") == ["12"]
    assert stated_numbers("peak voltage 12 s", "peak voltage", "V") == []  # another unit: another quantity
    assert stated_numbers("peak voltage ratio 3", "peak voltage", "V") == []
    assert _tolerance("0.761") == pytest.approx(5e-4) and _tolerance("2.98e-10") == pytest.approx(5e-13)


def test_wide_tables_go_landscape() -> None:
    from fsms_design.report.writer import LANDSCAPE_MM, PORTRAIT_MM, table_width_mm
    from fsms_design.studies.core import Table

    cols = tuple(f"quantity {i}" for i in range(16))
    wide = Table("w", "wide", cols, ("ms",) * 16, ((1234.5678,) * 16,))
    narrow = Table("n", "narrow", cols[:3], ("ms",) * 3, ((1.0,) * 3,))
    assert PORTRAIT_MM < table_width_mm(wide) and table_width_mm(narrow) < PORTRAIT_MM < LANDSCAPE_MM


def test_inline_svg_prefixes_every_reference() -> None:
    svg = ('<?xml version="1.0"?><svg xmlns:xlink="http://www.w3.org/1999/xlink"><defs><clipPath id="p1">'
           '<rect/></clipPath><path id="m2"/></defs><g clip-path="url(#p1)"><use xlink:href="#m2"/></g></svg>')
    out = inline_svg(svg, "f-a")
    assert out.startswith("<svg") and 'id="f-a-p1"' in out and "url(#f-a-p1)" in out and 'href="#f-a-m2"' in out
    assert 'id="p1"' not in out


# --------------------------------------------------------------------------- plots
def test_pole_map_damping_rays_have_their_damping() -> None:
    """Each dashed ray through the origin has ζ = −Re s/|s| of its label."""
    fig = pole_map({"p": [-0.2 + 15j, -0.2 - 15j]}, upper_half=True)
    ax = fig.axes[0]
    rays = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
    assert len(rays) == len(DEFAULT_ZETAS)
    for ln, z in zip(rays, DEFAULT_ZETAS, strict=True):
        x, y = ln.get_xdata()[1], ln.get_ydata()[1]
        assert -x / np.hypot(x, y) == pytest.approx(z, rel=1e-12)
    assert "[rad/s]" in ax.get_xlabel() and "[rad/s]" in ax.get_ylabel()
    assert ax.get_xlim()[0] < -0.2 < 0 < ax.get_xlim()[1]


def test_envelopes_and_decay_time_of_a_damped_mode() -> None:
    """For y = e^{−ζωt} cos(ω_d t) the peak envelope follows e^{−ζωt} and the 2 % time is ln(50)/(ζω)."""
    zeta, omega = 0.01, 12.0
    t = np.linspace(0.0, 60.0, 60001)
    wd = omega * np.sqrt(1 - zeta**2)
    y = np.exp(-zeta * omega * t) * np.cos(wd * t)
    env = decay_envelope(t, 1.0, zeta, omega)
    pe = peak_envelope(t, y)
    period = 2 * np.pi / wd
    late = (t > period) & (t < t[-1] - period)  # between the first and the last peak (held beyond)
    # between two peaks the linear interpolation of an exponential errs by at most
    # ~(ζωT)^2/8 relative, ~3e-5 here; the peaks of a damped cosine lie slightly before the
    # crests of the envelope (phase atan(ζ/√(1−ζ²))): another ~ζ^2/2
    np.testing.assert_allclose(pe[late], env[late], rtol=2e-4)
    # the crossing is located by the peak samples: within one period
    assert decay_time(t, y, 0.02) == pytest.approx(np.log(50) / (zeta * omega), abs=period)
    assert np.isnan(decay_time(t[:1000], y[:1000], 0.02))  # never reached within the record


def test_ecdf_and_distribution_figure_percentiles() -> None:
    """The ECDF steps by 1/N at the sorted finite samples; the legend states numpy's percentiles."""
    rng = np.random.default_rng(3)
    vals = np.r_[rng.normal(0.02, 0.002, 200), np.nan]
    x, f = ecdf(vals)
    assert x.size == 200 and np.all(np.diff(x) >= 0) and f[0] == 1 / 200 and f[-1] == 1.0
    fig = distribution_figure({"imsc": vals}, xlabel="realised ζ [1]", reference=0.02)
    legend = fig.legends[0].get_texts()[0].get_text()  # the legend is below the axes, never over the curves
    assert f"P50 = {np.percentile(x, 50):.4g}" in legend and "N = 200" in legend
    line = line_figure({"a": ([0.01, 0.02], [0.011, 0.019])}, xlabel="target ζ [1]", ylabel="realised ζ [1]",
                       identity=True)
    ref = next(ln for ln in line.axes[0].lines if ln.get_label() == "y = x")
    assert list(ref.get_xdata()) == list(ref.get_ydata()) == [0.01, 0.02]
