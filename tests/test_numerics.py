"""Shared numerics: the Riccati solver's doubling fallback against SciPy's Schur method."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from fsms_design import numerics
from fsms_design.numerics import _dare_doubling, solve_dare


@pytest.mark.parametrize("eps", [1e-3, 1e-8, 1e-12])
def test_structured_doubling_solves_the_dare(eps: float, rng: np.random.Generator) -> None:
    """The doubling fallback gives SciPy's stabilising solution (1e-12 relative: both are backward stable,
    the problem's condition is ~1e2) for an open-loop eigenvalue 1 − eps, and a stable closed loop."""
    for _ in range(3):
        a = np.diag([1 - eps, 0.3, -0.5]) + 0.1 * rng.standard_normal((3, 3)) * np.triu(np.ones((3, 3)), 1)
        b = rng.standard_normal((3, 2))
        q = np.diag([1e-8, 1.0, 1.0])
        ref = sla.solve_discrete_are(a, b, q, np.eye(2))
        x = _dare_doubling(a, b, q, 80)
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        k = np.linalg.solve(np.eye(2) + b.T @ x @ b, b.T @ x @ a)
        assert np.abs(np.linalg.eigvals(a - b @ k)).max() < 1.0


def test_solve_dare_whitens_the_input_weight(rng: np.random.Generator) -> None:
    """``R`` many decades from ``Q`` (an effort weight 1e10): the same ``X`` as the unit-weight problem."""
    a = np.array([[1.0, 0.01], [0.0, 1.0]])
    b = np.array([[5e-5], [0.01]])
    q = np.eye(2)
    r = np.array([[1e10]])
    x = solve_dare(a, b, q, r)
    res = a.T @ x @ a - a.T @ x @ b @ np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a) + q - x
    assert np.abs(res).max() < 1e-9 * np.abs(x).max()


@pytest.mark.parametrize(("log_w_max", "ts"), [(3.3, 1e-2), (2.05, 1e-2), (1.6, 1e-2), (1.0, 1e-3)])
def test_batched_zoh_equals_scipy_per_matrix(log_w_max: float, ts: float) -> None:
    """``zoh_batch`` of a stack equals :func:`zoh` (scipy's expm) matrix by matrix, on stiff, badly scaled stages.

    The stack mixes a beam-like oscillator up to ``10**log_w_max`` rad/s with slow poles, so each branch is
    exercised: Padé 13 with scaling and squaring (ω Ts up to 20), Padé 9 (ω Ts ≈ 1-2), Padé 7 (below 0.95);
    1e-12 of the largest entry: each degree is accurate to eps where it is chosen (its θ bound), and the
    squaring multiplies that by ~‖e^{A Ts}‖ ≈ 1.
    """
    rng = np.random.default_rng(7)
    k, nx, nu = 6, 4, 1
    a = np.zeros((k, nx, nx))
    for i in range(k):
        w = np.geomspace(1.0, 10.0**log_w_max, k)[i]  # the fastest sets the degree: η ≈ 44, 1.6, 0.5, 0.01
        a[i] = [[0.0, 1.0, 0.0, 0.0], [-w**2, -0.02 * w, 0.0, 0.0], [0.0, 0.0, -0.1, 0.0], [1.0, 0.0, 0.0, -3.0]]
    b = rng.normal(size=(k, nx, nu))
    c = rng.normal(size=(k, nx))
    ad, bd, cd = numerics.zoh_batch(a, b, ts, c)
    for i in range(k):
        ref = numerics.zoh(a[i], b[i], ts, c[i])
        for got, want in zip((ad[i], bd[i], cd[i]), ref, strict=True):
            assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
