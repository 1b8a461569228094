"""Gain-regression goldens: K (where unique) and the closed-loop eigenvalues of every method.

Regenerate with ``make goldens`` after an intended change; it prints what moved.  A failure
here prints an old-vs-new table of every number outside its tolerance (tolerances and their
reasons are in the golden files and in :mod:`tests.design_goldens`).
"""

from __future__ import annotations

import numpy as np
import pytest

from fsms_design.design import core, lqr
from fsms_design.design.analysis import sort_eigs, split_modes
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


def _split_by_joint_share(dm, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rule the goldens were made with (``split_modes`` before :func:`fsms_design.modal.beam_modes`).

    The joint pair carries the largest share of joint kinetic energy ``M_rr |dq_r|^2`` against the
    beam's ``|deta|^2`` (energy coordinates); the rest are the flexible modes, real ones paired in
    ascending order.  Returns (flexible eigenvalues, damping ratios, frequencies, joint pair).
    """
    n = dm.n
    eigs, vecs = np.linalg.eig(dm.A - dm.B @ K[None, :])
    v = dm.Tinv @ vecs
    kin_j = np.abs(v[n + 1]) ** 2
    share = kin_j / np.maximum(kin_j + np.sum(np.abs(v[n + 2 :]) ** 2, axis=0), np.finfo(float).tiny)
    real = np.abs(eigs.imag) <= 1e-9 * max(1.0, float(np.max(np.abs(eigs))))
    order = list(np.argsort(-share))
    first = order[0]
    if real[first]:
        second = next(i for i in order[1:] if real[i])
    else:
        second = min((i for i in range(eigs.size) if i != first), key=lambda i: abs(eigs[i] - eigs[first].conjugate()))
    rest = [i for i in range(eigs.size) if i not in (first, second)]
    lam = [eigs[i] for i in rest if not real[i] and eigs[i].imag > 0]
    w, z = [abs(x) for x in lam], [-x.real / abs(x) for x in lam]
    reals = np.sort(eigs[[i for i in rest if real[i]]].real)
    for a, b in zip(reals[0::2], reals[1::2], strict=True):
        w.append(np.sqrt(abs(a * b)))
        z.append(-(a + b) / (2.0 * w[-1]) if w[-1] > 0 else np.inf)
        lam.append(complex(-w[-1] * z[-1], 0.0))
    o = np.argsort(w)
    return (np.asarray(lam, complex)[o], np.asarray(z, float)[o], np.asarray(w, float)[o],
            sort_eigs(eigs[[first, second]]))


@pytest.mark.parametrize("preset", dg.PRESETS)
def test_split_modes_is_the_rule_the_goldens_were_made_with(preset: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every ``split_modes`` call of every golden design (LQR's weight search included) gives bit for bit
    the eigenvalues, ratios and frequencies of the joint-share rule the goldens were made with."""
    calls = []

    def checked(dm, K):
        split = split_modes(dm, K)
        ref = _split_by_joint_share(dm, K)
        for got, want in zip((split.flexible, split.damping_ratios, split.frequencies_rad_s, split.joint), ref,
                             strict=True):
            np.testing.assert_array_equal(got, want)  # identical, not close: the goldens must not move
        calls.append(dm.n)
        return split

    monkeypatch.setattr(core, "split_modes", checked)
    monkeypatch.setattr(lqr, "split_modes", checked)
    dg.compute(preset)
    assert len(calls) > len(dg.cases())  # each design's analysis plus the LQR searches
