"""Independent modal space control (IMSC): the paper's law, Eqs. 26–29, plus slow joint regulation.

Modal-space gains (mass-normalised locked modes ``Phi``, frequencies ``omega``, open-loop
ratios ``zeta_0``; targets ``zeta_t``, ``omega_t``):

    G_D = M_ff Phi diag(2 zeta_t omega_t - 2 zeta_0 omega) Phi^T M_ff          (Eq. 27 -> 29)
    G_P = M_ff Phi diag(omega_t^2 - omega^2) Phi^T M_ff

so that ``Phi^T (B_f + G_D) Phi = diag(2 zeta_t omega_t)`` and
``Phi^T (K_ff + G_P) Phi = diag(omega_t^2)``: Eq. 27 becomes the decoupled Eq. 29.  The law is
realised by the joint acceleration of Eq. 28 linearised (``N_fr dq_r`` is quadratic and drops out):

    u = ddq_r = M_fr^+ (G_D dq_f + G_P q_f),   M_fr^+ = M_fr^T / (M_fr^T M_fr),

which gives ``M_ff ddq_f + B_f dq_f + K_ff q_f = -P (G_D dq_f + G_P q_f)`` with the projector
``P = M_fr M_fr^+``.  For one mode ``P = 1`` and Eq. 29 holds exactly; for ``n > 1`` only the
part along ``M_fr`` is realised (docs/model.rst item 5) and the poles move ("spillover"): the result
reports the realised poles.

Joint regulation (docs/model.rst item 4): Eq. 28 leaves ``q_r`` a double integrator driven by the
beam, so the joint drifts.  With ``joint_compensation`` (default) the joint is regulated through
the beam-corrected joint coordinate ``z = x_j + X x_f``, where ``X`` solves the Sylvester
equation ``X F - J X = -C`` of the IMSC closed loop ``[[J, C], [0, F]]`` (``x_j = [q_r, dq_r]``,
``x_f = [q_f, dq_f]``).  ``[I, X]`` spans the left invariant subspace of the joint poles, so a
feedback ``u_j = -c^T z`` leaves every flexible eigenvalue of the IMSC loop *exactly* in place
(their right eigenvectors satisfy ``z = 0``) and puts the joint pair at the requested slow
poles (2x2 Ackermann on ``dz/dt = J z + g u_j``).  Without it, plain PD on ``q_r``
(``omega_j^2``, ``2 zeta_j omega_j``) is used and the flexible poles are perturbed (reported).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla

from ..errors import DesignError
from .analysis import Array, DesignModel
from .options import DesignOptions


def modal_gains(dm: DesignModel, zeta: float, omega_t: Array) -> tuple[Array, Array]:
    """``G_P``, ``G_D`` of the modal-space design (module docstring) [N/m], [N s/m]."""
    m = dm.model.M_ff_locked
    mphi = m @ dm.phi
    d = 2.0 * zeta * omega_t - 2.0 * dm.zeta0 * dm.omega
    p = omega_t**2 - dm.omega**2
    g_d = mphi @ np.diag(d) @ mphi.T
    g_p = mphi @ np.diag(p) @ mphi.T
    return 0.5 * (g_p + g_p.T), 0.5 * (g_d + g_d.T)


def eq28_gain(dm: DesignModel, g_p: Array, g_d: Array) -> Array:
    """The state-feedback row of Eq. 28: ``u = M_fr^+ (G_D dq_f + G_P q_f) = -K x``."""
    n = dm.n
    pinv = dm.M_fr / float(dm.M_fr @ dm.M_fr)
    K = np.zeros(dm.size)
    K[1 : n + 1] = -(pinv @ g_p)
    K[n + 2 :] = -(pinv @ g_d)
    return K


def _joint_perm(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of ``x_j = [q_r, dq_r]`` and ``x_f = [q_f, dq_f]``."""
    return np.array([0, n + 1]), np.r_[1 : n + 1, n + 2 : 2 * n + 2]


