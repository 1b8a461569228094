"""Linear MPC on the design model, solved by one OSQP workspace built once.

Sparse formulation (states are variables), scaled coordinates of
:mod:`fsms_design.mpc.scaling`.  Decision vector

    z = [s_0 … s_N, v_0 … v_{N−1}, e_{1,1} … e_{ns,N}]

(scaled states, scaled inputs, soft-constraint slacks).  The QP is

    min ½ zᵀ P z + qᵀ z   s.t.   l ≤ A z ≤ u

with rows, in this order:

- ``s_0 = ŝ``                                   (initial state, nx rows; updated every step)
- ``s_{k+1} − A_d s_k − B_d v_k = c_k``           (dynamics, N·nx rows; ``c_k = 0`` for the LTI model)
- ``C_j s_k + D_j v_k − e_jm ≤ ub_j`` and ``… + e_jm ≥ lb_j`` (soft limits, 2·ns·N rows; ``k = m + 1``
  for the state-only limits, ``k = m`` for the input-dependent voltage and current)
- ``e ≥ 0``                                     (ns·N rows)
- ``|v_k| ≤ a_max/σ_u``                          (hard input limit, N rows)

``P`` holds ``2Q`` per stage, ``2P_dare`` at ``k = N``, ``2R`` per input and ``2ρ₂`` per
slack; ``q`` holds ``ρ₁(ŝ)`` per slack (updated every step, see ``MpcDescription.slack_weight``).
The sparsity pattern of ``A`` is fixed at set-up;
the LTI controller then changes only ``l``/``u`` of the initial-state rows each step, and
the LTV one (:mod:`.ltv`) also the dynamics entries (``update(Ax=…)``, same pattern) and
``c_k``.  Each step warm-starts from the previous solution shifted by one sample.

A solution is accepted only if OSQP says *solved* (or *solved inaccurate*) **and** the
primal residual ``‖max(l − Az, Az − u, 0)‖∞`` and the dual residual ``‖Pz + q + Aᵀy‖∞``,
recomputed here from the returned ``z`` and ``y``, are below the check tolerances.
Worst case: OSQP's ``max_iter`` and, as its ``time_limit``, what is left of the step's
CPU-time budget; a solve stopped by the time limit is rejected (``time_limit``) and the step
falls back to the shifted previous plan (one the wall clock stopped while CPU time was left
goes on from its last iterate).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from ..linearize import LinearModel
from .controller import MpcController, Plan, SolveRejectedError
from .description import MpcDescription

Array = NDArray[np.float64]

#: OSQP settings used unless overridden (measured in ``benchmarks``; see the module notes).
DEFAULT_OSQP: dict[str, Any] = {
    "eps_abs": 1e-4,
    "eps_rel": 1e-4,
    "max_iter": 4000,
    "polishing": False,
    "warm_starting": True,
    "check_termination": 5,
    "adaptive_rho": True,
    "verbose": False,
}

ACCEPTED_STATUS = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
TIME_LIMIT_STATUS = int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED)


@dataclass(frozen=True)
class Layout:
    """Index layout of the sparse QP (see module docstring)."""

    nx: int
    horizon: int
    ns: int

    @property
    def n_var(self) -> int:
        """Number of decision variables."""
        return self.nx * (self.horizon + 1) + self.horizon + self.ns * self.horizon

    @property
    def off_u(self) -> int:
        """Offset of ``v_0``."""
        return self.nx * (self.horizon + 1)

    @property
    def off_e(self) -> int:
        """Offset of the slacks."""
        return self.off_u + self.horizon

    def ix(self, k: int) -> int:
        """Offset of ``s_k``."""
        return k * self.nx

    def ie(self, j: int, m: int) -> int:
        """Index of slack ``e_{j,m}``, ``m = 0..N−1`` (see :class:`SparseQp` for its stage)."""
        return self.off_e + j * self.horizon + m

    @property
    def row_dyn(self) -> int:
        """First dynamics row."""
        return self.nx

    @property
    def row_soft(self) -> int:
        """First soft-constraint row."""
        return self.nx * (self.horizon + 1)

    @property
    def row_pos(self) -> int:
        """First slack-positivity row."""
        return self.row_soft + 2 * self.ns * self.horizon

    @property
    def row_input(self) -> int:
        """First input-limit row."""
        return self.row_pos + self.ns * self.horizon

    @property
    def n_con(self) -> int:
        """Number of constraint rows."""
        return self.row_input + self.horizon


def _pattern(a: Array, extra: Array | None = None) -> Array:
    """Structural nonzeros of ``a``: entries above 1e-13 of its largest, plus ``extra`` (bool mask).

    The scaled LTI model is block diagonal up to round-off (Φ decouples the modes); the
    dropped entries are below 1e-13 relative, far under any solver tolerance.
    """
    mask = np.abs(a) > 1e-13 * max(1.0, float(np.max(np.abs(a))))
    if extra is not None:
        mask |= extra
    return mask


class _Entries:
    """Coordinate entries of the constraint matrix, each tagged −1 (static) or with the index of its dynamic value."""

    def __init__(self) -> None:
        self.rows: list[int] = []
        self.cols: list[int] = []
        self.vals: list[float] = []
        self.tags: list[int] = []

    def add(self, row: int, col: int, value: float, tag: int = -1) -> None:
        """One entry of ``A`` (an explicit zero stays structural)."""
        self.rows.append(row)
        self.cols.append(col)
        self.vals.append(value)
        self.tags.append(tag)

    def matrix(self, shape: tuple[int, int]) -> sp.csc_matrix:
        """The CSC matrix of the entries."""
        return _csc(np.array(self.rows), np.array(self.cols), np.array(self.vals), shape)

    def tag_positions(self) -> Array:
        """CSC data index of every tagged entry, ordered by tag."""
        order = np.lexsort((np.array(self.rows), np.array(self.cols)))
        tag_sorted = np.array(self.tags)[order]
        dyn = tag_sorted >= 0
        return np.nonzero(dyn)[0][np.argsort(tag_sorted[dyn])]


class SparseQp:
    """The QP data with a fixed sparsity pattern and the indices needed to update it.

    Parameters
    ----------
    description
        The problem.
    a_mask, b_mask
        Structural patterns of ``A_d`` (nx, nx) and ``B_d`` (nx,) kept in ``A``.
    mixed_full
        Keep every state column in the rows of the input-dependent soft constraints
        (voltage, current) so that their coefficients can be replaced (LTV); else only the
        nonzeros of the LTI rows.

    Notes
    -----
    Slack ``e_{j,m}``, ``m = 0..N−1``, belongs to stage ``k = m`` for an input-dependent soft
    constraint (on ``s_k, v_k``) and to ``k = m + 1`` for a state-only one (on ``s_k``).
    """

    def __init__(self, description: MpcDescription, a_mask: Array, b_mask: Array, *,
                 mixed_full: bool = False) -> None:
        d = description
        c, dd, lb, ub = d.soft_rows
        self.layout = lay = Layout(d.nx, d.settings.horizon, c.shape[0])
        self.mixed = d.soft_mixed
        self.mixed_idx = np.nonzero(self.mixed)[0]
        self.a_mask = np.asarray(a_mask, bool)
        self.b_mask = np.asarray(b_mask, bool)
        self.ai, self.aj = np.nonzero(self.a_mask)
        self.bi = np.nonzero(self.b_mask)[0]
        self.per_stage = self.ai.size + self.bi.size
        self.l = np.zeros(lay.n_con)
        self.u = np.zeros(lay.n_con)
        entries = _Entries()
        self._add_dynamics(entries, d.scaled_model)
        self._add_soft(entries, (c, dd, lb, ub), mixed_full)
        self._add_bounds(entries, d.input_bound)
        self.A = entries.matrix((lay.n_con, lay.n_var))
        pos = entries.tag_positions()
        n_dyn = lay.horizon * self.per_stage
        self.dyn_pos = pos[:n_dyn]
        self.mixed_pos = pos[n_dyn:]
        self.P, self.q = _cost(d, lay)

    def _add_dynamics(self, entries: _Entries, model: LinearModel) -> None:
        """Rows ``s_0 = ŝ`` and ``s_{k+1} − A_d s_k − B_d v_k = c_k``; the ``A_d``, ``B_d`` entries are dynamic.

        Their tags run stage by stage: the masked ``A_d`` entries, then the masked ``B_d`` ones.
        """
        lay = self.layout
        nx, ai, aj, bi = lay.nx, self.ai, self.aj, self.bi
        ad, bd = model.A, model.B
        for i in range(nx):
            entries.add(i, lay.ix(0) + i, 1.0)
        for k in range(lay.horizon):
            r0 = lay.row_dyn + k * nx
            for i in range(nx):
                entries.add(r0 + i, lay.ix(k + 1) + i, 1.0)
            for m, (i, j) in enumerate(zip(ai, aj, strict=True)):
                entries.add(r0 + i, lay.ix(k) + j, -ad[i, j], k * self.per_stage + m)
            for m, i in enumerate(bi):
                entries.add(r0 + i, lay.off_u + k, -bd[i, 0], k * self.per_stage + ai.size + m)

    def _add_soft(self, entries: _Entries, rows: tuple[Array, Array, Array, Array], mixed_full: bool) -> None:
        """Rows ``C_j s_k + D_j v_k − e_jm ≤ ub_j`` and ``C_j s_k + D_j v_k + e_jm ≥ lb_j`` (Notes for ``k``).

        With ``mixed_full`` the rows of the input-dependent constraints keep every state column
        and their entries are dynamic, tagged after the dynamics ones in the order of
        :meth:`mixed_values`.
        """
        c, dd, lb, ub = rows
        lay, mixed = self.layout, self.mixed
        n_dyn = lay.horizon * self.per_stage
        for j in range(lay.ns):
            if not mixed[j] and dd[j] != 0.0:
                raise ValueError(f"soft constraint {j} depends on the input but is not marked mixed")
            full = bool(mixed[j] and mixed_full)
            nz = np.arange(lay.nx) if full else np.nonzero(c[j])[0]
            jm = int(np.searchsorted(self.mixed_idx, j))
            for m in range(lay.horizon):
                k = m if mixed[j] else m + 1
                r_up = self.soft_row_index(j, m)
                for side, sign in ((0, -1.0), (1, 1.0)):
                    base = n_dyn + ((jm * lay.horizon + m) * 2 + side) * (lay.nx + 1) if full else -1
                    for col in nz:
                        entries.add(r_up + side, lay.ix(k) + col, c[j, col], base + col if full else -1)
                    if mixed[j] and (full or dd[j] != 0.0):
                        entries.add(r_up + side, lay.off_u + k, dd[j], base + lay.nx if full else -1)
                    entries.add(r_up + side, lay.ie(j, m), sign)
                self.l[r_up], self.u[r_up] = -np.inf, ub[j]
                self.l[r_up + 1], self.u[r_up + 1] = lb[j], np.inf

    def _add_bounds(self, entries: _Entries, v_max: float) -> None:
        """Rows ``e ≥ 0`` and the hard input limit ``|v_k| ≤ v_max``."""
        lay = self.layout
        for m in range(lay.ns * lay.horizon):
            entries.add(lay.row_pos + m, lay.off_e + m, 1.0)
            self.l[lay.row_pos + m], self.u[lay.row_pos + m] = 0.0, np.inf
        for k in range(lay.horizon):
            entries.add(lay.row_input + k, lay.off_u + k, 1.0)
            self.l[lay.row_input + k], self.u[lay.row_input + k] = -v_max, v_max

    def dyn_values(self, ad: Array, bd: Array) -> Array:
        """Values for the dynamic entries from per-stage ``A_d`` (N, nx, nx) and ``B_d`` (N, nx)."""
        va = -ad[:, self.ai, self.aj]
        vb = -bd[:, self.bi]
        return np.concatenate([va, vb], axis=1).ravel()

    def mixed_values(self, c: Array, d: Array) -> Array:
        """Values for the input-dependent soft rows from per-stage ``C`` (N, nm, nx) and ``D`` (N, nm).

        Ordered as the tags: constraint, stage, (upper, lower) row, column (``nx`` states, then the input).
        """
        cd = np.concatenate([c, d[:, :, None]], axis=2)  # (N, nm, nx+1)
        cd = cd.transpose(1, 0, 2)[:, :, None, :]  # (nm, N, 1, nx+1)
        return np.repeat(cd, 2, axis=2).ravel()

    def soft_row_index(self, j: int, m: int) -> int:
        """Upper row of soft constraint ``j`` for slack ``m`` (the lower one follows it)."""
        return self.layout.row_soft + 2 * (j * self.layout.horizon + m)


def lti_sparse_qp(description: MpcDescription) -> SparseQp:
    """The sparse QP of a description's LTI model (the structural pattern of its ``A_d``, ``B_d``)."""
    lm = description.scaled_model
    return SparseQp(description, _pattern(lm.A), _pattern(lm.B[:, 0]))


