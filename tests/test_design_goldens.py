"""Gain-regression goldens: K (where unique) and the closed-loop eigenvalues of every method.

Regenerate with ``make goldens`` after an intended change; it prints what moved.  A failure
here prints an old-vs-new table of every number outside its tolerance (tolerances and their
reasons are in the golden files and in :mod:`tests.design_goldens`).
"""

from __future__ import annotations

import pytest

from tests import design_goldens as dg


@pytest.mark.parametrize("preset", dg.PRESETS)
def test_design_goldens(preset: str) -> None:
    old = dg.load(preset)
    assert {(c["method"], c["n"], c["zeta"]) for c in old["cases"]} == {
        (c.method, c.n, c.zeta) for c in dg.cases()
    }, "golden cases differ from tests/design_goldens.py: run `make goldens`"
    new = dg.compute(preset)
    rows = dg.compare(old, new)
    if rows:
        pytest.fail(dg.table(rows, f"{dg.path(preset).name}: values moved beyond tolerance "
                                   "(run `make goldens` if the change is intended)"), pytrace=False)


def test_golden_comparison_detects_a_change() -> None:
    """The comparison itself: a perturbed K entry and eigenvalue are reported, in a readable table."""
    old = dg.load("unitau")
    new = {"cases": [dict(c) for c in old["cases"]]}
    case = next(c for c in new["cases"] if c["method"] == "place" and c["n"] == 2)
    case["K"] = list(case["K"])
    big = max(range(len(case["K"])), key=lambda i: abs(case["K"][i]))
    case["K"][big] *= 1.0 + 1e-6  # 100x its tolerance
    case["eigenvalues"] = [list(e) for e in case["eigenvalues"]]
    case["eigenvalues"][0][0] *= 1.0 + 1e-5
    rows = dg.compare(old, new)
    assert {(r.case, r.quantity) for r in rows} == {
        (f"place n=2 zeta={case['zeta']:g}", f"K[{big}]"), (f"place n=2 zeta={case['zeta']:g}", "eig[0]")
    }
    text = dg.table(rows, "test")
    assert f"K[{big}]" in text and "old" in text and "new" in text
    assert dg.compare(old, old) == []
