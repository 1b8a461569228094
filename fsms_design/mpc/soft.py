"""The MPC's soft constraints: outputs over their limits, their linearisation, violations and slack weights.

Constraints
-----------
Hard, on the input: ``|u| ≤ a_max`` (:mod:`.limits`).  Soft, on the predicted states
``k = 1..N`` (with slacks ``e ≥ 0``, so the problem is feasible from any measured state):
``|q_r| ≤ joint_limit`` (absolute stops, symmetric about zero), ``|dq_r| ≤ rate_limit``, and
optionally ``|w_tip| ≤ tip_limit``; soft on each planned move ``k = 0..N−1``: the
quasi-static armature voltage (and current) the move needs, including the beam's reaction
torque (:func:`soft_function`).  All are normalised by their limits; the QP controllers
linearise them (:func:`soft_linear`: the LTI one at rest, :func:`lti_soft_rows`, the LTV one
along the predicted trajectory), the NMPC uses them as they are.

Exact penalty
-------------
The slacks cost ``ρ₁ Σ e + ρ₂ Σ e²``.  The L1 weight is an exact penalty: when the
hard-constrained problem is feasible and the weight exceeds the largest multiplier of those
constraints, the soft problem has the same solution with zero slacks.  The multipliers grow
with the disturbance: they scale with the optimal cost, which is at least ``V(ŝ) = ŝᵀ P ŝ``
(the unconstrained optimum).  Measured in closed loop on four rigs (unitau and the heavy,
stiff and point-mass-link non-preset rigs of the tests), n = 2, joint limits 0.05..0.3 rad
and plucks 0.02..0.2 m, the multipliers of problems solved with zero slack stayed below
``0.5 · max(1, V(ŝ))`` in all but one case (``1.4 · max(1, V(ŝ))``, point-mass link).  The L1
weight is therefore set at every step to

    ρ₁(ŝ) = slack_l1 · max(1, V(ŝ)),   slack_l1 = 10 by default (≥ 7× the largest seen),

which keeps it exact for any disturbance size without making small problems stiff
(:func:`slack_weight`; the tests check the multipliers against it).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .limits import amplifier_headroom

if TYPE_CHECKING:
    from .description import MpcDescription

Array = NDArray[np.float64]

#: Soft constraints that depend on the input (applied to the moves ``k = 0..N−1``).
MIXED = ("voltage", "current")


def soft_names(desc: MpcDescription) -> tuple[str, ...]:
    """Names of the soft constraints, in the order of :func:`soft_function`'s outputs."""
    names = ["joint", "rate"]
    if desc.settings.tip_limit is not None:
        names.append("tip")
    if desc.amplifier_limits:
        names.append("voltage")
        if desc.model.rig.motor.current_limit is not None:
            names.append("current")
    return tuple(names)


def soft_function(desc: MpcDescription) -> ca.Function:
    """CasADi ``y(x, u)``: every soft-constrained output divided by its limit (``|y_j| ≤ 1``).

    ``joint = q_r/joint_limit``, ``rate = dq_r/rate_limit``, ``tip = w_tip/tip_limit``, and with
    ``amplifier_limits`` the quasi-static armature voltage and current of the motion
    (``τ = M_rr u + M_rf(q_r) ddq_f(x, u) + B_r dq_r``, the joint row of Eq. 14 with
    ``ddq_f`` from the flexible rows, Eqs. 15–16 and 22; ``i = τ/(n_m K_t)``,
    ``V = R_a i + K_e n_m dq_r``) divided by what is left of the limits after the Coulomb
    friction ``τ_c`` (:func:`~fsms_design.mpc.limits.amplifier_headroom`).  The amplifier
    limits bound the torque the beam's reaction ``M_rf ddq_f`` needs on top of ``M_rr u``;
    they are met at the MPC samples (the voltage between samples follows the beam's motion).
    """
    model, rig, st = desc.model, desc.model.rig, desc.settings
    n = desc.n
    x = ca.SX.sym("x", desc.nx)
    u = ca.SX.sym("u")
    outs = [x[0] / st.joint_limit, x[n + 1] / desc.rate_limit_value]
    if st.tip_limit is not None:
        outs.append(ca.dot(ca.DM(model.tip), x[1 : n + 1]) / st.tip_limit)
    if desc.amplifier_limits:
        mot = rig.motor
        dx = model.f_accel_dynamics(x, ca.vertcat(u, 0.0))
        m_rf = model.coupling * ca.cos(x[0]) * ca.DM(model.tip)
        tau = model.M_rr * u + ca.dot(m_rf, dx[n + 2 :]) + rig.link.viscous_friction * x[n + 1]
        current = tau / (mot.gear_ratio * mot.torque_constant)
        voltage = mot.resistance * current + mot.back_emf_constant * mot.gear_ratio * x[n + 1]
        v_room, i_room = amplifier_headroom(model)
        outs.append(voltage / v_room)
        if i_room is not None:
            outs.append(current / i_room)
    return ca.Function("soft_outputs", [x, u], [ca.vertcat(*outs)])


