"""The LTV MPC's per-step pipeline: exact stage discretisation without exponentials, the same plans either way.

The stage models of :class:`~fsms_design.mpc.ltv.Relinearisation` are the exact ZOH of the
linearisation at each stage.  By default they come from :class:`~fsms_design.numerics.BlockZoh`
(one product per stage; the acceleration-driven model's beam block and joint double integrator
do not change along a trajectory); ``zoh="expm"`` keeps the batched matrix exponential of every
stage.  Here both are checked against each other on the default and the non-preset rigs, and the
closed loops with active limits against each other step by step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsms_design.model import FsmsModel
from fsms_design.mpc import DenseLtvMpc, LtvMpc, MpcDescription
from fsms_design.mpc.condensed import condense
from fsms_design.numerics import accel_step, pluck_state
from tests.conftest import RIG_NAMES, make_model, make_rig
from tests.test_mpc_qp import TIGHT


def _moving_trajectory(d: MpcDescription, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stage points far from rest: the joint sweeping 1.2 rad at up to 3 rad/s, the beam deflected, |u| up to a_max."""
    n_h = d.settings.horizon
    x = np.repeat(pluck_state(d.model, 0.03, 0.2)[None], n_h, axis=0)
    x[:, 0] += np.linspace(0.0, 1.2, n_h)
    x[:, d.n + 1] = rng.uniform(-3.0, 3.0, n_h)
    x[:, d.n + 2 :] += rng.normal(size=(n_h, d.n)) * 0.5
    return x, rng.uniform(-1.0, 1.0, n_h) * d.accel_limit_value


@pytest.mark.parametrize("rig", RIG_NAMES)
@pytest.mark.parametrize("n", [2, 3])
def test_stage_models_without_exponentials_equal_the_batched_expm(rig: str, n: int, rng: np.random.Generator) -> None:
    """``BlockZoh`` is found (the beam driven by the joint) and gives the batched expm's stage models.

    1e-12 of the largest entry (scaled units, entries O(1)): both are the exact ZOH, evaluated to a few eps
    (the Padé approximants of the batched expm are accurate to eps at their norm bounds).
    """
    d = MpcDescription.from_rig(make_model(rig, n), joint_limit=1.5, horizon=12, sample_time=0.01)
    fast, ref = DenseLtvMpc(d), DenseLtvMpc(d, zoh="expm")
    beam = np.r_[1 : n + 1, n + 2 : 2 * n + 2]
    assert fast._block_zoh is not None and ref._block_zoh is None
    np.testing.assert_array_equal(fast._block_zoh.rows, beam)
    xbar, ubar = _moving_trajectory(d, rng)
    for got, want in zip(fast.stage_models(xbar, ubar), ref.stage_models(xbar, ubar), strict=True):
        assert np.abs(got - want).max() <= 1e-12 * max(1.0, np.abs(want).max())


def test_zoh_choice_is_checked() -> None:
    d = MpcDescription.from_rig(make_model("unitau", 2), horizon=5)
    with pytest.raises(ValueError, match="zoh = 'pade'"):
        DenseLtvMpc(d, zoh="pade")


