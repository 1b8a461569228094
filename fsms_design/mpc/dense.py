"""Linear MPC on the condensed QP (:mod:`.condensed`), solved by DAQP's dual active-set method.

The QP in the N inputs is::

    min ½ vᵀ H v + (F ŝ + f_0)ᵀ v + Σ_i (ρ₁ e_i + ρ₂ e_i²)
    s.t. |v_k| ≤ v_max,   lb − e ≤ G v + E ŝ + y_off ≤ ub + e,   e ≥ 0,

the sparse problem of :mod:`.linear` with the states eliminated.  The soft rows are DAQP
*soft constraints* with the individual weights ``w = ρ₁(ŝ)`` (linear) and ``1/(2ρ₂)``
(DAQP's reciprocal quadratic weight) on each side: DAQP's penalty ``w s + s²/(2ρ)`` is then
exactly ``ρ₁ e + ρ₂ e²``, so no slack is a variable.  Needs ``slack_l2 > 0`` (a purely L1
penalty has no reciprocal weight; :func:`dense_selected` then keeps OSQP).

One DAQP workspace is set up once: the Cholesky factor of ``H`` and the constraint rows in
its coordinates are kept for every step (``H`` and ``G`` do not change for the LTI model),
and each step only replaces the linear term and the bounds and, when ``ρ₁(ŝ)`` changed, the
linear soft weights.  DAQP starts every solve from the previous step's working set (its
warm start).  After a rejected solve the workspace is set up again (a cold start).

A solution is accepted only if DAQP says optimal (or *soft optimal*: a soft row violated)
and the KKT conditions recomputed here from ``v`` and DAQP's multipliers ``λ`` hold:
stationarity ``‖H v + f + Gᵀλ_G + λ_v‖``, the input bound, and the slacks' stationarity:
the signed slack each multiplier implies, ``(λ − clip(λ, −ρ₁, ρ₁)) / (2ρ₂)``, equals the
signed violation of its row (so a row violated above has ``λ = ρ₁ + 2ρ₂ e``, below
``λ = −ρ₁ − 2ρ₂ e``, and a row within its limits ``|λ| ≤ ρ₁``) — :meth:`DenseMpc._check`.

Worst case: each solve gets DAQP's iteration cap and, as its (wall-clock) time limit, what is
left of the step's CPU-time budget (:class:`~.controller.MpcController`); a solve stopped by
either is rejected and the step falls back to the shifted previous plan (a solve the wall
clock stopped while CPU time was left, i.e. the process was preempted, goes on from its
working set).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import daqp
import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from .condensed import Condensed, lti_condensed
from .controller import MpcController, Plan, SolveRejectedError
from .description import MpcDescription

Array = NDArray[np.float64]

#: Largest ``N · n_u`` for which ``solver = "auto"`` picks the dense QP.
DENSE_MAX_INPUTS = 200

#: DAQP settings used unless overridden (its defaults, with an iteration cap that bounds the worst case).
DEFAULT_DAQP: dict[str, Any] = {"primal_tol": 1e-6, "dual_tol": 1e-12, "iter_limit": 2000}

#: DAQP exit flags: optimal, optimal with a soft constraint violated; iteration and time limits.
ACCEPTED_FLAGS = (1, 2)
TIME_LIMIT_FLAG = -7
SOFT = 8  # DAQP's sense bit of a soft constraint


def dense_selected(description: MpcDescription) -> bool:
    """Whether the linear and LTV MPC use the condensed QP: ``solver = "dense"``, or ``"auto"`` and ``N ≤ 200``.

    ``"auto"`` also needs ``slack_l2 > 0`` (the dense solver's soft rows have a quadratic weight).
    """
    st = description.settings
    if st.solver == "auto":
        return st.horizon <= DENSE_MAX_INPUTS and st.slack_l2 > 0.0
    return st.solver == "dense"


class DenseMpc(MpcController):
    """Linear MPC on the design model at ``q_r0``, condensed, with one DAQP workspace (module docstring).

    Parameters
    ----------
    description
        The problem (``slack_l2 > 0``).
    daqp_settings
        Overrides of :data:`DEFAULT_DAQP`.
    kkt_check
        Tolerance of the recomputed KKT residuals: stationarity relative to ``1 + ρ₁(ŝ)``, the
        slacks and the input bound in scaled units (:meth:`_check`).
    time_budget, slack_tol
        See :class:`~.controller.MpcController`.
    """

    kind = "mpc"
    solver_name = "dense"

    def __init__(self, description: MpcDescription, *, daqp_settings: dict[str, Any] | None = None,
                 kkt_check: float = 1e-6, time_budget: float | None = None, slack_tol: float = 1e-3) -> None:
        if description.settings.slack_l2 <= 0.0:
            raise ConfigError("mpc.solver", "dense", "'osqp' or 'auto' with slack_l2 = 0 (the dense QP needs a "
                              "quadratic slack weight)")
        self.settings = {**DEFAULT_DAQP, **(daqp_settings or {})}
        self.kkt_check = float(kkt_check)
        d = description
        self._n_h = d.settings.horizon
        self._l1 = float(d.settings.slack_l1)
        self._x_eq = np.asarray(d.x_eq)
        self._v_max = float(d.input_bound)
        self._sigma_u = float(d.input_scale)
        self._half_inv_l2 = 0.5 / float(d.settings.slack_l2)  # DAQP's reciprocal quadratic soft weight
        super().__init__(description, slack_tol=slack_tol, time_budget=time_budget)

    # ------------------------------------------------------------------ set-up
    def _condensed(self) -> Condensed:
        return lti_condensed(self.description)

    def _reset_solver(self) -> None:
        self._load(self._condensed())
        self._rho = self._l1
        self._model: Any = None  # set up at the first solve (a cold start)

    def _load(self, cq: Condensed) -> None:
        """Keep the condensed data (:meth:`_load_maps`) and the rows' senses and soft weights."""
        self._load_maps(cq)
        n_h, ns_n = self._n_h, cq.lb.size
        self._sense = np.concatenate([np.zeros(n_h, np.intc), np.full(ns_n, SOFT, np.intc)])
        self._rho_q = np.concatenate([np.zeros(n_h), np.full(ns_n, self._half_inv_l2)])
        self._w = np.concatenate([np.zeros(n_h), np.full(ns_n, self._l1)])
        self._neg_w = -self._w

    def _load_maps(self, cq: Condensed) -> None:
        """Keep the condensed data and one affine map of the physical state for everything a step needs.

        ``lin = M x̂ + c`` (:attr:`_lin`, written in place) holds, in this order, the linear
        term ``f``, the upper and the lower bounds of all rows (the input bounds ``±v_max``,
        then ``ub − y_free`` and ``lb − y_free`` of the soft rows, ``y_free = E ŝ + y_off``),
        ``ŝ`` and ``P ŝ`` (for ``ρ₁``): one product and one sum per step, and ``f`` and the
        bounds are views DAQP reads in place.  The predicted states are a second map, applied
        only when a plan's ``x`` is read (:class:`~.controller.Plan`).  The check reads the
        rows ``[I; G]`` twice in a row (``g`` and ``[I; G]ᵀ λ``).  Called once for the LTI model and at every
        pass of the LTV one (:class:`~.ltv.DenseLtvMpc`), whose rows keep the LTI limits.
        """
        d = self.description
        n_h, ns_n, nx = self._n_h, cq.lb.size, d.nx
        m = n_h + ns_n  # rows: input bounds, then the soft rows
        s, s_inv, x_eq = np.asarray(d.scaling), np.asarray(d.unscaling), self._x_eq
        self.cq = cq
        cut = np.cumsum([0, n_h, m, m, nx, nx])
        rows = np.zeros((int(cut[-1]), nx))  # [F S; 0; −E S; 0; −E S; S; P S]
        np.matmul(cq.f_state, s, out=rows[: cut[1]])
        np.matmul(-np.asarray(cq.e), s, out=rows[cut[1] + n_h : cut[2]])
        rows[cut[2] + n_h : cut[3]] = rows[cut[1] + n_h : cut[2]]
        rows[cut[3] : cut[4]] = s
        np.matmul(np.asarray(d.terminal_weight), s, out=rows[cut[4] :])
        vmax = np.full(n_h, self._v_max)
        const = np.concatenate([cq.f_offset, vmax, cq.ub - cq.y_offset, -vmax, cq.lb - cq.y_offset, np.zeros(2 * nx)])
        self._map, self._map_off = rows, const - rows @ x_eq  # lin = M (x̂ − x_eq) + offsets
        if getattr(self, "_lin", None) is None or self._lin.size != rows.shape[0]:
            self._lin = np.empty(rows.shape[0])
        lin = self._lin
        self._f, self._bu, self._bl = lin[: cut[1]], lin[cut[1] : cut[2]], lin[cut[2] : cut[3]]
        self._s, self._ps = lin[cut[3] : cut[4]], lin[cut[4] :]
        self._pred_map = np.matmul(np.matmul(s_inv, cq.phi).reshape(-1, nx), s)  # S⁻¹ Φ_k S, stacked
        self._pred_off = (cq.offset @ s_inv.T).reshape(-1) - self._pred_map @ x_eq + np.tile(x_eq, n_h + 1)
        self._input_map = np.matmul(s_inv, cq.gamma).reshape(-1, n_h)  # physical states per input
        self._hess = np.array(cq.hessian)  # writable copies: DAQP takes buffers it may write
        if getattr(self, "_rows", None) is None or self._rows.shape != (m, n_h):
            self._rows = np.zeros((m, n_h))  # every row of the QP, [I; G]: the identity written once
            self._rows[:n_h] = np.eye(n_h)
        self._rows[n_h:] = cq.g
        self._g = self._rows[n_h:]  # the soft rows DAQP takes (a contiguous block of them)
        self._new_matrices = True  # H and G to hand to the workspace at the next solve

    def _setup(self) -> None:
        """A new DAQP workspace (a cold start): factor ``H``, form the rows, set the weights."""
        model = daqp.Model()
        flag = model.setup(self._hess, self._f, self._g, self._bu, self._bl, self._sense)
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag < 0:
            raise SolveRejectedError("solver_status", f"DAQP set-up failed (exit flag {flag})")
        model.settings = self.settings
        model.soft_weights(rho_l=self._rho_q, rho_u=self._rho_q, w_l=self._w, w_u=self._w)
        self._model = model

    # ------------------------------------------------------------------ per step
    def _solve(self, x_hat: Array, t: float, previous: Plan | None) -> Plan:
        return self._solve_dense(x_hat, t)

    def _solve_dense(self, x_hat: Array, t: float) -> Plan:
        """Update ``f`` and the bounds from ``x̂``, solve from the last working set, check (module docstring)."""
        lin = self._lin
        np.matmul(self._map, x_hat, out=lin)
        lin += self._map_off
        energy = float(self._s @ self._ps)  # V(ŝ) = ŝᵀ P ŝ
        rho = self._l1 * energy if energy > 1.0 else self._l1  # ρ₁(ŝ) of soft.slack_weight
        self._send(rho)
        left = self.solve_time_limit()
        if left <= 0.0:
            raise SolveRejectedError("time_limit", "no time left for the solve in this step")
        self._model.settings = {"time_limit": left if math.isfinite(left) else 0.0}  # 0: no limit
        v, _fval, flag, info = self._model.solve()
        its = info["iterations"]
        while flag == TIME_LIMIT_FLAG and (left := self.remaining_time()) > 0.0:  # preempted: resume
            self._model.settings = {"time_limit": left}
            v, _fval, flag, info = self._model.solve()
            its += info["iterations"]
        if flag not in ACCEPTED_FLAGS:
            self._model = None
            reason = "time_limit" if flag == TIME_LIMIT_FLAG else "solver_status"
            raise SolveRejectedError(reason, f"DAQP exit flag {flag} after {its} iterations", its)
        slack = self._check(v, info["lam"], rho, its)
        return Plan(t0=t, u=v * self._sigma_u, states=self._prediction(x_hat, v), slack_max=slack, iterations=its)

    def _prediction(self, x_hat: Array, v: Array) -> Callable[[], Array]:
        """The plan's states ``(N+1, nx)``, computed when they are first read (most steps never read them).

        A :func:`functools.partial` of a module function, not a closure: the plan still pickles, and
        it holds this step's maps (a later LTV pass binds new arrays, it does not write these).
        """
        return partial(_predicted_states, self._pred_map, self._pred_off, self._input_map, x_hat.copy(), v.copy())

    def _send(self, rho: float) -> None:
        """Hand the step's data to the workspace (a new one after a rejection or at the first step)."""
        if self._model is None:
            self._set_rho(rho)
            self._setup()
        else:
            if self._new_matrices:  # LTV: new Hessian and rows, the working set is kept
                self._model.update(H=self._hess, f=self._f, A=self._g, bupper=self._bu, blower=self._bl)
            else:
                self._model.update(f=self._f, bupper=self._bu, blower=self._bl)
            if rho != self._rho:
                self._set_rho(rho)
                self._model.soft_weights(w_l=self._w, w_u=self._w)
        self._new_matrices = False
        self._rho = rho

    def _set_rho(self, rho: float) -> None:
        """The soft rows' linear weight ``ρ₁`` (and its negative, for :meth:`_check`)."""
        self._w[self._n_h :] = rho
        self._neg_w[self._n_h :] = -rho

    def _check(self, v: Array, lam: Array, rho: float, its: int) -> float:
        """KKT residuals from ``v`` and DAQP's ``λ`` (module docstring); the largest slack, or raises.

        With ``g = [v; G v]`` the rows, ``b_l ≤ g ≤ b_u`` their bounds and ``w = g − clip(g, b_l, b_u)``
        the signed violation: stationarity ``H v + f + [I; G]ᵀ λ`` relative to ``1 + ρ₁`` (the
        scale of the multipliers, and above ``‖f‖∞`` for the scaled problem), and each row's
        implied slack ``(λ − clip(λ, −ρ₁, ρ₁)) / (2ρ₂)`` (zero for the hard input bounds) against
        ``w``, in scaled units (the soft rows are normalised by their limits): an upper row
        violated by ``e`` needs ``λ = ρ₁ + 2ρ₂ e``, a lower one ``λ = −ρ₁ − 2ρ₂ e``, a row within
        its limits ``|λ| ≤ ρ₁``, and a bound is never exceeded.  Both residuals are accepted
        on their 2-norms (which bound the ∞-norms); only a step that fails that is measured in
        ∞-norms, the tolerance's norm.
        """
        rows = self._rows
        g = rows @ v
        r = self._hess @ v
        r += lam @ rows  # [I; G]ᵀ λ from the rows just read (still in cache), not a second copy of them
        r += self._f
        w = np.maximum(g, self._bl)
        np.minimum(w, self._bu, out=w)
        np.subtract(g, w, out=w)  # signed violation of every row
        implied = np.maximum(lam, self._neg_w)
        np.minimum(implied, self._w, out=implied)
        np.subtract(lam, implied, out=implied)
        implied *= self._rho_q  # the slack λ implies (0 on the hard rows)
        implied -= w
        tol = self.kkt_check
        if not (float(r @ r) <= (tol * (1.0 + rho)) ** 2 and float(implied @ implied) <= tol * tol):
            stat, prim = float(np.abs(r).max()), float(np.abs(implied).max())
            if not (stat <= tol * (1.0 + rho) and prim <= tol):
                self._model = None
                raise SolveRejectedError("residual", f"stationarity {stat:.3g}, slack or bound {prim:.3g}", its)
        soft = w[self._n_h :]
        return float(np.abs(soft).max()) if soft @ soft > 0.0 else 0.0

    def qp_data(self, x_hat: Array) -> dict[str, Any]:
        """The dense QP at ``x̂`` as DAQP takes it (for checks, peers and debugging).

        Keys ``H``, ``f``, ``G``, ``bupper``, ``blower`` (the first N entries are the input bounds),
        ``sense``, ``rho1``, ``rho_q`` (reciprocal quadratic soft weights) and ``s0``.
        """
        d = self.description
        s0 = d.to_scaled(x_hat)
        cq = self.cq
        y_free = cq.e @ s0 + cq.y_offset
        n_h = self._n_h
        bu = np.concatenate([np.full(n_h, self._v_max), cq.ub - y_free])
        bl = np.concatenate([np.full(n_h, -self._v_max), cq.lb - y_free])
        return {"H": np.array(cq.hessian), "f": cq.f_state @ s0 + cq.f_offset, "G": np.array(cq.g), "bupper": bu,
                "blower": bl, "sense": self._sense.copy(), "rho1": d.slack_weight(s0), "rho_q": self._rho_q.copy(),
                "s0": s0}

    def objective(self, x_hat: Array, u: Array) -> float:
        """The sparse QP's objective ``½ zᵀPz + qᵀz`` at the plan ``u`` [rad/s²] from ``x̂``.

        The states and the smallest slacks are those the plan implies (:class:`~.condensed.Condensed`).
        """
        d = self.description
        s0 = d.to_scaled(x_hat)
        v = np.asarray(u, float) / self._sigma_u
        s = self.cq.states(s0, v)
        q, r = d.stage_weights
        e = self.cq.slacks(s0, v)
        p = np.asarray(d.terminal_weight)
        return float(np.einsum("ki,ij,kj->", s[:-1], q, s[:-1]) + s[-1] @ p @ s[-1] + r * v @ v
                     + d.slack_weight(s0) * e.sum() + d.settings.slack_l2 * e @ e)


def _predicted_states(pred: Array, off: Array, inputs: Array, x0: Array, v: Array) -> Array:
    """Physical predicted states ``(N+1, nx)``: ``S⁻¹ Φ_k S x̂ + offsets + S⁻¹ Γ_k v`` (:meth:`DenseMpc._load_maps`)."""
    x = pred @ x0
    x += off
    x += inputs @ v
    return x.reshape(-1, x0.size)
