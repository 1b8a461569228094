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


def _block_stack(rng: np.random.Generator, k: int, w: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stages of a joint (states 0, 3: a double integrator driven by the input) feeding a beam (1, 2, 4, 5)
    of modes up to ``w`` rad/s: only the beam rows of the joint columns, the input and the offset vary."""
    nx = 6
    a = np.zeros((k, nx, nx))
    a[:, 0, 3] = 1.0
    a[:, 1, 4] = a[:, 2, 5] = 1.0
    a[:, 4:, 1:3] = -np.diag([(0.1 * w) ** 2, w**2])
    a[:, 4:, 4:] = -np.diag([0.002 * w, 0.02 * w]) + 0.3 * rng.normal(size=(2, 2))
    a[:, 4:, [0, 3]] = rng.normal(size=(k, 2, 2)) * 50.0
    b = np.zeros((k, nx, 1))
    b[:, 3, 0] = 1.0
    b[:, 4:, 0] = rng.normal(size=(k, 2))
    c = np.zeros((k, nx))
    c[:, 4:] = rng.normal(size=(k, 2))
    return a, b, c


@pytest.mark.parametrize(("w", "ts"), [(1e2, 1e-2), (2e3, 1e-2), (30.0, 1e-3)])
def test_block_zoh_equals_scipy_per_stage(w: float, ts: float) -> None:
    """The exact ZOH from one product per stage (:class:`BlockZoh`) equals scipy's ``expm`` of each stage.

    1e-12 of the largest entry: both evaluate the same exponential (the block one ``K`` from the unit couplings'
    exponentials, exactly linear in ``H``), each to a few eps of ``‖e^{A Ts}‖`` (≈ 1, up to ~10 with the joint's
    ``Ts`` and the couplings).
    """
    rng = np.random.default_rng(3)
    a, b, c = _block_stack(rng, 7, w)
    top = np.concatenate([a, b, c[:, :, None]], axis=2)
    varying = np.zeros((6, 8), bool)
    varying[4:, [0, 3, 6, 7]] = True
    rows = numerics.driven_states(varying, top[0] != 0.0)
    np.testing.assert_array_equal(rows, [1, 2, 4, 5])
    zoh = numerics.BlockZoh.build(top[0], rows, ts)
    np.testing.assert_array_equal(zoh.cols, [0, 3, 6, 7])
    ad, bd, cd = zoh(top[:, rows[:, None], zoh.cols[None, :]])
    for i in range(a.shape[0]):
        ref = numerics.zoh(a[i], b[i], ts, c[i])
        for got, want in zip((ad[i], bd[i], cd[i]), ref, strict=True):
            assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))


def test_driven_states_closes_over_what_reads_them() -> None:
    """``Y`` grows by the rows that read a state of ``Y``; no split when a varying entry reads ``Y`` or ``Y`` is all."""
    nz = np.zeros((3, 5), bool)
    nz[0, 1] = nz[1, 2] = True  # x0 reads x1, x1 reads x2
    var = np.zeros((3, 5), bool)
    var[1, 3] = True  # x1's input gain varies: Y = {1}, then x0 (reads x1)
    np.testing.assert_array_equal(numerics.driven_states(var, nz), [0, 1])
    assert numerics.driven_states(np.zeros((3, 5), bool), nz) is None  # nothing varies
    var2 = var.copy()
    var2[1, 0] = True  # a varying entry in column 0 ∈ Y: M[Y, Y] would change
    assert numerics.driven_states(var2, nz) is None
    nz3 = nz.copy()
    nz3[2, 0] = True  # x2 reads x0: Y is every state
    assert numerics.driven_states(var, nz3) is None
    with pytest.raises(ValueError, match="block-triangular"):
        top = np.zeros((3, 5))
        top[2, 0] = 1.0
        numerics.BlockZoh.build(top, [0, 1], 0.01)
