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

The ZOH needs no matrix exponential per stage: along any trajectory only the beam rows of the
joint columns, of the input and of the offset change (the beam block ``M_ff⁻¹ K_ff``,
``M_ff⁻¹ B_f`` and the joint's double integrator do not), so the exact ZOH of every stage is one
affine map of those couplings (:class:`~fsms_design.numerics.BlockZoh`, composed with the
scaling once, :func:`scaled_stage_map`); the structure is read from the CasADi Jacobian, and a
model without it (or ``zoh="expm"``) takes the batched exponential
(:func:`~fsms_design.numerics.zoh_batch`) instead.

:class:`DenseLtvMpc` solves the same QP condensed (:mod:`.condensed`, :mod:`.dense`): each
pass condenses the stage models (``Φ_k``, ``Γ_k``, ``H``: a few small products per stage)
and hands DAQP the new ``H`` and rows; its working set is kept, so the solve still starts
from the previous step's active constraints.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..numerics import BlockZoh, driven_states, zoh_batch
from .condensed import Condensed, condense
from .controller import Plan, SolveRejectedError, shift_plan_guess
from .dense import DenseMpc
from .description import MpcDescription
from .linear import LinearMpc, SparseQp, _pattern

Array = NDArray[np.float64]


#: The stage discretisations of :class:`Relinearisation` (its ``zoh`` parameter).
ZOH_METHODS: tuple[str, ...] = ("auto", "expm")


def block_zoh(jac: ca.Function, x0: Array, ts: float) -> BlockZoh | None:
    """The exact per-stage ZOH without exponentials (:class:`~fsms_design.numerics.BlockZoh`), if the model allows it.

    ``jac(x, u) -> (∂f/∂x, ∂f/∂u, f)``.  Which entries of ``[A | B | c]`` change along a trajectory
    is read symbolically (an entry that depends on ``(x, u)``; the offset ``c = f − A x − B u`` of a
    row whose Jacobian does); the constant blocks are evaluated at ``(x0, 0)``.  ``None`` when the
    varying entries do not form the block of :func:`~fsms_design.numerics.driven_states`.
    """
    x, u = jac.sx_in()
    xu = ca.vertcat(x, u)
    jx, ju, _ = jac(x, u)
    sym = ca.horzcat(jx, ju)
    nx, m = sym.size1(), sym.size2() + 1
    varying = np.zeros((nx, m), bool)
    nonzero = np.zeros((nx, m), bool)
    for i in range(nx):
        for j in range(m - 1):
            varying[i, j] = ca.depends_on(sym[i, j], xu)
            nonzero[i, j] = not sym[i, j].is_zero()
    varying[:, -1] = varying[:, :-1].any(axis=1)
    a, b, f = (np.asarray(v, float) for v in jac(np.asarray(x0, float), 0.0))
    top = np.hstack([a, b, (f - a @ np.asarray(x0, float)[:, None])])
    nonzero[:, -1] = varying[:, -1] | (top[:, -1] != 0.0)
    rows = driven_states(varying, nonzero)
    return None if rows is None else BlockZoh.build(top, rows, ts)


def scaled_stage(d: MpcDescription, ad: Array, bd: Array, cd: Array) -> tuple[Array, Array, Array]:
    """Scaled stage models ``(A_k, B_k, c_k)`` of the discrete ``(A_d, B_d, c_d)`` (see ``stage_models``)."""
    s, s_inv = d.scaling, d.unscaling
    return s @ ad @ s_inv, (s @ bd)[:, :, 0] * d.input_scale, (ad @ d.x_eq + cd - d.x_eq) @ s.T


def scaled_stage_map(d: MpcDescription, bz: BlockZoh) -> tuple[Array, Array]:
    """``(g0, G)``: the scaled stage ``[vec A_k, B_k, c_k] = g0 + vec(H_k) G`` of the couplings ``H_k`` (affine).

    :class:`~fsms_design.numerics.BlockZoh` is linear in ``H_k`` and the scaling
    (:func:`scaled_stage`) a fixed similarity and shift, so the map is read off at ``H = 0``
    and at each unit coupling.
    """
    p = bz.rows.size * bz.cols.size
    units = np.zeros((p + 1, p))
    units[1:] = np.eye(p)
    a_s, b_s, c_s = scaled_stage(d, *bz(units.reshape(p + 1, bz.rows.size, bz.cols.size)))
    flat = np.hstack([a_s.reshape(p + 1, -1), b_s, c_s])
    return flat[0], flat[1:] - flat[0]


class _InPlace:
    """A CasADi function of ``(x, u)``, mapped over the N stages and evaluated into numpy buffers.

    No DM conversions, and the map expanded into one flat SX function (the same operations
    without a call per stage: ~30 % faster at N = 50, bit-identical).  CasADi is column-major:
    a mapped (densified) ``(r, c)`` output is ``(r, N·c)``, i.e. the buffer ``(N, c, r)`` read
    as ``[k, j, i] = out_k[i, j]``; :meth:`__call__` returns each as ``(N, r, c)`` (views of
    the buffers).
    """

    def __init__(self, fn: ca.Function, n_h: int) -> None:
        nx = fn.size1_in(0)
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u")
        outs = [ca.densify(o) for o in fn.call([x, u])]  # a list also for one output; buffers hold nonzeros
        dense = ca.Function(fn.name() + "_dense", [x, u], outs)
        xs, us = ca.SX.sym("x", nx, n_h), ca.SX.sym("u", 1, n_h)
        fn = ca.Function(fn.name() + "_stages", [xs, us], dense.map(n_h).call([xs, us]))
        self._fn = fn  # the buffer refers to it
        self._buf, self._eval = fn.buffer()
        self.x = np.zeros((n_h, nx))
        self.u = np.zeros(n_h)
        self._buf.set_arg(0, memoryview(self.x))
        self._buf.set_arg(1, memoryview(self.u))
        self.out = [np.zeros((n_h, fn.size2_out(i) // n_h, fn.size1_out(i))) for i in range(fn.n_out())]
        for i, o in enumerate(self.out):
            self._buf.set_res(i, memoryview(o))

    def __call__(self, xbar: Array, ubar: Array) -> list[Array]:
        self.x[:] = xbar
        self.u[:] = ubar
        self._eval()
        return [o.transpose(0, 2, 1) for o in self.out]


class Relinearisation:
    """The LTV part shared by both QP forms: stage models and soft rows along the predicted trajectory.

    Parameters
    ----------
    description
        The problem.
    iterations
        Linearise–solve passes per step (1: one QP per step).
    zoh
        How the stage models are discretised: ``"auto"`` (default) by :class:`~fsms_design.numerics.BlockZoh`
        when the model allows it (the acceleration-driven model does: only the beam rows × joint columns,
        the input and the offset change along the trajectory), else by
        :func:`~fsms_design.numerics.zoh_batch`; ``"expm"``: always :func:`~fsms_design.numerics.zoh_batch`.
        Both are the exact ZOH (they agree to round-off); ``"auto"`` needs no exponential per stage.
    **kwargs
        Passed to the QP controller (:class:`LtvMpc`: OSQP's, :class:`DenseLtvMpc`: DAQP's).
    """

    description: MpcDescription
    #: One linearise–solve pass ``(x̄, ū, x̂, t, *, first) -> Plan``: the QP form's own (:class:`LtvMpc`,
    #: :class:`DenseLtvMpc` define it; this mixin only declares what :meth:`_solve` calls).
    _pass: Callable[..., Plan]

    def _relinearisation(self, description: MpcDescription, iterations: int, zoh: str) -> None:
        if int(iterations) < 1:
            raise ValueError(f"iterations = {iterations!r}: expected an integer >= 1")
        if zoh not in ZOH_METHODS:
            raise ValueError(f"zoh = {zoh!r}: expected one of {list(ZOH_METHODS)}")
        self.iterations = int(iterations)
        d = description
        x = ca.SX.sym("x", d.nx)
        u = ca.SX.sym("u")
        f = d.model.f_accel_dynamics(x, ca.vertcat(u, 0.0))
        jx, ju = ca.jacobian(f, x), ca.jacobian(f, u)
        jac = ca.Function("ltv_jac", [x, u], [jx, ju, f])
        bz = block_zoh(jac, d.x_eq, d.settings.sample_time) if zoh == "auto" else None
        self._block_zoh = bz
        top = ca.horzcat(jx, ju, f - ca.mtimes(jx, x) - ju * u)  # [A | B | c] of the linearisation
        if bz is None:
            outs = [jx, ju, top[:, -1]]
        else:  # the couplings H_k = M_k[Y, Z], row-major, and the affine map of H_k to the scaled stage model
            outs = [ca.vec(top[bz.rows.tolist(), bz.cols.tolist()].T)]
            self._stage_map = scaled_stage_map(d, bz)
        self._mixed_idx = np.nonzero(d.soft_mixed)[0]
        if self._mixed_idx.size:  # the input-dependent soft rows in scaled coordinates (stage_soft)
            y, jy, juy = (v[self._mixed_idx.tolist(), :] for v in d.soft_jacobian(x, u))
            outs += [ca.mtimes(jy, ca.DM(d.unscaling)), juy * d.input_scale,
                     y - ca.mtimes(jy, x - ca.DM(d.x_eq)) - juy * u]
        self._stage = _InPlace(ca.Function("ltv_stage", [x, u], outs), d.settings.horizon)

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
        return self._models(self._stage(xbar, ubar))

    def _models(self, out: list[Array]) -> tuple[Array, Array, Array]:
        """:meth:`stage_models` from the stage function's outputs at the stages."""
        d = self.description
        nx = d.nx
        if self._block_zoh is None:
            a_c, b_c, aff = out[0], out[1], out[2][:, :, 0]  # (N, nx, nx), (N, nx, 1), (N, nx)
            return scaled_stage(d, *zoh_batch(a_c, b_c, d.settings.sample_time, aff))
        g0, gain = self._stage_map
        flat = out[0][:, :, 0] @ gain
        flat += g0
        return flat[:, : nx * nx].reshape(-1, nx, nx), flat[:, nx * nx : nx * nx + nx], flat[:, nx * nx + nx :]

    def stage_soft(self, xbar: Array, ubar: Array) -> tuple[Array, Array, Array]:
        """Input-dependent soft constraints linearised per stage: ``y ≈ C_k s + D_k v + y0_k``.

        Returns shapes ``(N, nm, nx)``, ``(N, nm)``, ``(N, nm)`` for the ``nm`` mixed constraints.
        """
        return self._soft(self._stage(xbar, ubar))

    def _soft(self, out: list[Array]) -> tuple[Array, Array, Array]:
        """:meth:`stage_soft` from the stage function's outputs (the last three)."""
        c, dd, y0 = out[-3:]
        return c, dd[:, :, 0], y0[:, :, 0]

    def _trajectory(self, x_hat: Array, t: float, previous: Plan | None) -> tuple[Array, Array]:
        d = self.description
        if previous is None:
            n_h = d.settings.horizon
            return np.repeat(x_hat[None, :], n_h, axis=0), np.zeros(n_h)
        age = round((t - previous.t0) / d.settings.sample_time)
        x, u = shift_plan_guess(previous, d, max(age, 1))
        x[0] = x_hat
        return x[:-1], u

    def __init__(self, description: MpcDescription, *, iterations: int = 1, zoh: str = "auto", **kwargs: Any) -> None:
        self._relinearisation(description, iterations, zoh)
        super().__init__(description, **kwargs)  # type: ignore[call-arg] - the QP controller's

    def _solve(self, x_hat: Array, t: float, previous: Plan | None) -> Plan:
        """Linearise along the shifted previous plan, solve; again along the new plan for ``iterations > 1``."""
        xbar, ubar = self._trajectory(x_hat, t, previous)
        passes = self.iterations if previous is not None else max(self.iterations, 2)
        plan = None
        for i in range(passes):
            plan = self._pass(xbar, ubar, x_hat, t, first=i == 0)
            xbar, ubar = plan.x[:-1].copy(), plan.u.copy()
        assert plan is not None
        return plan



class LtvMpc(Relinearisation, LinearMpc):
    """LTV MPC on the sparse QP with one OSQP workspace (module docstring; parameters: :class:`Relinearisation`).

    ``**kwargs`` go to :class:`~fsms_design.mpc.linear.LinearMpc`.
    """

    kind = "mpc-ltv"

    def _load(self, xbar: Array, ubar: Array) -> None:
        qp = self.qp
        lay = qp.layout
        out = self._stage(xbar, ubar)
        a_s, b_s, c_s = self._models(out)
        outside = ~qp.a_mask
        if np.any(np.abs(a_s[:, outside]) > 1e-9 * max(1.0, float(np.max(np.abs(a_s))))):
            raise SolveRejectedError("exception", "LTV stage model has entries outside the fixed sparsity pattern")
        self._A.data[qp.dyn_pos] = qp.dyn_values(a_s, b_s)
        rows = slice(lay.row_dyn, lay.row_dyn + lay.horizon * lay.nx)
        self._l[rows] = c_s.ravel()
        self._u[rows] = c_s.ravel()
        if qp.mixed_idx.size:
            c_m, d_m, y0 = self._soft(out)
            self._A.data[qp.mixed_pos] = qp.mixed_values(c_m, d_m)
            for i, j in enumerate(qp.mixed_idx):
                up = qp.soft_row_index(int(j), 0) + 2 * np.arange(lay.horizon)
                self._u[up] = 1.0 - y0[:, i]
                self._l[up + 1] = -1.0 - y0[:, i]
        self.solver.update(Ax=self._A.data)

    def _pass(self, xbar: Array, ubar: Array, x_hat: Array, t: float, *, first: bool) -> Plan:
        self._load(xbar, ubar)
        return self._solve_qp(x_hat, t, shift=first)


class DenseLtvMpc(Relinearisation, DenseMpc):
    """LTV MPC on the condensed QP with one DAQP workspace (module docstring; parameters: :class:`Relinearisation`).

    ``**kwargs`` go to :class:`~fsms_design.mpc.dense.DenseMpc`.
    """

    kind = "mpc-ltv"

    def stage_condensed(self, xbar: Array, ubar: Array) -> Condensed:
        """The condensed QP of the stage models and soft rows linearised along ``(x̄_k, ū_k)``."""
        d = self.description
        out = self._stage(xbar, ubar)
        a_s, b_s, c_s = self._models(out)
        cs, ds, y0 = self._soft_stages
        if self._mixed_idx.size:
            c_m, d_m, y0_m = self._soft(out)
            cs[:, self._mixed_idx] = c_m
            ds[:, self._mixed_idx] = d_m
            y0[:, self._mixed_idx] = y0_m
        q, r = d.stage_weights
        _, _, lb, ub = d.soft_rows
        return condense(a_s, b_s, c_s, (q, r, np.asarray(d.terminal_weight)), (cs, ds, y0, lb, ub),
                        np.asarray(d.soft_mixed, bool))

    @cached_property
    def _soft_stages(self) -> tuple[Array, Array, Array]:
        """Buffers of the soft rows per stage ``(C, D, y0)``: the LTI rows, the input-dependent ones set each pass."""
        d = self.description
        n_h = d.settings.horizon
        c, dd, lb, _ = d.soft_rows
        return (np.repeat(np.asarray(c)[None], n_h, axis=0), np.repeat(np.asarray(dd)[None], n_h, axis=0),
                np.zeros((n_h, lb.size)))

    def _pass(self, xbar: Array, ubar: Array, x_hat: Array, t: float, *, first: bool) -> Plan:
        self._load_maps(self.stage_condensed(xbar, ubar))  # the rows' bounds are the LTI ones (set at reset)
        return self._solve_dense(x_hat, t)
