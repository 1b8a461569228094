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
stationarity ``‖H v + f + Gᵀλ_G + λ_v‖∞``, the input bound, and the slacks' stationarity:
the slack each multiplier implies, ``(|λ| − ρ₁)⁺ / (2ρ₂)``, equals the violation of its row
(so a violated row has ``|λ| = ρ₁ + 2ρ₂ e`` and a row within its limits ``|λ| ≤ ρ₁``).

Worst case: each solve gets DAQP's iteration cap and, as its (wall-clock) time limit, what is
left of the step's CPU-time budget (:class:`~.controller.MpcController`); a solve stopped by
either is rejected and the step falls back to the shifted previous plan (a solve the wall
clock stopped while CPU time was left, i.e. the process was preempted, goes on from its
working set).
"""

from __future__ import annotations

import math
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
        """Keep the condensed data: the maps of one step (:meth:`_load_maps`) and the bounds and weights of the rows."""
        self._load_maps(cq)
        n_h, ns_n = self._n_h, cq.lb.size
        self._lb, self._ub = np.asarray(cq.lb), np.asarray(cq.ub)
        self._bu = np.concatenate([np.full(n_h, self._v_max), cq.ub])
        self._bl = np.concatenate([np.full(n_h, -self._v_max), cq.lb])
        self._sense = np.concatenate([np.zeros(n_h, np.intc), np.full(ns_n, SOFT, np.intc)])
        self._rho_q = np.concatenate([np.zeros(n_h), np.full(ns_n, self._half_inv_l2)])
        self._w = np.concatenate([np.zeros(n_h), np.full(ns_n, self._l1)])

    def _load_maps(self, cq: Condensed) -> None:
        """Keep the condensed data and the maps of one step (every ŝ-map premultiplied by ``S``).

        One product ``M δx`` (``δx = x̂ − x_eq``) then gives the linear term, the soft rows'
        free part, ``ŝ`` and ``P ŝ`` (for ``ρ₁``) and the free state prediction; the
        stationarity check is one product ``[H | I | Gᵀ] [v; λ]``.  The rows' limits are the
        bounds of :meth:`_load` (the same for the LTV model's rows, :class:`~.ltv.DenseLtvMpc`).
        """
        d = self.description
        n_h, ns_n, nx = self._n_h, cq.lb.size, d.nx
        s, s_inv = np.asarray(d.scaling), np.asarray(d.unscaling)
        self.cq = cq
        cuts = self._cuts = (n_h, n_h + ns_n, n_h + ns_n + nx, n_h + ns_n + 2 * nx)
        m = self._state_map = np.empty((cuts[3] + (n_h + 1) * nx, nx))  # [F S; E S; S; P S; S⁻¹ Φ_k S]
        np.matmul(cq.f_state, s, out=m[: cuts[0]])
        np.matmul(cq.e, s, out=m[cuts[0] : cuts[1]])
        m[cuts[1] : cuts[2]] = s
        np.matmul(np.asarray(d.terminal_weight), s, out=m[cuts[2] : cuts[3]])
        np.matmul(np.matmul(s_inv, cq.phi).reshape(-1, nx), s, out=m[cuts[3] :])
        off = np.concatenate([cq.f_offset, cq.y_offset, np.zeros(2 * nx), (cq.offset @ s_inv.T).reshape(-1)])
        self._state_off = off if np.any(off) else None
        self._input_map = np.matmul(s_inv, cq.gamma).reshape(-1, n_h)  # physical states per input
        self._hess = np.array(cq.hessian)  # writable copies: DAQP takes buffers it may write
        self._g = np.array(cq.g)
        kkt = self._kkt = np.empty((n_h, 2 * n_h + ns_n))  # [H | I | Gᵀ]
        kkt[:, :n_h] = cq.hessian
        kkt[:, n_h : 2 * n_h] = np.eye(n_h)
        kkt[:, 2 * n_h :] = cq.g.T
        self._new_matrices = True  # H and G to hand to the workspace at the next solve

    def _setup(self, f: Array) -> None:
        """A new DAQP workspace (a cold start): factor ``H``, form the rows, set the weights."""
        model = daqp.Model()
        flag = model.setup(self._hess, f, self._g, self._bu, self._bl, self._sense)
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
        c_f, c_y, c_s, c_p = self._cuts
        dx = x_hat - self._x_eq
        lin = self._state_map @ dx
        if self._state_off is not None:
            lin += self._state_off
        f, y_free = lin[:c_f], lin[c_f:c_y]
        energy = float(lin[c_y:c_s] @ lin[c_s:c_p])  # V(ŝ) = ŝᵀ P ŝ
        rho = self._l1 * energy if energy > 1.0 else self._l1  # ρ₁(ŝ) of soft.slack_weight
        np.subtract(self._ub, y_free, out=self._bu[c_f:])
        np.subtract(self._lb, y_free, out=self._bl[c_f:])
        self._send(f, rho)
        left = self.remaining_time()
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
        y = self._g @ v
        y += y_free
        slack = self._check(v, f, y, info["lam"], rho, its)
        x = (lin[c_p:] + self._input_map @ v).reshape(c_f + 1, -1)
        x += self._x_eq
        return Plan(t0=t, u=v * self._sigma_u, x=x, slack_max=slack, iterations=its)

    def _send(self, f: Array, rho: float) -> None:
        """Hand the step's data to the workspace (a new one after a rejection or at the first step)."""
        if self._model is None:
            self._w[self._n_h :] = rho
            self._setup(f)
        else:
            if self._new_matrices:  # LTV: new Hessian and rows, the working set is kept
                self._model.update(H=self._hess, f=f, A=self._g, bupper=self._bu, blower=self._bl)
            else:
                self._model.update(f=f, bupper=self._bu, blower=self._bl)
            if rho != self._rho:
                self._w[self._n_h :] = rho
                self._model.soft_weights(w_l=self._w, w_u=self._w)
        self._new_matrices = False
        self._rho = rho

    def _check(self, v: Array, f: Array, y: Array, lam: Array, rho: float, its: int) -> float:
        """KKT residuals from ``v`` and DAQP's ``λ`` (module docstring); the largest slack, or raises.

        Stationarity in ``v`` relative to ``1 + ρ₁`` (the scale of the multipliers, and above
        ``‖f‖∞`` for the scaled problem); the slacks' stationarity as the slack each multiplier
        implies, ``(|λ| − ρ₁)⁺/(2ρ₂)``, against the row's violation ``max(0, y − ub, lb − y)``,
        and the input bound, both in scaled units (the soft rows are normalised by their limits).
        """
        r = self._kkt @ np.concatenate((v, lam))
        r += f
        stat = np.abs(r).max()
        viol = np.maximum(y - self._ub, self._lb - y)
        np.maximum(viol, 0.0, out=viol)
        implied = np.abs(lam[self._n_h :])
        implied -= rho
        np.maximum(implied, 0.0, out=implied)
        implied *= self._half_inv_l2
        implied -= viol
        prim = max(np.abs(implied).max(), np.abs(v).max() - self._v_max)
        if not (stat <= self.kkt_check * (1.0 + rho) and prim <= self.kkt_check):
            self._model = None
            raise SolveRejectedError("residual", f"stationarity {stat:.3g}, slack or bound {prim:.3g}", its)
        return float(viol.max())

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
