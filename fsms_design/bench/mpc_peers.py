"""The workbench's MPC problem for the solvers a user would pick: the peers of benchmark 3.

- :class:`DaqpColdMpc`: the condensed QP (:mod:`fsms_design.mpc.condensed`) with a new DAQP
  workspace every step (a cold start: factorisation and active set from scratch);
- :class:`PiqpDenseMpc`: the condensed QP with the slacks as variables, PIQP's dense
  interior-point solver (one workspace, data updated each step);
- :class:`OsqpSparseMpc`: the sparse QP (:class:`fsms_design.mpc.linear.SparseQp`) in one OSQP
  workspace with OSQP's own warm start, at tolerances tight enough for a 1e-6 optimum;
- :class:`CvxpyMpc` and :class:`DoMpc` (IPOPT), which state the QP themselves (below).

The first three take the workbench's own QP data, so they solve exactly its problem; the
benchmark and the tests check that every optimum agrees with the workbench's (and the
tests, with an independent cvxpy/Clarabel oracle).  The last two state exactly the QP of
:class:`fsms_design.mpc.LinearMpc` from the public data of the
:class:`~fsms_design.mpc.MpcDescription` (scaled coordinates ``s``, ``v``):

    min  Σ_{k<N} (s_kᵀ Q s_k + R v_k²) + s_Nᵀ P s_N + ρ₂ Σ e² + ρ₁(ŝ) Σ e
    s.t. s_0 = ŝ,  s_{k+1} = A_d s_k + B_d v_k,  |v_k| ≤ v_max,  e ≥ 0,
         lb_j − e_{j,m} ≤ C_j s_k + D_j v_k ≤ ub_j + e_{j,m}
         (k = m for the input-dependent soft limits, k = m + 1 for the state-only ones),

with ``ρ₁(ŝ) = slack_l1 · max(1, ŝᵀPŝ)`` updated every step (a cvxpy ``Parameter``, a do-mpc
time-varying parameter).  do-mpc evaluates constraints at the stage ``k`` on ``(x_k, u_k)``
only, so a state-only limit on ``s_{m+1}`` is written there as ``C_j (A_d s_m + B_d v_m)``
(identical for the linear prediction model), and the slacks are extra inputs with bounds
``e ≥ 0`` and the penalty in the stage cost (do-mpc's own soft constraints have a fixed
penalty weight, not the state-dependent ``ρ₁``).

Each controller implements the :class:`~fsms_design.controller.VibrationLaw` protocol and
re-plans at every call; a failed solve (status not optimal) falls back to the saturated LQR
of the description, as the workbench's controller does, and is counted.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from typing import Any

import casadi as ca
import daqp
import numpy as np
import osqp
from numpy.typing import NDArray

from ..mpc import MpcDescription
from ..mpc.condensed import lti_condensed
from ..mpc.dense import SOFT
from ..mpc.linear import lti_sparse_qp

Array = NDArray[np.float64]

#: OSQP settings of the cvxpy peer: the workbench's tolerances (``fsms_design.mpc.linear.DEFAULT_OSQP``).
CVXPY_OSQP = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 4000, "polishing": False, "warm_starting": True}
#: IPOPT options of the do-mpc peer: silent, and told that the problem is a QP (constant Hessian
#: and Jacobians), which only makes IPOPT faster.
IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "ipopt.hessian_constant": "yes",
                 "ipopt.jac_c_constant": "yes", "ipopt.jac_d_constant": "yes"}
#: OSQP settings of the sparse peer: tight enough (with polishing) for the optimum to 1e-6.
OSQP_PEER = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 100000, "polishing": True, "warm_starting": True,
             "verbose": False}


def qp_data(d: MpcDescription) -> dict[str, Any]:
    """The QP's matrices from the description (scaled model, weights, soft rows, bounds)."""
    lm = d.scaled_model
    q, r = d.stage_weights
    c, dd, lb, ub = d.soft_rows
    return {"A": np.asarray(lm.A), "B": np.asarray(lm.B)[:, 0], "Q": np.asarray(q), "R": float(r),
            "P": np.asarray(d.terminal_weight), "C": np.asarray(c), "D": np.asarray(dd), "lb": np.asarray(lb),
            "ub": np.asarray(ub), "mixed": np.asarray(d.soft_mixed, bool), "v_max": float(d.input_bound),
            "N": int(d.settings.horizon), "nx": int(d.nx), "rho2": float(d.settings.slack_l2)}


