"""The linear MPC's QP condensed into the N inputs: prediction matrices, dense Hessian, soft rows.

The sparse QP of :mod:`.linear` keeps the states as variables.  Eliminating them with the
prediction model (scaled coordinates of :mod:`.scaling`, per-stage
``s_{k+1} = A_k s_k + B_k v_k + c_k``; ``A_k = A_d``, ``B_k = B_d``, ``c_k = 0`` for the LTI
model) gives

    s_k = Φ_k ŝ + Γ_k v + o_k,        k = 0..N        (Φ_0 = I, Γ_0 = 0, o_0 = 0),

so the cost ``Σ_{k<N} (s_kᵀ Q s_k + R v_k²) + s_Nᵀ P s_N`` is ``½ vᵀ H v + fᵀ v + const`` with

    H = 2 (Σ_{k≥1} Γ_kᵀ W_k Γ_k + R I),   f = F ŝ + f_0,   F = 2 Σ Γ_kᵀ W_k Φ_k,   f_0 = 2 Σ Γ_kᵀ W_k o_k

(``W_k = Q`` for ``k < N``, ``W_N = P``), and each soft constraint ``(j, m)`` (stage ``k = m`` for
the input-dependent ones, ``k = m + 1`` for the state-only ones, as in :class:`.linear.SparseQp`)
becomes a row ``lb_j − e_{jm} ≤ G_{jm} v + E_{jm} ŝ + y_{jm} ≤ ub_j + e_{jm}`` of the inputs.
The slacks are not variables here: the dense solver (:mod:`.dense`) softens these rows with
the same exact L1 + quadratic penalty ``ρ₁ e + ρ₂ e²`` (one slack per side; at most one side
of a row is violated since ``lb < ub``, so this is the sparse problem's penalty exactly).
The hard input bound ``|v_k| ≤ v_max`` stays a simple bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .description import MpcDescription

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Condensed:
    """The condensed QP of one horizon (module docstring), scaled coordinates.

    The arrays are read-only views of what :func:`condense` built (no copies).

    Attributes
    ----------
    phi, gamma, offset
        Prediction ``s_k = Φ_k ŝ + Γ_k v + o_k``: shapes ``(N+1, nx, nx)``, ``(N+1, nx, N)``, ``(N+1, nx)``.
    hessian
        ``H`` (N, N), symmetric positive definite (``R > 0``).
    f_state, f_offset
        ``F`` (N, nx) and ``f_0`` (N,): the linear term is ``F ŝ + f_0``.
    g, e, y_offset
        Soft rows ``y = G v + E ŝ + y_off``, ``(ns·N, N)``, ``(ns·N, nx)``, ``(ns·N,)``, ordered
        constraint by constraint, then by slack index ``m`` (the sparse QP's slack order).
    lb, ub
        Their limits ``(ns·N,)``.
    """

    phi: Array
    gamma: Array
    offset: Array
    hessian: Array
    f_state: Array
    f_offset: Array
    g: Array
    e: Array
    y_offset: Array
    lb: Array
    ub: Array

    def __post_init__(self) -> None:
        # read-only views, not copies: the LTV controller condenses at every step
        for name in ("phi", "gamma", "offset", "hessian", "f_state", "f_offset", "g", "e", "y_offset", "lb", "ub"):
            view = np.asarray(getattr(self, name), dtype=float).view()
            view.setflags(write=False)
            object.__setattr__(self, name, view)

    @property
    def horizon(self) -> int:
        """``N``."""
        return self.gamma.shape[2]

    def states(self, s0: Array, v: Array) -> Array:
        """Predicted scaled states ``(N+1, nx)`` from ``ŝ`` and the inputs ``v``."""
        return self.phi @ s0 + self.gamma @ v + self.offset

    def soft_outputs(self, s0: Array, v: Array) -> Array:
        """The soft rows' values ``G v + E ŝ + y_off`` (ns·N,)."""
        return self.g @ v + self.e @ s0 + self.y_offset

    def slacks(self, s0: Array, v: Array) -> Array:
        """The smallest slacks ``e ≥ 0`` the inputs need: ``max(0, y − ub, lb − y)`` (ns·N,)."""
        y = self.soft_outputs(s0, v)
        return np.maximum(0.0, np.maximum(y - self.ub, self.lb - y))


def prediction_stack(a: Array, b: Array, c: Array) -> Array:
    """The stacked prediction ``[Φ_k | Γ_k | o_k]`` (N+1, nx, nx + N + 1) from per-stage ``A_k``, ``B_k``, ``c_k``.

    Shapes ``(N, nx, nx)``, ``(N, nx)``, ``(N, nx)``; one product per stage.
    """
    n_h, nx = b.shape
    stack = np.zeros((n_h + 1, nx, nx + n_h + 1))
    stack[0, :, :nx] = np.eye(nx)
    stage = np.arange(n_h)
    stack[stage + 1, :, nx + stage] = b  # each stage's own input and offset, placed at once: the loop then
    stack[1:, :, -1] = c  # makes one product and one sum per stage (the call overhead, not the flops, is its cost)
    product = np.empty(stack.shape[1:])
    dot = np.dot
    prev = stack[0]
    for a_k, nxt in zip(a, stack[1:], strict=True):
        dot(a_k, prev, out=product)
        nxt += product
        prev = nxt
    return stack


def predictions(a: Array, b: Array, c: Array) -> tuple[Array, Array, Array]:
    """``Φ_k``, ``Γ_k``, ``o_k`` (module docstring): views of :func:`prediction_stack`."""
    nx = b.shape[1]
    stack = prediction_stack(a, b, c)
    return stack[:, :, :nx], stack[:, :, nx:-1], stack[:, :, -1]


def condense(a: Array, b: Array, c: Array, weights: tuple[Array, float, Array],
             soft: tuple[Array, Array, Array, Array, Array], mixed: Array) -> Condensed:
    """The condensed QP of a horizon.

    Parameters
    ----------
    a, b, c
        Per-stage scaled model ``A_k`` (N, nx, nx), ``B_k`` (N, nx), ``c_k`` (N, nx).
    weights
        ``(Q, R, P)``: stage weight (nx, nx), input weight, terminal weight (nx, nx).
    soft
        ``(C, D, y0, lb, ub)``: soft-row coefficients per slack index ``m`` and constraint,
        ``C`` (N, ns, nx), ``D`` (N, ns), offsets ``y0`` (N, ns) (``y = C s_k + D v_m + y0``),
        limits ``lb``, ``ub`` (ns,).
    mixed
        Which constraints are input-dependent (stage ``k = m``; else ``k = m + 1``), (ns,) bool.
    """
    q, r, p = weights
    n_h, nx = b.shape
    stack = prediction_stack(a, b, c)
    phi, gamma, off = stack[:, :, :nx], stack[:, :, nx:-1], stack[:, :, -1]
    w = np.empty((n_h + 1, nx, nx))
    w[:n_h] = q
    w[n_h] = p
    cols = stack.shape[2]
    gram = stack.reshape(-1, cols).T @ (w @ stack).reshape(-1, cols)  # Σ_k [Φ|Γ|o]_kᵀ W_k [Φ|Γ|o]_k
    inputs = slice(nx, nx + n_h)
    hess = 2.0 * gram[inputs, inputs]
    hess[np.diag_indices(n_h)] += 2.0 * r
    hess = 0.5 * (hess + hess.T)
    f_state, f_offset = 2.0 * gram[inputs, :nx], 2.0 * gram[inputs, -1]
    rows = _soft_rows(stack, soft, np.asarray(mixed, bool))
    lb, ub = soft[3], soft[4]
    g, e, y_off = rows[:, nx : nx + n_h], rows[:, :nx], rows[:, -1]
    return Condensed(phi=phi, gamma=gamma, offset=off, hessian=hess, f_state=f_state, f_offset=f_offset,
                     g=g, e=e, y_offset=y_off, lb=np.repeat(lb, n_h), ub=np.repeat(ub, n_h))


def _soft_rows(stack: Array, soft: tuple[Array, Array, Array, Array, Array], mix: Array) -> Array:
    """``[E | G | y_off]`` of the soft rows (ns·N, nx + N + 1), constraint by constraint (:func:`condense`).

    Row ``(j, m)`` is ``C_mj s_k + D_mj v_m + y0_mj`` on ``s_m`` (input-dependent) or ``s_{m+1}``
    (state-only): one batched product per kind.
    """
    c_soft, d_soft, y0 = soft[0], soft[1], soft[2]
    n_h, ns, nx = c_soft.shape
    rows = np.empty((ns, n_h, stack.shape[2]))
    for first, kind in ((0, mix), (1, ~mix)):
        js = np.nonzero(kind)[0]
        if js.size:
            rows[js] = np.matmul(c_soft[:, js], stack[first : first + n_h]).transpose(1, 0, 2)
    rows[:, :, -1] += y0.T
    jm = np.nonzero(mix)[0]
    stage = np.arange(n_h)
    rows[jm[:, None], stage, nx + stage] += d_soft[:, jm].T
    return rows.reshape(ns * n_h, -1)


def lti_condensed(d: MpcDescription) -> Condensed:
    """The condensed QP of a description's LTI model and soft rows."""
    lm = d.scaled_model
    n_h, nx = d.settings.horizon, d.nx
    q, r = d.stage_weights
    c, dd, lb, ub = d.soft_rows
    ns = lb.size
    a = np.broadcast_to(np.asarray(lm.A), (n_h, nx, nx))
    b = np.broadcast_to(np.asarray(lm.B)[:, 0], (n_h, nx))
    soft = (np.broadcast_to(c, (n_h, ns, nx)), np.broadcast_to(dd, (n_h, ns)), np.zeros((n_h, ns)), lb, ub)
    return condense(a, b, np.zeros((n_h, nx)), (q, r, np.asarray(d.terminal_weight)), soft,
                    np.asarray(d.soft_mixed, bool))