def _csc(rows: Array, cols: Array, vals: Array, shape: tuple[int, int]) -> sp.csc_matrix:
    """CSC matrix built without summing or dropping entries (explicit zeros stay structural)."""
    order = np.lexsort((rows, cols))
    indptr = np.zeros(shape[1] + 1, dtype=np.int64)
    np.add.at(indptr, cols + 1, 1)
    indptr = np.cumsum(indptr)
    return sp.csc_matrix((vals[order].astype(float), rows[order], indptr), shape=shape)


def _cost(d: MpcDescription, lay: Layout) -> tuple[sp.csc_matrix, Array]:
    """Upper-triangular ``P`` and ``q`` of the cost (module docstring)."""
    q_w, r_w = d.stage_weights
    p_n = d.terminal_weight
    blocks = [sp.csc_matrix(2.0 * q_w)] * lay.horizon + [sp.csc_matrix(2.0 * np.triu(p_n))]
    n_e = lay.ns * lay.horizon
    blocks.append(sp.identity(lay.horizon, format="csc") * (2.0 * r_w))
    blocks.append(sp.identity(n_e, format="csc") * (2.0 * d.settings.slack_l2))
    p = sp.block_diag(blocks, format="csc")
    q = np.zeros(lay.n_var)
    q[lay.off_e :] = d.settings.slack_l1
    return p, q