def compensated_joint_gain(dm: DesignModel, K_flex: Array) -> tuple[Array, Array]:
    """Joint feedback that places the joint pair and leaves the IMSC flexible poles untouched.

    Returns the gain row to add to ``K_flex`` and ``X`` (see module docstring).
    """
    jdx, fdx = _joint_perm(dm.n)
    a1 = dm.A - dm.B @ K_flex[None, :]
    J = a1[np.ix_(jdx, jdx)]
    C = a1[np.ix_(jdx, fdx)]
    F = a1[np.ix_(fdx, fdx)]
    lower = a1[np.ix_(fdx, jdx)]
    if np.max(np.abs(lower)) > 0.0:
        raise DesignError("imsc: the beam rows of the design model depend on the joint state; "
                          "joint compensation does not apply (use joint_compensation = false)")
    # Solve in the energy coordinates of the beam block: F spans 1..1e4 rad/s and q_f ~ 1e-3 m.
    tf = dm.T[np.ix_(fdx, fdx)]
    f_s = np.linalg.solve(tf, F @ tf)
    c_s = C @ tf
    x_s = sla.solve_sylvester(-J, f_s, -c_s)  # -J X + X F = -C
    X = x_s @ np.linalg.inv(tf)
    g = dm.B[jdx, 0] + X @ dm.B[fdx, 0]
    p1, p2 = dm.joint_poles()
    a1_c, a0_c = float(-(p1 + p2).real), float((p1 * p2).real)
    ctrb = np.column_stack([g, J @ g])
    if abs(np.linalg.det(ctrb)) < 1e-12 * max(1.0, np.linalg.norm(ctrb) ** 2):
        raise DesignError("imsc: the joint pair is not controllable through the beam-corrected coordinate")
    c = np.array([0.0, 1.0]) @ np.linalg.solve(ctrb, J @ J + a1_c * J + a0_c * np.eye(2))
    K_j = np.zeros(dm.size)
    K_j[jdx] = c
    K_j[fdx] = c @ X
    return K_j, X


def pd_joint_gain(dm: DesignModel) -> Array:
    """Plain PD on ``q_r``: ``u_j = -omega_j^2 q_r - 2 zeta_j omega_j dq_r``."""
    K_j = np.zeros(dm.size)
    K_j[0] = dm.joint_bandwidth**2
    K_j[dm.n + 1] = 2.0 * dm.joint_damping * dm.joint_bandwidth
    return K_j


def design(dm: DesignModel, zeta: float, options: DesignOptions) -> tuple[Array, Array, Array, dict[str, Any]]:
    """IMSC gains for damping ratio ``zeta`` on every mode (Eqs. 26–29) with joint regulation."""
    omega_t = dm.target_frequencies(options)
    g_p, g_d = modal_gains(dm, zeta, omega_t)
    K_flex = eq28_gain(dm, g_p, g_d)
    flex_only = np.linalg.eigvals(dm.A - dm.B @ K_flex[None, :])
    if options.joint_compensation:
        K_joint, _ = compensated_joint_gain(dm, K_flex)
        joint_law = "beam-corrected joint coordinate (flexible poles of Eq. 28 unchanged)"
    else:
        K_joint = pd_joint_gain(dm)
        joint_law = "PD on q_r (perturbs the flexible poles)"
    K = K_flex + K_joint
    upper = flex_only[flex_only.imag > 0]
    intended = omega_t * complex(0.0, 1.0) * np.sqrt(1.0 - zeta**2) - zeta * omega_t
    info: dict[str, Any] = {
        "intended_poles": [[float(z.real), float(z.imag)] for z in intended],
        "eq28_flexible_poles": [[float(z.real), float(z.imag)] for z in upper[np.argsort(np.abs(upper))]],
        "K_eq28": K_flex.tolist(),
        "K_joint": K_joint.tolist(),
        "joint_law": joint_law,
        "target_frequencies_rad_s": omega_t.tolist(),
        "G_P_realised": (-np.outer(dm.M_fr, K_flex[1 : dm.n + 1])).tolist(),
        "G_D_realised": (-np.outer(dm.M_fr, K_flex[dm.n + 2 :])).tolist(),
        "exact": dm.n == 1,
        "note": ("one mode: M_fr^+ inverts the coupling exactly, Eq. 29 holds" if dm.n == 1 else
                 "n > 1: Eq. 28 realises only the part of G_D dq_f + G_P q_f along M_fr (spillover); "
                 "the poles reported are the realised ones"),
    }
    return K, g_p, g_d, info
