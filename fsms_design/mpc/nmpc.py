"""Nonlinear MPC with CasADi: multiple shooting on the nonlinear acceleration-driven model.

Decision variables are the scaled states ``s_0..s_N``, inputs ``v_0..v_{N−1}`` and slacks
``e`` of :mod:`fsms_design.mpc.description` (the same scaling, cost, terminal weight and
soft/hard limits as the QP controllers, including the state-dependent L1 weight
``ρ₁(ŝ)``, so closed-loop costs compare like for like).  Each
shooting interval integrates ``model.f_accel_dynamics`` (Eq. 22 with ``M_fr(q_r)`` and
``N_fr``, joint acceleration held over ``Ts``) with fixed-step RK4 substeps
(``ω_max h ≤ 0.5``).  The NLP is solved by IPOPT (default) or by CasADi's ``sqpmethod``
with the ``qrqp`` QP solver, warm-started from the previous solution shifted by one sample.

Acceptance: the solver must report success **and** the constraint residuals, recomputed
here by evaluating the shooting constraints at the returned point (not the solver's own
``g``), must be below ``primal_check`` (scaled units), with the bounds on ``v`` and ``e`` met.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..numerics import rk4_accel, substep_count
from .controller import MpcController, Plan, SolveRejectedError, shift_plan_guess
from .description import MpcDescription

Array = NDArray[np.float64]

IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.max_iter": 200,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-3,
    "print_time": False,
}

SQP_OPTIONS: dict[str, Any] = {
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "print_time": False,
    "max_iter": 50,
    "tol_pr": 1e-8,
    "tol_du": 1e-8,
}


def _rk4_scaled(d: MpcDescription, substeps: int) -> ca.Function:
    """``s⁺ = F(s, v)`` in scaled coordinates: RK4 of the nonlinear model over ``Ts``."""
    s = ca.SX.sym("s", d.nx)
    v = ca.SX.sym("v")
    x = ca.DM(d.x_eq) + ca.mtimes(ca.DM(d.unscaling), s)
    x = rk4_accel(d.model, x, d.input_scale * v, d.settings.sample_time, substeps)
    s_next = ca.mtimes(ca.DM(d.scaling), x - ca.DM(d.x_eq))
    return ca.Function("F_scaled", [s, v], [s_next])


class Nmpc(MpcController):
    """Nonlinear MPC (see module docstring).

    Parameters
    ----------
    description
        The problem.
    solver
        ``"ipopt"`` or ``"sqp"`` (CasADi ``sqpmethod`` + ``qrqp``).
    substeps
        RK4 substeps per interval; default ``ceil(ω_max Ts / 0.5)``.
    options
        Overrides of :data:`IPOPT_OPTIONS` / :data:`SQP_OPTIONS` (CasADi ``nlpsol`` options).
    primal_check
        Tolerance of the recomputed constraint residual [scaled units].
    """

    kind = "nmpc"

    def __init__(self, description: MpcDescription, *, solver: str = "ipopt", substeps: int | None = None,
                 options: dict[str, Any] | None = None, primal_check: float = 1e-5,
                 slack_tol: float = 1e-3) -> None:
        if solver not in ("ipopt", "sqp"):
            raise ValueError(f"solver = {solver!r}: expected 'ipopt' or 'sqp'")
        d = description
        self.substeps = substeps or substep_count(d.model, d.settings.sample_time, ratio=0.5, max_step=math.inf)
        self.solver_name = solver
        self.primal_check = float(primal_check)
        base = IPOPT_OPTIONS if solver == "ipopt" else SQP_OPTIONS
        opts = {**base, **(options or {})}
        self._build(d, opts)
        super().__init__(description, slack_tol=slack_tol)

    def _build(self, d: MpcDescription, opts: dict[str, Any]) -> None:
        nx, n_h = d.nx, d.settings.horizon
        ns = len(d.soft_names)
        step = _rk4_scaled(d, self.substeps)
        s = ca.SX.sym("s", nx, n_h + 1)
        v = ca.SX.sym("v", n_h)
        e = ca.SX.sym("e", ns, n_h)
        p = ca.SX.sym("p", nx + 1)  # [ŝ; ρ₁(ŝ)]
        s_hat, rho = p[:nx], p[nx]
        q_w, r_w = d.stage_weights
        q_dm = ca.DM(q_w)
        cost = 0
        g = [s[:, 0] - s_hat]
        for k in range(n_h):
            cost += ca.bilin(q_dm, s[:, k], s[:, k]) + r_w * v[k] ** 2
            g.append(s[:, k + 1] - step(s[:, k], v[k]))
        cost += ca.bilin(ca.DM(d.terminal_weight), s[:, n_h], s[:, n_h])
        cost += rho * ca.sum1(ca.vec(e)) + d.settings.slack_l2 * ca.sumsqr(e)
        soft = d.soft_function
        mixed = d.soft_mixed
        x_eq, s_inv = ca.DM(d.x_eq), ca.DM(d.unscaling)
        soft_up, soft_lo = [], []
        for m in range(n_h):
            y_now = soft(x_eq + ca.mtimes(s_inv, s[:, m]), d.input_scale * v[m])
            y_next = soft(x_eq + ca.mtimes(s_inv, s[:, m + 1]), 0.0)
            y = ca.vertcat(*[y_now[j] if mixed[j] else y_next[j] for j in range(ns)])
            soft_up.append(y - e[:, m])
            soft_lo.append(y + e[:, m])
        g_all = ca.vertcat(*g, *soft_up, *soft_lo)
        w = ca.vertcat(ca.vec(s), v, ca.vec(e))
        n_eq = nx * (n_h + 1)
        n_soft = ns * n_h
        self._lbg = np.r_[np.zeros(n_eq), -np.inf * np.ones(n_soft), -np.ones(n_soft)]
        self._ubg = np.r_[np.zeros(n_eq), np.ones(n_soft), np.inf * np.ones(n_soft)]
        vb = d.input_bound
        self._lbw = np.r_[-np.inf * np.ones(nx * (n_h + 1)), -vb * np.ones(n_h), np.zeros(ns * n_h)]
        self._ubw = np.r_[np.inf * np.ones(nx * (n_h + 1)), vb * np.ones(n_h), np.inf * np.ones(ns * n_h)]
        nlp = {"x": w, "p": p, "f": cost, "g": g_all}
        name = "ipopt" if self.solver_name == "ipopt" else "sqpmethod"
        self._nlp = ca.nlpsol("nmpc", name, nlp, opts)
        self._g_fun = ca.Function("g", [w, p], [g_all])
        self._nx, self._nh, self._ns = nx, n_h, ns

    def _reset_solver(self) -> None:
        self._w: Array | None = None
        self._lam_g: Array | None = None
        self._lam_x: Array | None = None

    def _guess(self, s0: Array, t: float, previous: Plan | None) -> Array:
        d = self.description
        _nx, n_h, ns = self._nx, self._nh, self._ns
        if previous is None:
            s = np.repeat(s0[None, :], n_h + 1, axis=0)
            v = np.zeros(n_h)
        else:
            age = max(1, round((t - previous.t0) / d.settings.sample_time))
            x, u = shift_plan_guess(previous, d, age)
            s = d.to_scaled(x)
            v = u / d.input_scale
        s[0] = s0
        return np.r_[s.ravel(), np.clip(v, -d.input_bound, d.input_bound), np.zeros(ns * n_h)]

    def _solve(self, x_hat: Array, t: float, previous: Plan | None) -> Plan:
        d = self.description
        s0 = d.to_scaled(x_hat)
        w0 = self._guess(s0, t, previous)
        p = np.r_[s0, d.slack_weight(s0)]
        args: dict[str, Any] = {"x0": w0, "p": p, "lbx": self._lbw, "ubx": self._ubw,
                                "lbg": self._lbg, "ubg": self._ubg}
        sol = self._nlp(**args)
        st = self._nlp.stats()
        if not st.get("success", False):
            raise SolveRejectedError("solver_status", f"{self.solver_name}: {st.get('return_status', 'failed')}")
        w = np.asarray(sol["x"], float).ravel()
        self._check(w, p)
        nx, n_h = self._nx, self._nh
        s = w[: nx * (n_h + 1)].reshape(n_h + 1, nx)
        v = np.clip(w[nx * (n_h + 1) : nx * (n_h + 1) + n_h], -d.input_bound, d.input_bound)
        e = w[nx * (n_h + 1) + n_h :]
        iters = int(st.get("iter_count", 0))
        return Plan(t0=t, u=v * d.input_scale, states=d.to_physical(s),
                    slack_max=float(np.max(e)) if e.size else 0.0, iterations=iters)

    def _check(self, w: Array, p: Array) -> None:
        """Recompute the constraint residuals at the solution (module docstring)."""
        if not np.all(np.isfinite(w)):
            raise SolveRejectedError("residual", "non-finite solution")
        s0 = p[: self._nx]
        g = np.asarray(self._g_fun(w, p), float).ravel()
        viol = max(float(np.max(np.maximum(self._lbg - g, 0.0))), float(np.max(np.maximum(g - self._ubg, 0.0))))
        bound = max(float(np.max(np.maximum(self._lbw - w, 0.0))), float(np.max(np.maximum(w - self._ubw, 0.0))))
        scale = max(1.0, float(np.max(np.abs(s0))))
        if viol > self.primal_check * scale or bound > self.primal_check:
            raise SolveRejectedError("residual", f"constraint residual {viol:.3g}, bound residual {bound:.3g}")
