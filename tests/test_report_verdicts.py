"""Verdicts that cannot lie: a failing claim reaches the index, a derived number without its inputs is "–"
with the reason, the real-time claim is checked against the period, and no table runs off a PDF page."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fsms_design.analysis import decay_damping
from fsms_design.report import check_reports, write_index, write_report
from fsms_design.report.writer import fmt
from fsms_design.status import Status
from fsms_design.studies import load_study, run_study
from fsms_design.studies.kinds._common import realised_verdict, realtime_verdict
from fsms_design.studies.kinds.mpc_vs_linear import limit_verdict
from fsms_design.studies.kinds.paper_reproduction import _loop_summary, loop_decay_time
from fsms_design.studies.kinds.robustness import claimed_modes, claimed_zeta

from .test_studies_toy import write_toy


def test_index_shows_a_failing_claim_with_its_reason(tmp_path: Path) -> None:
    """No case fails, but a finding's claim is target-missed: the study, its page and the index say so."""
    run = run_study(load_study(write_toy(tmp_path, "claimy", extra='count = 2\nclaim = "target-missed"')))
    assert run.ok  # every case completed: only the claim fails
    out = tmp_path / "out"
    write_report(run, out, pdf=False)
    write_index(out)
    data = json.loads((out / "claimy" / "data.json").read_text())
    assert data["verdict"] == {"status": "target-missed", "reason": "toy claim target-missed: the draws were "
                                                                     "judged target-missed"}
    page = (out / "claimy" / "index.html").read_text()
    assert 'id="verdict-status">target-missed<' in page and "Conclusion and caveats" in page
    index = (out / "index.html").read_text()
    assert 'class="status status-target-missed">target-missed<' in index
    assert "toy claim target-missed: the draws were judged target-missed" in index
    assert check_reports(out, expect=["claimy"]) == []
    # the same study with a claim that holds is ok in the index
    ok = run_study(load_study(write_toy(tmp_path, "claimok", extra='count = 2\nclaim = "ok"')))
    write_report(ok, out, pdf=False)
    write_index(out)
    assert 'class="status status-ok">ok<' in (out / "index.html").read_text()


def _decay(t: np.ndarray, w: np.ndarray) -> dict:
    return decay_damping(t, w, t_start=0.0, floor=0.05, passive=True).to_json()


def test_a_ratio_of_a_decay_not_measured_is_a_dash_with_the_reason() -> None:
    """A damped mode (ζ = 0.01 at 15 rad/s) gives ln(50)/σ; noise alone gives no decay time, and the ratio
    of the two is not computed ("–" with the reason), as in paper-reproduction's realistic loop."""
    t = np.arange(0.0, 40.0, 1e-3)
    zeta, w = 0.01, 15.0
    damped = np.exp(-zeta * w * t) * np.cos(w * math.sqrt(1 - zeta**2) * t)
    d_time, note = loop_decay_time(_decay(t, damped))
    # the fit identifies σ = ζω of a noiseless record to well under 1 %; 2 % allowed
    assert d_time == pytest.approx(math.log(50.0) / (zeta * w), rel=0.02) and note == ""
    noise = 1e-4 * np.random.default_rng(3).standard_normal(t.size)
    none_time, why = loop_decay_time(_decay(t, noise))
    assert none_time is None and why.startswith("no decay time: ") and len(why) > len("no decay time: ")

    def run(d: float | None, note: str, zeta_m: float | None, decay: dict) -> dict:
        return {"decay_s": d, "decay_note": note, "status": "ok", "message": "",
                "metrics": {"estimated_damping_ratio": zeta_m, "peak_joint_rad": 0.05, "peak_voltage_v": 2.0,
                            "decay": decay}}

    class Rig:
        class control:  # noqa: N801 - the attribute path of a rig
            sample_time = 1e-3

    lp = _loop_summary(run(d_time, "", 0.01, _decay(t, damped)), run(None, why, None, _decay(t, noise)), Rig)
    assert lp["decay_ratio"] is None and lp["decay_law_s"] is None and why in lp["ratio_note"]
    assert fmt(lp["decay_ratio"]) == "–"
    v = realised_verdict(lp["zeta_law"], 0.02, "law", decay=lp["decay_law"])
    assert v.status in (Status.NO_DECAY, Status.FIT_POOR) and v.reason.startswith("law: ")
    assert realised_verdict(0.019, 0.02, "law").ok and realised_verdict(0.01, 0.02, "law").status is \
        Status.TARGET_MISSED


