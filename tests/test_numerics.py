"""Shared numerics: the Riccati solver's doubling fallback against SciPy's Schur method."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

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