class LinearMpc(MpcController):
    """Linear MPC on the design model at ``q_r0`` with one OSQP workspace.

    Parameters
    ----------
    description
        The problem.
    osqp_settings
        Overrides of :data:`DEFAULT_OSQP`.
    primal_check
        Tolerance of the primal residual check, in scaled units (states and inputs are O(1)
        at their limits, so 1e-3 is 0.1 % of a limit), relative to ``max(1, ‖ŝ‖∞)``.
    dual_check
        Tolerance of the dual residual check relative to ``1 + max(‖Pz‖∞, ‖Aᵀy‖∞, ‖q‖∞)`` (the
        form of OSQP's own criterion; the default is 100× its ``eps_rel``).
    shift_warm_start
        Warm-start from the previous solution shifted by one sample (else OSQP's own: unshifted).
    time_budget, slack_tol
        See :class:`~.controller.MpcController`.
    """

    kind = "mpc"
    solver_name = "osqp"

    def __init__(self, description: MpcDescription, *, osqp_settings: dict[str, Any] | None = None,
                 primal_check: float = 1e-3, dual_check: float = 1e-2, shift_warm_start: bool = True,
                 slack_tol: float = 1e-3, time_budget: float | None = None) -> None:
        self.settings = {**DEFAULT_OSQP, **(osqp_settings or {})}
        self.primal_check = float(primal_check)
        self.dual_check = float(dual_check)
        self.shift_warm_start = bool(shift_warm_start)
        self.qp = self._build_qp(description)
        p_up = self.qp.P
        self._P_full = (p_up + p_up.T - sp.diags(p_up.diagonal())).tocsr()  # P is stored upper-triangular
        super().__init__(description, slack_tol=slack_tol, time_budget=time_budget)

    def _build_qp(self, description: MpcDescription) -> SparseQp:
        return lti_sparse_qp(description)

    def _reset_solver(self) -> None:
        self.solver = osqp.OSQP()
        qp = self.qp
        self._l = qp.l.copy()
        self._u = qp.u.copy()
        self._q = qp.q.copy()
        self._rho = float(qp.q[-1]) if qp.q.size else 0.0
        self._rho_prev = self._rho
        self._A = qp.A.copy()  # current constraint matrix (the LTV controller updates its data in place)
        self._At = self._A.transpose()  # CSR view sharing ``_A.data``
        assert np.shares_memory(self._At.data, self._A.data)
        self.solver.setup(qp.P, qp.q, self._A, self._l, self._u, **self.settings)
        self._z: Array | None = None
        self._y: Array | None = None
        self._shift_maps = _shift_maps(qp.layout)

    def qp_snapshot(self) -> dict[str, Any]:
        """Copies of the current QP data and last accepted iterate (for checks and debugging).

        Keys ``P`` (full symmetric, CSR), ``q``, ``A`` (CSC), ``l``, ``u`` and ``z``, ``y`` (primal
        and dual of the last accepted solve, ``None`` if none); the problem is
        ``min ½ zᵀPz + qᵀz  s.t.  l ≤ Az ≤ u`` with OSQP's sign convention for ``y``.
        """
        return {"P": self._P_full.copy(), "q": self._q.copy(), "A": self._A.copy(), "l": self._l.copy(),
                "u": self._u.copy(), "z": None if self._z is None else self._z.copy(),
                "y": None if self._y is None else self._y.copy(), "layout": self.qp.layout}

    # ------------------------------------------------------------------ per step
    def _solve(self, x_hat: Array, t: float, previous: Plan | None) -> Plan:
        return self._solve_qp(x_hat, t, shift=True)

    def _solve_qp(self, x_hat: Array, t: float, *, shift: bool) -> Plan:
        """Update the initial-state rows, warm-start, solve and check (module docstring).

        ``shift=False`` warm-starts from the last iterate as it is (a second pass in the same step).
        """
        d = self.description
        lay = self.qp.layout
        s0 = d.to_scaled(x_hat)
        self._l[: lay.nx] = s0
        self._u[: lay.nx] = s0
        self._rho_prev, self._rho = self._rho, d.slack_weight(s0)
        self._q[lay.off_e :] = self._rho
        self.solver.update(q=self._q, l=self._l, u=self._u)
        if self._z is None:  # first step, or after a failure: start from the saturated-LQR rollout
            zs, ys = self._lqr_guess(s0)
            self.solver.warm_start(x=zs, y=ys)
        elif shift and self.shift_warm_start:
            zs, ys = self._shifted_guess(s0)
            self.solver.warm_start(x=zs, y=ys)
        left = self.solve_time_limit()
        if left <= 0.0:
            raise SolveRejectedError("time_limit", "no time left for the solve in this step")
        self.solver.update_settings(time_limit=min(left, 1e10))  # OSQP's default 1e10 s: no limit
        res = self.solver.solve(raise_error=False)
        its = int(res.info.iter)
        while res.info.status_val == TIME_LIMIT_STATUS and (left := self.remaining_time()) > 0.0:  # preempted
            self.solver.update_settings(time_limit=min(left, 1e10))
            res = self.solver.solve(raise_error=False)  # goes on from its last iterate (warm start)
            its += int(res.info.iter)
        z, y = np.asarray(res.x, float), np.asarray(res.y, float)
        if res.info.status_val not in ACCEPTED_STATUS:
            self._z = None
            reason = "time_limit" if res.info.status_val == TIME_LIMIT_STATUS else "solver_status"
            raise SolveRejectedError(reason, f"OSQP status {res.info.status!r} after {its} iterations", its)
        self._check(z, y, s0, its)
        self._z, self._y = z, y
        return self._plan_from(z, t, int(res.info.iter))

    def _check(self, z: Array, y: Array, s0: Array, its: int = 0) -> None:
        """Own acceptance checks: finite iterate, primal and dual residuals (module docstring)."""
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(y))):
            self._z = None
            raise SolveRejectedError("residual", "non-finite iterate", its)
        scale = max(1.0, float(np.max(np.abs(s0))))
        az = self._A @ z
        prim = float(np.max(np.maximum(np.maximum(self._l - az, az - self._u), 0.0)))
        pz = self._P_full @ z
        aty = self._At @ y
        dual = float(np.max(np.abs(pz + self._q + aty)))
        dual_scale = 1.0 + max(float(np.max(np.abs(pz))), float(np.max(np.abs(aty))), self._rho)
        if prim > self.primal_check * scale or dual > self.dual_check * dual_scale:
            self._z = None
            raise SolveRejectedError("residual", f"primal residual {prim:.3g}, dual residual {dual:.3g}", its)

    def _plan_from(self, z: Array, t: float, iterations: int) -> Plan:
        d = self.description
        lay = self.qp.layout
        s = z[: lay.off_u].reshape(lay.horizon + 1, lay.nx)
        v = np.clip(z[lay.off_u : lay.off_e], -d.input_bound, d.input_bound)
        e = z[lay.off_e :]
        return Plan(t0=t, u=v * d.input_scale, states=d.to_physical(s),
                    slack_max=float(np.max(e)) if e.size else 0.0, iterations=iterations)

    def _lqr_guess(self, s0: Array) -> tuple[Array, Array]:
        """Primal guess from the saturated LQR rolled out from ``s0``; duals of inactive limits."""
        d = self.description
        lay = self.qp.layout
        a, b = d.scaled_model.A, d.scaled_model.B
        z = np.zeros(lay.n_var)
        s = s0.copy()
        for k in range(lay.horizon):
            z[lay.ix(k) : lay.ix(k) + lay.nx] = s
            v = d.lqr_v(s)
            z[lay.off_u + k] = v
            s = a @ s + b[:, 0] * v
        z[lay.ix(lay.horizon) : lay.ix(lay.horizon) + lay.nx] = s
        y = np.zeros(lay.n_con)
        y[lay.row_pos : lay.row_input] = -d.slack_weight(s0)
        if not np.all(np.isfinite(z)):
            z[:] = 0.0
        return z, y

    def _shifted_guess(self, s0: Array) -> tuple[Array, Array]:
        assert self._z is not None and self._y is not None
        zmap, ymap = self._shift_maps
        d = self.description
        lay = self.qp.layout
        z = np.where(zmap >= 0, self._z[np.maximum(zmap, 0)], 0.0)
        # tail: the terminal state propagated with the saturated LQR move
        a, b = d.scaled_model.A, d.scaled_model.B
        s_n = self._z[lay.ix(lay.horizon) : lay.ix(lay.horizon) + lay.nx]
        v_n = d.lqr_v(s_n)
        z[lay.ix(lay.horizon) : lay.ix(lay.horizon) + lay.nx] = a @ s_n + b[:, 0] * v_n
        z[lay.off_u + lay.horizon - 1] = v_n
        z[: lay.nx] = s0
        y = np.where(ymap >= 0, self._y[np.maximum(ymap, 0)], 0.0)
        # the L1 weight changed: shift the e ≥ 0 duals so the slacks' stationarity still holds
        y[lay.row_pos : lay.row_input] -= self._rho - self._rho_prev
        # rows without a source: the duals their stationarity conditions give with inactive limits,
        # e ≥ 0 active at e = 0 (y = −ρ₁) and the last coupling row (y = −2 P s_N)
        for j in range(lay.ns):
            y[lay.row_pos + (j + 1) * lay.horizon - 1] = -self._rho
        r_last = lay.row_dyn + (lay.horizon - 1) * lay.nx
        s_new = z[lay.ix(lay.horizon) : lay.ix(lay.horizon) + lay.nx]
        y[r_last : r_last + lay.nx] = -2.0 * d.terminal_weight @ s_new
        return z, y


