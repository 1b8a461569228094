"""Property test: place and LQR on random valid rigs and targets zeta in [0.01, 0.5].

Rigs are drawn around the default preset with ``Rig.with_values`` (beam, link and hub values
changed together), with n = 1..3 modes and a joint angle within +-1.2 rad.  For every draw the
closed loop is rebuilt from the returned K alone and must have its least flexible damping on
the target within 1 % (the issue's requirement), every pole stable, and the reported poles.
An LQR target below the rig's open-loop damping must be refused clearly instead.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fsms_design.config import load_rig
from fsms_design.design import tune
from fsms_design.errors import DesignError
from fsms_design.linearize import linearize
from fsms_design.model import FsmsModel


@cache
def _base():
    return load_rig("unitau")


rigs = st.fixed_dictionaries({
    "beam": st.fixed_dictionaries({
        "length": st.floats(0.4, 1.5),
        "thickness": st.floats(0.002, 0.008),
        "mass_per_length": st.floats(0.1, 1.0),
        "damping_ratio": st.floats(0.001, 0.03),
    }),
    "link": st.fixed_dictionaries({
        "mass": st.floats(0.05, 2.0),
        "length": st.floats(0.1, 0.6),
        "hub_mass": st.floats(0.0, 0.5),
    }),
})


@settings(max_examples=30, deadline=None)
@given(values=rigs, n=st.integers(1, 3), zeta=st.floats(0.01, 0.5), q_r0=st.floats(-1.2, 1.2),
       method=st.sampled_from(["place", "lqr"]))
def test_target_met_on_random_rigs(values: dict, n: int, zeta: float, q_r0: float, method: str) -> None:
    model = FsmsModel(_base().with_values(**values), n)
    zeta0 = values["beam"]["damping_ratio"]
    if method == "lqr" and zeta < zeta0:
        # Below the rig's own damping: the weight family cannot lower it, a clear error.
        with pytest.raises(DesignError, match="cannot lower the open-loop damping"):
            tune(model, method, zeta, q_r0)
        return
    # Just above it the joint regulation alone may already exceed the target: not tested.
    assume(method != "lqr" or zeta > 1.2 * zeta0)
    res = tune(model, method, zeta, q_r0)
    lin = linearize(model, q_r0, "design")
    eigs = np.linalg.eigvals(np.asarray(lin.A) - np.asarray(lin.B) @ res.K[None, :])
    assert np.all(eigs.real < 0.0)
    # Independent identification: the joint pair is the slowest (a decade below the beam).
    flex = eigs[np.argsort(np.abs(eigs))][2:]
    flex = flex[flex.imag > 0]
    assert len(flex) == n
    least = float(np.min(-flex.real / np.abs(flex)))
    assert abs(least / zeta - 1.0) < 0.01
    assert least == pytest.approx(res.achieved_min_damping, rel=1e-8)  # eig vs eigvals round-off