class _PeerController(ABC):
    """Shared part: protocol, LQR fallback, statistics."""

    kind = "peer"

    def __init__(self, description: MpcDescription) -> None:
        self.description = description
        self.n_states = description.nx
        self.failures = 0
        self.last_plan: Array | None = None

    def reset(self) -> None:
        """Forget warm starts and counts (subclasses rebuild their solver state)."""
        self.failures = 0
        self.last_plan = None

    def command(self, x_hat: Array, t: float) -> float:
        """Joint acceleration [rad/s²] of the first planned move (LQR if the solve failed)."""
        d = self.description
        s0 = d.to_scaled(np.asarray(x_hat, float))
        v = self._solve(s0, d.slack_weight(s0))
        if v is None or not np.isfinite(v):
            self.failures += 1
            return d.lqr_command(x_hat)
        a_max = d.accel_limit_value
        return float(np.clip(v * d.input_scale, -a_max, a_max))

    @abstractmethod
    def _solve(self, s0: Array, rho1: float) -> float | None:
        """First planned move ``v_0`` (scaled) from ``s0`` with L1 slack weight ``rho1``; ``None`` if it failed."""


class _CondensedPeer(_PeerController):
    """Shared part of the dense peers: the workbench's condensed QP and its per-step linear term and bounds."""

    def __init__(self, description: MpcDescription) -> None:
        super().__init__(description)
        cq = lti_condensed(description)
        self.n_h = cq.horizon
        self.hessian, self.g = np.array(cq.hessian), np.array(cq.g)
        self.f_state, self.e, self.lb, self.ub = cq.f_state, cq.e, cq.lb, cq.ub
        self.v_max = float(description.input_bound)
        self.rho2 = float(description.settings.slack_l2)

    def rows(self, s0: Array) -> tuple[Array, Array, Array]:
        """``f`` and the soft rows' bounds ``(lb, ub) − E ŝ`` at ``ŝ``."""
        y = self.e @ s0
        return self.f_state @ s0, self.lb - y, self.ub - y


class DaqpColdMpc(_CondensedPeer):
    """The condensed QP solved by a new DAQP workspace every step (cold start), soft rows as in the workbench."""

    kind = "daqp-cold"

    def __init__(self, description: MpcDescription) -> None:
        super().__init__(description)
        n_h, m = self.n_h, self.lb.size
        self.sense = np.concatenate([np.zeros(n_h, np.intc), np.full(m, SOFT, np.intc)])
        self.rho_q = np.concatenate([np.zeros(n_h), np.full(m, 0.5 / self.rho2)])
        self.w = np.zeros(n_h + m)

    def _solve(self, s0: Array, rho1: float) -> float | None:
        f, lo, up = self.rows(s0)
        box = np.full(self.n_h, self.v_max)
        self.w[self.n_h :] = rho1
        model = daqp.Model()
        model.setup(self.hessian, f, self.g, np.concatenate([box, up]), np.concatenate([-box, lo]), self.sense)
        model.soft_weights(rho_l=self.rho_q, rho_u=self.rho_q, w_l=self.w, w_u=self.w)
        v, _fval, flag, _info = model.solve()
        if flag not in (1, 2):
            return None
        self.last_plan = np.array(v)
        return float(v[0])


class PiqpDenseMpc(_CondensedPeer):
    """The condensed QP with the slacks as variables, ``z = (v, e)``, by PIQP's dense solver.

    ``min ½ vᵀHv + fᵀv + ρ₂ eᵀe + ρ₁ Σ e`` with ``G v − e ≤ ub − Eŝ``, ``G v + e ≥ lb − Eŝ``,
    ``|v| ≤ v_max``, ``e ≥ 0`` (one slack per soft row, as in the sparse QP).
    """

    kind = "piqp-dense"

    def __init__(self, description: MpcDescription) -> None:
        import piqp

        super().__init__(description)
        n_h, m = self.n_h, self.lb.size
        eye = np.eye(m)
        self.p = np.asfortranarray(np.block([[self.hessian, np.zeros((n_h, m))],
                                             [np.zeros((m, n_h)), 2.0 * self.rho2 * eye]]))
        self.gm = np.asfortranarray(np.block([[self.g, -eye], [self.g, eye]]))
        self.x_l = np.concatenate([np.full(n_h, -self.v_max), np.zeros(m)])
        self.x_u = np.concatenate([np.full(n_h, self.v_max), np.full(m, np.inf)])
        self.solver = piqp.DenseSolver()
        self.solver.settings.verbose = False
        self._piqp = piqp
        self._set_up = False

    def reset(self) -> None:
        """Forget counts; the workspace is set up again at the next step."""
        super().reset()
        self._set_up = False

    def _solve(self, s0: Array, rho1: float) -> float | None:
        f, lo, up = self.rows(s0)
        m = self.lb.size
        c = np.concatenate([f, np.full(m, rho1)])
        h_l = np.concatenate([np.full(m, -np.inf), lo])
        h_u = np.concatenate([up, np.full(m, np.inf)])
        if self._set_up:
            self.solver.update(c=c, h_l=h_l, h_u=h_u)
        else:
            self.solver.setup(self.p, c, None, None, self.gm, h_l, h_u, self.x_l, self.x_u)
            self._set_up = True
        if self.solver.solve() != self._piqp.PIQP_SOLVED:
            return None
        v = np.array(self.solver.result.x[: self.n_h])
        self.last_plan = v
        return float(v[0])


