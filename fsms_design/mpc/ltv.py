"""Linear time-varying MPC: the linear MPC re-linearised along the predicted joint trajectory.

The nonlinear acceleration-driven model (``model.f_accel_dynamics``, Eq. 22 with ``ddq_r``
prescribed) is linear in the beam coordinates; only the coupling depends on the joint:

    M_ff ddq_f + B_f dq_f + K_ff q_f = −c φ(L) (cos q_r · u − sin q_r · dq_r²),   c = m_r L_r / 2

(``M_fr = c cos q_r φ(L)``, Eq. 16, and ``N_fr dq_r = −c sin q_r dq_r² φ(L)``, Eq. 18).  Each
step the controller takes the predicted joint trajectory ``(q̄_r, dq̄_r, ū)_k`` of the previous
plan shifted by one sample (at the first step: the measured state held, zero input),
linearises there (CasADi Jacobians, evaluated in one mapped call), discretises each stage
exactly with ZOH including the affine term ``f(x̄, ū) − A x̄ − B ū``, and writes the new
values into the **same** OSQP workspace: the dynamics entries of ``A`` (``update(Ax=…)``;
the structural pattern includes the beam rows × joint columns, which are zero at rest but
not along a moving trajectory) and the affine terms into the dynamics rows of ``l = u``.
The input-dependent soft limits (armature voltage and current, which carry ``M_rf(q_r)``)
are re-linearised the same way: their coefficients into ``A`` (all state columns kept in
the pattern) and their offsets into the bounds.
With ``iterations > 1`` it re-linearises about the new plan and solves again within the step
(a sequential-QP iteration); the first step, without a previous plan, always makes two passes.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..numerics import zoh
from .controller import Plan, SolveRejectedError, shift_plan_guess
from .description import MpcDescription
from .linear import LinearMpc, SparseQp, _pattern

Array = NDArray[np.float64]


class LtvMpc(LinearMpc):
    """LTV MPC (see module docstring).

    Parameters
    ----------
    description
        The problem.
    iterations
        Linearise–solve passes per step (1: one QP per step).
    **kwargs
        Passed to :class:`~fsms_design.mpc.linear.LinearMpc`.
    """

    kind = "mpc-ltv"

    def __init__(self, description: MpcDescription, *, iterations: int = 1, **kwargs: Any) -> None:
        if int(iterations) < 1:
            raise ValueError(f"iterations = {iterations!r}: expected an integer >= 1")
        self.iterations = int(iterations)
        d = description
        x = ca.SX.sym("x", d.nx)
        u = ca.SX.sym("u")
        f = d.model.f_accel_dynamics(x, ca.vertcat(u, 0.0))
        jac = ca.Function("ltv_jac", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u), f])
        self._jac = jac.map(d.settings.horizon)
        self._soft_jac = d.soft_jacobian.map(d.settings.horizon)
        super().__init__(description, **kwargs)

    def _build_qp(self, description: MpcDescription) -> SparseQp:
        d = description
        n = d.n
        lm = d.scaled_model
        extra = np.zeros((d.nx, d.nx), bool)
        beam_rows = np.r_[1 : n + 1, n + 2 : 2 * n + 2]
        extra[np.ix_(beam_rows, [0, n + 1])] = True  # beam rows × joint columns (sin/cos terms)
        b_extra = np.zeros(d.nx, bool)
        b_extra[beam_rows] = True
        b_extra[[0, n + 1]] = True
        return SparseQp(d, _pattern(lm.A, extra), _pattern(lm.B[:, 0], b_extra), mixed_full=True)

    def stage_models(self, xbar: Array, ubar: Array) -> tuple[Array, Array, Array]:
        """Scaled per-stage ``(A_k, B_k, c_k)`` linearised at ``(x̄_k, ū_k)``, ``k = 0..N−1``.

        ``s_{k+1} = A_k s_k + B_k v_k + c_k`` with ``A_k = S A_d S⁻¹``, ``B_k = σ_u S B_d`` and
        ``c_k = S (A_d x_eq + c_d − x_eq)`` (``x = x_eq + S⁻¹ s``).
        """
        d = self.description
        a_c, b_c, f0 = self._jac(xbar.T, ubar[None, :])
        n_h, nx = d.settings.horizon, d.nx
        a_c = np.asarray(a_c).reshape(nx, n_h, nx).transpose(1, 0, 2)  # [A_0 | A_1 | …] → (N, nx, nx)
        b_c = np.asarray(b_c).reshape(nx, n_h).T[:, :, None]
        f0 = np.asarray(f0).T
        aff = f0 - np.einsum("kij,kj->ki", a_c, xbar) - b_c[:, :, 0] * ubar[:, None]
        ad, bd, cd = zoh(a_c, b_c, d.settings.sample_time, aff)
        s, s_inv = d.scaling, d.unscaling
        a_s = s @ ad @ s_inv
        b_s = (s @ bd)[:, :, 0] * d.input_scale
        c_s = (np.einsum("kij,j->ki", ad, d.x_eq) + cd - d.x_eq) @ s.T
        return a_s, b_s, c_s

    def stage_soft(self, xbar: Array, ubar: Array) -> tuple[Array, Array, Array]:
        """Input-dependent soft constraints linearised per stage: ``y ≈ C_k s + D_k v + y0_k``.

        Returns shapes ``(N, nm, nx)``, ``(N, nm)``, ``(N, nm)`` for the ``nm`` mixed constraints.
        """
        d = self.description
        n_h, nx = d.settings.horizon, d.nx
        y, jx, ju = (np.asarray(a, float) for a in self._soft_jac(xbar.T, ubar[None, :]))
        ns = y.shape[0]
        jx = jx.reshape(ns, n_h, nx).transpose(1, 0, 2)
        y, ju = y.T, ju.T
        sel = self.qp.mixed_idx
        c = jx[:, sel] @ d.unscaling
        dd = ju[:, sel] * d.input_scale
        y0 = y[:, sel] - np.einsum("kji,ki->kj", jx[:, sel], xbar - d.x_eq) - ju[:, sel] * ubar[:, None]
        return c, dd, y0

    def _trajectory(self, x_hat: Array, t: float, previous: Plan | None) -> tuple[Array, Array]:
        d = self.description
        if previous is None:
            n_h = d.settings.horizon
            return np.repeat(x_hat[None, :], n_h, axis=0), np.zeros(n_h)
        age = round((t - previous.t0) / d.settings.sample_time)
        x, u = shift_plan_guess(previous, d, max(age, 1))
        x = x.copy()
        x[0] = x_hat
        return x[:-1], u

    def _load(self, xbar: Array, ubar: Array) -> None:
        qp = self.qp
        lay = qp.layout
        a_s, b_s, c_s = self.stage_models(xbar, ubar)
        outside = ~qp.a_mask
        if np.any(np.abs(a_s[:, outside]) > 1e-9 * max(1.0, float(np.max(np.abs(a_s))))):
            raise SolveRejectedError("exception", "LTV stage model has entries outside the fixed sparsity pattern")
        self._A.data[qp.dyn_pos] = qp.dyn_values(a_s, b_s)
        rows = slice(lay.row_dyn, lay.row_dyn + lay.horizon * lay.nx)
        self._l[rows] = c_s.ravel()
        self._u[rows] = c_s.ravel()
        if qp.mixed_idx.size:
            c_m, d_m, y0 = self.stage_soft(xbar, ubar)
            self._A.data[qp.mixed_pos] = qp.mixed_values(c_m, d_m)
            for i, j in enumerate(qp.mixed_idx):
                up = qp.soft_row_index(int(j), 0) + 2 * np.arange(lay.horizon)
                self._u[up] = 1.0 - y0[:, i]
                self._l[up + 1] = -1.0 - y0[:, i]
        self.solver.update(Ax=self._A.data)

    def _solve(self, x_hat: Array, t: float, previous: Plan | None) -> Plan:
        xbar, ubar = self._trajectory(x_hat, t, previous)
        passes = self.iterations if previous is not None else max(self.iterations, 2)
        plan = None
        for i in range(passes):
            self._load(xbar, ubar)
            plan = self._solve_qp(x_hat, t, shift=(i == 0))
            xbar, ubar = plan.x[:-1].copy(), plan.u.copy()
        assert plan is not None
        return plan