@pytest.mark.parametrize("amplifier", [True, False])
@pytest.mark.parametrize("cls", [DenseLtvMpc, LtvMpc])
def test_closed_loop_with_active_limits_is_the_same_either_way(cls: type, amplifier: bool) -> None:
    """The heavy non-preset rig on a 3 V amplifier, a pluck against the joint stop at a large, moving angle: 25 steps
    of the closed loop give the same commands and plans with either discretisation (and without the amplifier
    limits, i.e. no input-dependent soft row: the stage function then has the model's output only).

    1e-9 of a_max: the QPs differ by round-off of the stage models (1e-14) and the active-set solve is exact for
    the same working set (DAQP; OSQP polished at 1e-10, :data:`tests.test_mpc_qp.TIGHT`, ends on the same active
    set's exact solve).  The plans reach the joint stop: the limits are active.
    """
    m = FsmsModel(make_rig("heavy").with_values(motor={"voltage_limit": 3.0}), 2)
    d = MpcDescription.from_rig(m, joint_limit=0.6, horizon=30, sample_time=0.01, amplifier_limits=amplifier)
    assert bool(np.any(d.soft_mixed)) is amplifier
    x = pluck_state(m, 0.04, 0.3) + np.r_[0, 0, 0, 1.5, 0, 0]
    step = accel_step(m, d.settings.sample_time)
    opts = {} if cls is DenseLtvMpc else {"osqp_settings": TIGHT, "time_budget": math.inf}
    fast, ref = cls(d, **opts), cls(d, zoh="expm", **opts)
    reach = 0.0
    a_max = d.accel_limit_value
    for k in range(25):
        t = k * d.settings.sample_time
        u, u_ref = fast.command(x, t), ref.command(x, t)
        assert abs(u - u_ref) <= 1e-9 * a_max
        np.testing.assert_allclose(fast.plan.u, ref.plan.u, rtol=0, atol=1e-9 * a_max)
        reach = max(reach, float(np.abs(fast.plan.x[:, 0]).max()))
        x = np.asarray(step(x, u)).ravel()
    for c in (fast, ref):
        st = c.stats()
        assert st["fallbacks_total"] == 0 and all(st["tolerance_met_per_step"])
    assert reach >= 0.6 * 0.99


def test_condensed_qp_of_time_varying_stages_is_the_rollout(rng: np.random.Generator) -> None:
    """:func:`~fsms_design.mpc.condensed.condense` with a different model and soft row at every stage: its states,
    cost and soft rows are those of the explicit stage-by-stage rollout (an independent loop here).

    1e-12 relative: the same sums in another order (entries O(1), 30 stages of a contracting-to-mildly-growing
    model keep the states O(10)).
    """
    n_h, nx, ns = 30, 4, 3
    a = np.eye(nx) + 0.15 * rng.normal(size=(n_h, nx, nx))
    b, c = rng.normal(size=(n_h, nx)), 0.1 * rng.normal(size=(n_h, nx))
    q = np.diag(rng.uniform(0.5, 2.0, nx))
    p = q + np.eye(nx)
    r = 0.3
    mixed = np.array([False, True, False])
    cs = np.repeat(rng.normal(size=(1, ns, nx)), n_h, axis=0)
    cs[:, 1] = rng.normal(size=(n_h, nx))  # the input-dependent row changes with the stage
    ds = np.where(mixed, rng.normal(size=(n_h, ns)), 0.0)
    y0 = rng.normal(size=(n_h, ns))
    lb, ub = -np.ones(ns), np.ones(ns)
    cq = condense(a, b, c, (q, r, p), (cs, ds, y0, lb, ub), mixed)
    s0 = rng.normal(size=nx)

    def rollout(v: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        s = [s0]
        for k in range(n_h):
            s.append(a[k] @ s[-1] + b[k] * v[k] + c[k])
        cost = sum(s[k] @ q @ s[k] + r * v[k] ** 2 for k in range(n_h)) + s[n_h] @ p @ s[n_h]
        y = np.array([[cs[m, j] @ s[m if mixed[j] else m + 1] + ds[m, j] * v[m] + y0[m, j] for m in range(n_h)]
                      for j in range(ns)]).ravel()
        return np.array(s), float(cost), y

    _, j0, _ = rollout(np.zeros(n_h))
    for _ in range(3):
        v = rng.normal(size=n_h)
        s, cost, y = rollout(v)
        np.testing.assert_allclose(cq.states(s0, v), s, rtol=1e-12, atol=1e-12 * np.abs(s).max())
        quad = 0.5 * v @ cq.hessian @ v + (cq.f_state @ s0 + cq.f_offset) @ v
        assert quad == pytest.approx(cost - j0, rel=1e-12, abs=1e-12 * cost)
        np.testing.assert_allclose(cq.soft_outputs(s0, v), y, rtol=1e-12, atol=1e-12 * np.abs(y).max())
    np.testing.assert_array_equal(cq.lb, np.repeat(lb, n_h))
    np.testing.assert_array_equal(cq.hessian, cq.hessian.T)
