"""LQR with a modal-energy state weight, the weight searched for a damping target.

In the energy coordinates ``xi`` of :mod:`~fsms_design.design.analysis` the cost is

    J = ∫ [ xi_qr^2 + sum_k W_k (omega_k^2 eta_k^2 + gamma deta_k^2) + R u^2 ] dt,   W_k = w_k c_k,
    R = M_rr / omega_j^2,

i.e. a joint term (``M_rr omega_j^2 q_r^2``, which with ``R`` alone would give the decoupled
joint the bandwidth ``omega_j`` and damping ``1/sqrt 2``) plus a weight on each beam mode's
potential and ``gamma``-weighted kinetic energy (``gamma = options.lqr_kinetic_weight``), all
in joules.  ``c_k = (omega_k / b_k)^2 (b_1 / omega_1)^2`` (``b_k`` the modal input gain)
equalises the weights: at low authority an energy weight ``w`` adds
``Δζ_k ≈ b_k sqrt(2 w / R) / (2 omega_k)`` to mode ``k``, so equal ``w c_k`` damp every mode
alike.

``lqr_modes = "least"``: one scalar ``w`` (all ``w_k = w``) is found by a scan of ``log10 w``
and Brent's method so the least-damped flexible mode reaches the target exactly.
``"all"``: then one ``w_k`` per mode is adjusted (Gauss–Newton on ``log w_k``) so every
mode reaches it.  A target the family cannot reach is a :class:`DesignError` naming the
best damping found.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.optimize as so

from ..errors import DesignError
from .analysis import Array, DesignModel, split_modes
from .options import DesignOptions

#: Scan of log10 of the scalar weight.
LOG_W_GRID = np.arange(-6.0, 12.01, 0.5)
#: Relative tolerance on the damping of the searched mode(s).
ZETA_RTOL = 1e-4


class _Lqr:
    """The LQR family of one design model; evaluations are cached by weight."""

    def __init__(self, dm: DesignModel, options: DesignOptions) -> None:
        self.dm = dm
        n = dm.n
        self.n = n
        self.gamma = options.lqr_kinetic_weight
        b = np.abs(dm.Bt[n + 2 :, 0])  # sqrt(M_rr) * sqrt(kappa_k): the modal input gains, scaled
        self.c = (dm.omega / b) ** 2 * (b[0] / dm.omega[0]) ** 2
        self.R = dm.model.M_rr / dm.joint_bandwidth**2  # u is not scaled: the same R in xi
        self.evals = 0

    def weights(self, logw: Array) -> Array:
        return self.c * 10.0 ** np.asarray(logw, float)

    def state_weight(self, logw: Array) -> Array:
        n = self.n
        w = self.weights(logw)
        q = np.zeros(self.dm.size)
        q[0] = 1.0
        q[1 : n + 1] = w
        q[n + 2 :] = self.gamma * w
        return np.diag(q)

    def gain(self, logw: Array) -> Array:
        dm = self.dm
        self.evals += 1
        P = sla.solve_continuous_are(dm.At, dm.Bt, self.state_weight(logw), np.array([[self.R]]))
        K_s = (dm.Bt.T @ P) / self.R
        return (K_s @ dm.Tinv).ravel()

    def zetas(self, logw: Array) -> Array:
        return split_modes(self.dm, self.gain(logw)).damping_ratios


def _search_least(f: _Lqr, zeta: float) -> float:
    """Scalar ``log10 w`` at which the least flexible damping equals ``zeta``."""
    n = f.n
    prev_x = None
    best = (-np.inf, None)
    for x in LOG_W_GRID:
        try:
            v = float(np.min(f.zetas(np.full(n, x)))) - zeta
        except (np.linalg.LinAlgError, ValueError):
            continue
        best = max(best, (v + zeta, x), key=lambda t: t[0])
        if v >= 0.0:
            if prev_x is None:
                raise DesignError(
                    f"lqr: target zeta = {zeta:g} is unreachable: even the smallest weight gives a least "
                    f"damping of {v + zeta:.4g} (LQR cannot lower the open-loop damping)"
                )
            return float(so.brentq(
                lambda s: float(np.min(f.zetas(np.full(n, s)))) - zeta, prev_x, x,
                xtol=1e-10, rtol=1e-12, maxiter=200,
            ))
        prev_x = x
    raise DesignError(
        f"lqr: target zeta = {zeta:g} is unreachable with the modal-energy weight: the least flexible "
        f"damping found is {best[0]:.4g} (at log10 w = {best[1]})"
    )


def _search_all(f: _Lqr, zeta: float, start: float) -> Array:
    """Per-mode ``log10 w_k`` so that every flexible mode has damping ``zeta``."""
    n = f.n
    x0 = np.full(n, start)

    def res(x: Array) -> Array:
        return f.zetas(x) / zeta - 1.0

    sol = so.least_squares(res, x0, method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                           bounds=(LOG_W_GRID[0], LOG_W_GRID[-1] + 4.0), max_nfev=200 * n)
    worst = float(np.max(np.abs(res(sol.x))))
    if worst > ZETA_RTOL:
        raise DesignError(
            f"lqr: target zeta = {zeta:g} for all modes is unreachable with per-mode energy weights "
            f"(closest: damping ratios {np.round(f.zetas(sol.x), 4).tolist()})"
        )
    return sol.x


def design(dm: DesignModel, zeta: float, options: DesignOptions) -> tuple[Array, Array, Array, dict[str, Any]]:
    """LQR gains whose least-damped (or every) flexible mode has damping ``zeta``."""
    f = _Lqr(dm, options)
    x = _search_least(f, zeta)
    logw = np.full(dm.n, x)
    if options.lqr_modes == "all" and dm.n > 1:
        logw = _search_all(f, zeta, x)
    K = f.gain(logw)
    g_p, g_d = dm.gains_from_k(K)
    w = f.weights(logw)
    info: dict[str, Any] = {
        "lqr_modes": options.lqr_modes,
        "energy_weights": w.tolist(),
        "log10_weight": logw.tolist(),
        "weight_equalisers": f.c.tolist(),
        "kinetic_weight": f.gamma,
        "joint_weight": 1.0,
        "input_weight": f.R,
        "cost": "J = int xi_qr^2 + sum_k w_k (omega_k^2 eta_k^2 + gamma deta_k^2) + R u^2 dt [J s]",
        "riccati_solves": f.evals,
    }
    return K, g_p, g_d, info