class OsqpSparseMpc(_PeerController):
    """The workbench's sparse QP in one OSQP workspace, OSQP's own warm start, tolerances :data:`OSQP_PEER`."""

    kind = "osqp-sparse"

    def __init__(self, description: MpcDescription) -> None:
        super().__init__(description)
        self.qp = lti_sparse_qp(description)
        self.reset()

    def reset(self) -> None:
        """Forget counts and warm starts (a new workspace)."""
        super().reset()
        if not hasattr(self, "qp"):
            return
        qp = self.qp
        self.l, self.u, self.q = qp.l.copy(), qp.u.copy(), qp.q.copy()
        self.solver = osqp.OSQP()
        self.solver.setup(qp.P, self.q, qp.A, self.l, self.u, **OSQP_PEER)

    def _solve(self, s0: Array, rho1: float) -> float | None:
        lay = self.qp.layout
        self.l[: lay.nx] = s0
        self.u[: lay.nx] = s0
        self.q[lay.off_e :] = rho1
        self.solver.update(q=self.q, l=self.l, u=self.u)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val != int(osqp.SolverStatus.OSQP_SOLVED):
            return None
        v = np.array(res.x[lay.off_u : lay.off_e])
        self.last_plan = v
        return float(v[0])


class CvxpyMpc(_PeerController):
    """The QP as a parametrised cvxpy problem (DPP), re-solved each step.

    Parameters
    ----------
    description
        The workbench's MPC description.
    solver
        A cvxpy solver name (default ``"OSQP"``, the workbench's solver, with its tolerances).
    solver_options
        Options for ``problem.solve`` (default :data:`CVXPY_OSQP` for OSQP).
    """

    kind = "cvxpy"

    def __init__(self, description: MpcDescription, solver: str = "OSQP",
                 solver_options: dict[str, Any] | None = None) -> None:
        import cvxpy as cp

        super().__init__(description)
        self.solver = solver
        self.options = dict(CVXPY_OSQP if solver_options is None and solver == "OSQP" else (solver_options or {}))
        q = qp_data(description)
        n_h, nx = q["N"], q["nx"]
        ns = q["C"].shape[0]
        self.s0 = cp.Parameter(nx, name="s0")
        self.rho1 = cp.Parameter(nonneg=True, name="rho1")
        s = cp.Variable((n_h + 1, nx), name="s")
        v = cp.Variable(n_h, name="v")
        e = cp.Variable((ns, n_h), name="e")
        q_sqrt = np.sqrt(np.diag(q["Q"]))
        p_chol = np.linalg.cholesky(q["P"])
        cost = (cp.sum_squares(s[:n_h] @ np.diag(q_sqrt)) + cp.sum_squares(p_chol.T @ s[n_h])
                + q["R"] * cp.sum_squares(v) + q["rho2"] * cp.sum_squares(e) + self.rho1 * cp.sum(e))
        cons = [s[0] == self.s0, s[1:] == s[:-1] @ q["A"].T + cp.reshape(v, (n_h, 1), order="F") @ q["B"][None, :],
                cp.abs(v) <= q["v_max"], e >= 0]
        for j in range(ns):
            y = s[:n_h] @ q["C"][j] + q["D"][j] * v if q["mixed"][j] else s[1:] @ q["C"][j]
            cons += [y - e[j] <= q["ub"][j], y + e[j] >= q["lb"][j]]
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        if not self.problem.is_dcp(dpp=True):  # pragma: no cover - guarded by the tests
            raise RuntimeError("the cvxpy MPC problem is not DPP")
        self.v = v
        self.s = s
        self.e = e

    def _solve(self, s0: Array, rho1: float) -> float | None:
        import cvxpy as cp

        self.s0.value = s0
        self.rho1.value = rho1
        try:
            self.problem.solve(solver=self.solver, **self.options)
        except cp.error.SolverError:
            return None
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.v.value is None:
            return None
        self.last_plan = np.array(self.v.value)
        return float(self.v.value[0])

    @property
    def objective(self) -> float | None:
        """Optimal objective of the last solve."""
        return None if self.problem.value is None else float(self.problem.value)


