"""The design's verdict: ``ok``, ``target-missed``, ``unstable`` or ``warning``, in the result and its JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fsms_design.design import DesignOptions, DesignResult, tune
from fsms_design.design.analysis import prepare
from fsms_design.design.core import analyse
from fsms_design.errors import InputError
from fsms_design.status import Status
from tests.conftest import make_model


def test_exact_design_is_ok() -> None:
    res = tune(make_model("unitau", 2), "place", 0.1)
    v = res.verdict
    assert v.status is Status.OK and v.numbers["achieved_min_damping"] == res.achieved_min_damping
    assert v.numbers["max_real_eigenvalue"] < 0.0


def test_imsc_spillover_misses_the_target() -> None:
    """IMSC with two modes leaves mode 2 near its open-loop damping (docs/model.rst item 5)."""
    res = tune(make_model("unitau", 2), "imsc", 0.1)
    v = res.verdict
    assert v.status is Status.TARGET_MISSED and not res.target_met
    assert v.numbers == {"achieved_min_damping": res.achieved_min_damping, "zeta_target": 0.1}
    assert f"{res.achieved_min_damping:.4g}" in v.reason
    assert any(w.startswith("target missed") for w in res.info["warnings"])  # the warnings stay as they were


def test_positive_feedback_is_unstable_and_outranks_the_missed_target() -> None:
    model = make_model("unitau", 1)
    dm = prepare(model, 0.0, DesignOptions())
    k = -tune(model, "place", 0.1).K  # the sign flipped: the joint runs away
    res = analyse(dm, "place", 0.1, k, np.zeros((1, 1)), np.zeros((1, 1)), {}, DesignOptions())
    assert np.max(res.eigenvalues.real) > 0.0 and not res.target_met
    v = res.verdict
    assert v.status is Status.UNSTABLE and v.numbers["max_real_eigenvalue"] == np.max(res.eigenvalues.real)


def test_any_other_warning_makes_a_warning() -> None:
    model = make_model("unitau", 1)
    dm = prepare(model, 0.0, DesignOptions())
    good = tune(model, "place", 0.1)
    res = analyse(dm, "place", 0.1, good.K, good.G_P, good.G_D, {"warnings": ["ill-conditioned placement"]},
                  DesignOptions())
    assert res.verdict.status is Status.WARNING and res.verdict.reason == "ill-conditioned placement"


def test_verdict_in_json_and_old_files() -> None:
    res = tune(make_model("unitau", 2), "imsc", 0.1)
    obj = json.loads(json.dumps(res.to_json()))
    assert obj["verdict"] == res.verdict.to_json() and obj["verdict"]["status"] == "target-missed"
    assert DesignResult.from_json(obj).verdict == res.verdict
    old = {k: v for k, v in obj.items() if k != "verdict"}  # a gains file written before the verdict
    assert DesignResult.from_json(old).verdict == res.verdict
    with pytest.raises(InputError, match=r"verdict\.status"):
        DesignResult.from_json({**obj, "verdict": {"status": "fine"}})