def _shift_maps(lay: Layout) -> tuple[Array, Array]:
    """Index maps of a one-sample shift: new index ← old index (−1: no source)."""
    nx, n_h, ns = lay.nx, lay.horizon, lay.ns
    zmap = -np.ones(lay.n_var, dtype=np.int64)
    for k in range(n_h):
        zmap[lay.ix(k) : lay.ix(k) + nx] = np.arange(lay.ix(k + 1), lay.ix(k + 1) + nx)
    for k in range(n_h - 1):
        zmap[lay.off_u + k] = lay.off_u + k + 1
    for j in range(ns):
        for m in range(n_h - 1):
            zmap[lay.ie(j, m)] = lay.ie(j, m + 1)
    ymap = -np.ones(lay.n_con, dtype=np.int64)
    for k in range(n_h - 1):
        ymap[lay.row_dyn + k * nx : lay.row_dyn + (k + 1) * nx] = np.arange(
            lay.row_dyn + (k + 1) * nx, lay.row_dyn + (k + 2) * nx)
    ymap[:nx] = np.arange(lay.row_dyn, lay.row_dyn + nx)  # initial-state rows take the first coupling duals
    for j in range(ns):
        for m in range(n_h - 1):
            for r in (0, 1):
                ymap[lay.row_soft + 2 * (j * n_h + m) + r] = lay.row_soft + 2 * (j * n_h + m + 1) + r
            ymap[lay.row_pos + j * n_h + m] = lay.row_pos + j * n_h + m + 1
    for k in range(n_h - 1):
        ymap[lay.row_input + k] = lay.row_input + k + 1
    return zmap, ymap
