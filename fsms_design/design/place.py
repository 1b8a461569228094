"""Single-input pole placement of all ``2n + 2`` closed-loop poles.

Targets: each flexible mode at ``omega_t (-zeta +- i sqrt(1 - zeta^2))`` (frequencies kept,
scaled or given, see :class:`~fsms_design.design.options.DesignOptions`) and the joint pair at
the slow regulation poles.  With one input the gain is unique.

Algorithm (in the energy coordinates, time divided by ``omega_1``; see
:mod:`~fsms_design.design.analysis`): for a target ``lambda`` the closed-loop eigenvector is
``v = (lambda I - A)^-1 B`` and ``(A - B K) v = lambda v`` holds iff ``K v = -1``.  Writing each
``v`` as a unit direction ``d`` times a length ``1/s`` (from the SVD of ``lambda I - A``, so an
``lambda`` at an open-loop eigenvalue needs no special case: ``s = 0``, the mode is left alone)
gives ``N`` real linear equations ``K [Re d, Im d, ...] = [-s, 0, ...]``.  The condition number
of the (unit-column) eigenvector matrix is the Kautsky–Nichols–Van Dooren robustness measure:
it is reported, and the realised poles are checked against the targets.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DesignError
from .analysis import Array, CArray, DesignModel
from .options import DesignOptions

#: Relative pole error above which a placement is refused as ill-conditioned.
PLACE_RTOL = 1e-6


def targets(dm: DesignModel, zeta: float, options: DesignOptions) -> CArray:
    """Upper-half-plane targets: the joint pole, then one per flexible mode [1/s]."""
    omega_t = dm.target_frequencies(options)
    flex = omega_t * complex(-zeta, np.sqrt(1.0 - zeta * zeta))
    poles = np.r_[dm.joint_poles()[:1], flex]
    scale = np.max(np.abs(poles))
    for i in range(len(poles)):
        for j in range(i):
            if abs(poles[i] - poles[j]) < 1e-9 * scale:
                raise DesignError(
                    f"place: repeated target pole {poles[i]:.6g}: one input cannot place a pole twice "
                    "(move the joint pair or the target frequencies apart)"
                )
    return poles


def _direction(a: Array, b: Array, lam: complex) -> tuple[CArray, float]:
    """Unit ``d`` and ``s >= 0`` with ``(lam I - a)^-1 b = d / s`` (``s = 0``: ``lam`` is an eigenvalue)."""
    u, sv, vh = np.linalg.svd(lam * np.eye(a.shape[0]) - a)
    smin = sv[-1]
    w = vh.conj().T @ ((smin / sv) * (u.conj().T @ b.astype(complex)))
    norm = np.linalg.norm(w)
    if norm == 0.0:
        raise DesignError(f"place: target {lam:.4g} is an uncontrollable open-loop eigenvalue")
    return w / norm, float(smin / norm)


def place_scaled(a: Array, b: Array, upper: CArray) -> tuple[Array, float]:
    """``K`` with ``eig(a - b K) = upper ∪ conj(upper)``; returns it and cond of the eigenvectors."""
    cols, rhs = [], []
    for lam in upper:
        d, s = _direction(a, b[:, 0], lam)
        if abs(lam.imag) > 0.0:
            cols += [d.real, d.imag]
            rhs += [-s, 0.0]
        else:
            cols.append(d.real)
            rhs.append(-s)
    V = np.column_stack(cols)
    if V.shape[1] != a.shape[0]:
        raise DesignError(f"place: {V.shape[1]} target poles for {a.shape[0]} states")
    K = np.linalg.solve(V.T, np.asarray(rhs))
    return K, float(np.linalg.cond(V))


def design(dm: DesignModel, zeta: float, options: DesignOptions) -> tuple[Array, Array, Array, dict[str, Any]]:
    """All ``2n+2`` poles placed: flexible pairs at ``zeta``, the joint pair slow."""
    upper = targets(dm, zeta, options)
    w = dm.omega_ref
    a = dm.At / w
    b = dm.Bt / w
    K_s, cond = place_scaled(a, b, upper / w)
    K = K_s @ dm.Tinv
    realised = np.linalg.eigvals(dm.A - dm.B @ K[None, :])
    wanted = np.r_[upper, upper.conj()]
    err = max(float(np.min(np.abs(realised - p))) / abs(p) for p in wanted)
    if not np.isfinite(err) or err > PLACE_RTOL:
        raise DesignError(
            f"place: the placement is ill-conditioned (eigenvector condition {cond:.3g}); realised poles "
            f"miss the targets by {err:.2g} (relative) > {PLACE_RTOL:g}"
        )
    ctrb = np.column_stack([np.linalg.matrix_power(a, k) @ b[:, 0] for k in range(dm.size)])
    info: dict[str, Any] = {
        "target_poles": [[float(p.real), float(p.imag)] for p in wanted],
        "max_pole_error_rel": err,
        "eigenvector_condition": cond,
        "controllability_condition": float(np.linalg.cond(ctrb)),
        "target_frequencies_rad_s": dm.target_frequencies(options).tolist(),
        "warnings": ([f"ill-conditioned placement (eigenvector condition {cond:.3g} > 1e8): "
                      "the poles are sensitive to model errors"] if cond > 1e8 else []),
    }
    g_p, g_d = dm.gains_from_k(K)
    return K, g_p, g_d, info