def _import_do_mpc() -> Any:
    with warnings.catch_warnings():  # optional-feature warnings printed at import
        warnings.simplefilter("ignore")
        import do_mpc
    return do_mpc


class DoMpc(_PeerController):
    """The QP as a do-mpc MPC on a discrete-time model, solved by IPOPT (see module docstring)."""

    kind = "do-mpc"

    def __init__(self, description: MpcDescription, ipopt_options: dict[str, Any] | None = None) -> None:
        super().__init__(description)
        do_mpc = _import_do_mpc()
        q = qp_data(description)
        nx, ns = q["nx"], q["C"].shape[0]
        model = do_mpc.model.Model("discrete", "SX")
        s = model.set_variable("_x", "s", shape=(nx, 1))
        v = model.set_variable("_u", "v")
        e = model.set_variable("_u", "e", shape=(ns, 1))
        rho = model.set_variable("_tvp", "rho1")
        a_dm, b_dm = ca.DM(q["A"]), ca.DM(q["B"])
        model.set_rhs("s", ca.mtimes(a_dm, s) + b_dm * v)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = q["N"]
        mpc.settings.t_step = description.settings.sample_time
        mpc.settings.n_robust = 0
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = dict(IPOPT_OPTIONS if ipopt_options is None else ipopt_options)
        stage = (ca.bilin(ca.DM(q["Q"]), s, s) + q["R"] * v**2 + q["rho2"] * ca.sumsqr(e) + rho * ca.sum1(e))
        mpc.set_objective(mterm=ca.bilin(ca.DM(q["P"]), s, s), lterm=stage)
        mpc.set_rterm(v=0.0)
        mpc.bounds["lower", "_u", "v"] = -q["v_max"]
        mpc.bounds["upper", "_u", "v"] = q["v_max"]
        mpc.bounds["lower", "_u", "e"] = np.zeros((ns, 1))
        for j in range(ns):
            cj = ca.DM(q["C"][j][None, :])
            if q["mixed"][j]:
                y = ca.mtimes(cj, s) + float(q["D"][j]) * v
            else:  # the limit on s_{k+1}, written at stage k through the linear model
                y = ca.mtimes(ca.DM((q["C"][j] @ q["A"])[None, :]), s) + float(q["C"][j] @ q["B"]) * v
            mpc.set_nl_cons(f"soft_{j}_upper", y - e[j], ub=float(q["ub"][j]))
            mpc.set_nl_cons(f"soft_{j}_lower", -y - e[j], ub=float(-q["lb"][j]))
        self._rho = 1.0
        template = mpc.get_tvp_template()

        def tvp_fun(t_now: float) -> Any:
            template["_tvp", :, "rho1"] = self._rho
            return template

        mpc.set_tvp_fun(tvp_fun)
        with warnings.catch_warnings():  # do-mpc's own checks call numpy on CasADi symbols (a FutureWarning)
            warnings.simplefilter("ignore", FutureWarning)
            mpc.setup()
        self.mpc = mpc
        self.ns = ns
        self._started = False

    def reset(self) -> None:
        """Forget counts and history; the next step restarts IPOPT's primal guess from the measured state."""
        super().reset()
        if hasattr(self, "mpc"):
            self.mpc.reset_history()
        self._started = False

    def _solve(self, s0: Array, rho1: float) -> float | None:
        self._rho = float(rho1)
        if not self._started:
            self.mpc.x0 = s0
            self.mpc.set_initial_guess()
            self._started = True
        u0 = self.mpc.make_step(np.asarray(s0, float).reshape(-1, 1))
        if not bool(self.mpc.solver_stats.get("success", False)):
            return None
        self.last_plan = self.planned_moves()
        return float(np.asarray(u0).ravel()[0])

    def planned_moves(self) -> Array:
        """The scaled moves ``v_0..v_{N-1}`` of the last solve."""
        n_h = self.description.settings.horizon
        return np.array([float(np.asarray(self.mpc.opt_x_num["_u", k, 0]).ravel()[0]) for k in range(n_h)])