def soft_jacobian(desc: MpcDescription) -> ca.Function:
    """CasADi ``(y, ∂y/∂x, ∂y/∂u)`` of :func:`soft_function` at ``(x, u)``."""
    x = ca.SX.sym("x", desc.nx)
    u = ca.SX.sym("u")
    y = desc.soft_function(x, u)
    return ca.Function("soft_jac", [x, u], [y, ca.jacobian(y, x), ca.jacobian(y, u)])


def soft_linear(desc: MpcDescription, xbar: ArrayLike, ubar: float) -> tuple[Array, Array, Array]:
    """Soft outputs linearised at ``(x̄, ū)`` in scaled coordinates: ``y ≈ C s + D v + y₀``.

    Returns
    -------
    C, D, y0
        Shapes ``(ns, nx)``, ``(ns,)``, ``(ns,)``.
    """
    xbar = np.asarray(xbar, float)
    y, jx, ju = (np.asarray(a, float) for a in desc.soft_jacobian(xbar, float(ubar)))
    c = jx @ desc.unscaling
    d = ju[:, 0] * desc.input_scale
    y0 = y[:, 0] - jx @ (xbar - desc.x_eq) - ju[:, 0] * float(ubar)
    return c, d, y0


def lti_soft_rows(desc: MpcDescription) -> tuple[Array, Array, Array, Array]:
    """LTI soft-constraint rows at ``(x_eq, 0)``: ``lb ≤ C s + D v ≤ ub`` (``y₀`` moved into the bounds).

    Entries below 1e-14 of the largest are round-off of the modal decoupling and dropped.
    """
    c, d, y0 = soft_linear(desc, desc.x_eq, 0.0)
    c[np.abs(c) < 1e-14 * max(1.0, float(np.max(np.abs(c))))] = 0.0
    return c, d, -1.0 - y0, 1.0 - y0


def violations(desc: MpcDescription, x: ArrayLike, u: ArrayLike) -> Array:
    """Violation of each soft constraint (fraction of its limit) at states ``(K, nx)`` and inputs ``(K,)``."""
    x = np.atleast_2d(np.asarray(x, float))
    u = np.broadcast_to(np.asarray(u, float), x.shape[:1])
    y = np.asarray(desc.soft_function.map(x.shape[0])(x.T, u[None, :]), float).T
    return np.maximum(0.0, np.abs(y) - 1.0)


def slack_weight(slack_l1: float, terminal_weight: Array, s0: ArrayLike) -> float:
    """L1 exact-penalty weight ``ρ₁ = slack_l1 · max(1, s0ᵀ P s0)`` for scaled state ``s0`` (module docstring)."""
    s0 = np.asarray(s0, float)
    v = float(s0 @ terminal_weight @ s0)
    return slack_l1 * max(1.0, v) if math.isfinite(v) else slack_l1