def test_the_real_time_claim_is_checked_against_the_period() -> None:
    """Steps slower than the re-plan period: none is ok, a few (≤ 1 %) a warning, more a missed claim."""
    def stats(late: int, worst: float) -> dict:
        return {"steps": 1000, "steps_over_period": late, "solve_ms_max": worst, "solve_ms_p99": 4.0,
                "period_ms": 10.0, "solve_ms_median": 1.0}

    assert realtime_verdict([stats(0, 9.9)], "MPC").ok
    few = realtime_verdict([stats(3, 37.0), stats(0, 2.0)], "MPC")
    assert few.status is Status.WARNING and "3 of 2000 steps" in few.reason and "37 ms" in few.reason
    assert few.numbers["solve_ms_max"] == 37.0 and few.numbers["period_ms"] == 10.0
    assert realtime_verdict([stats(30, 37.0)], "MPC").status is Status.TARGET_MISSED
    assert realtime_verdict([], "MPC").status is Status.WARNING  # nothing timed: not ok
    assert limit_verdict(1.0, "MPC").ok and limit_verdict(1.04, "MPC").status is Status.WARNING
    assert limit_verdict(1.3, "MPC").status is Status.TARGET_MISSED and not limit_verdict(None, "MPC").ok


def test_robustness_judges_the_modes_a_design_claims() -> None:
    """A design that damps mode 1 only (IMSC, one actuator) claims mode 1; mode 2's ζ is not held against it."""
    nominal = {"zeta_ideal_modes": np.array([0.0493, 0.0071])}
    assert claimed_modes(nominal, 0.05) == (0,)
    assert claimed_modes({"zeta_ideal_modes": np.array([0.05, 0.05])}, 0.05) == (0, 1)
    m = {"zeta_servo_modes": np.array([[0.048, 0.007], [0.045, 0.03]])}
    assert claimed_zeta(m, "zeta_servo", (0,)).tolist() == [0.048, 0.045]
    assert claimed_zeta(m, "zeta_servo", (0, 1)).tolist() == [0.007, 0.03]
    assert np.isnan(claimed_zeta(m, "zeta_servo", ())).all()


def test_no_table_runs_off_a_pdf_page(tmp_path: Path) -> None:
    """A 16-column table goes on a landscape page and fits it; a table too wide for any page is caught."""
    pytest.importorskip("weasyprint")
    from fsms_design.report.pdf import render_pdf

    run = run_study(load_study(write_toy(tmp_path, "widey", extra="count = 2\nwide_columns = 16")))
    out = tmp_path / "out"
    write_report(run, out)
    write_index(out)
    data = json.loads((out / "widey" / "data.json").read_text())
    assert data["tables"]["wide"]["landscape"] and data["pdf_layout_problems"] == []
    assert check_reports(out, expect=["widey"]) == []
    cells = "".join(f"<td>{123456.789 * (i + 1):.3f}_{'x' * 20}</td>" for i in range(40))
    _w, _n, overflows = render_pdf(f'<html><body><table id="too-wide"><tr>{cells}</tr></table></body></html>')
    assert len(overflows) == 1 and "id=too-wide" in overflows[0] and "beyond the page" in overflows[0]


def test_a_figure_split_from_its_caption_is_caught() -> None:
    """A drawing that fills a page (A4 less the default margins) pushes its caption onto the next: the layout
    check names the figure and both pages.  The report's CSS scales a drawing to keep its caption with it."""
    pytest.importorskip("weasyprint")
    from fsms_design.report.pdf import render_pdf
    from fsms_design.report.templates import CSS

    svg = '<svg xmlns="http://www.w3.org/2000/svg" width="500" height="960"><rect width="500" height="960"/></svg>'
    body = (f'<p style="height:700px">text</p><figure id="fig-x">{svg}<figcaption>Figure 1. caption</figcaption>'
            "</figure>")
    _w, _n, problems = render_pdf(f"<html><body>{body}</body></html>")
    assert problems == ["figure fig-x: drawing on page(s) [2], caption on page(s) [3]"]
    _w, _n, problems = render_pdf(f"<html><head><style>{CSS}</style></head><body>{body}</body></html>")
    assert not [p for p in problems if p.startswith("figure")], problems


def test_a_study_verdict_counts_many_claims_of_its_status() -> None:
    """The worst status wins; more than two claims of it are counted, the first reason given (the index line
    stays readable), fewer are joined; observations (no status) claim nothing."""
    from fsms_design.studies import StudyResult
    from fsms_design.studies.core import Finding

    many = StudyResult("s", findings=[Finding("obs"), Finding("a", "ok"),
                                      *(Finding(f"c{i}", "spillover-unstable", f"r{i}") for i in range(4)),
                                      Finding("w", "warning", "w0")])
    v = many.verdict
    assert v.status is Status.SPILLOVER_UNSTABLE
    assert v.reason == "4 of 6 claims spillover-unstable: r0 (and 3 more: see the findings)"
    two = StudyResult("s", findings=[Finding("c0", "unstable", "r0"), Finding("c1", "unstable", "r1")])
    assert two.verdict.reason == "r0; r1"
    assert StudyResult("s", findings=["plain text"]).verdict.ok
