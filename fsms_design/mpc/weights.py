"""The MPC's cost: stage weights in scaled coordinates, the DARE terminal weight, the LQR and the effort weight.

Cost (per sample, defined in physical terms)
--------------------------------------------
    ℓ(x, u) = w_beam · E/E_ref + w_joint · ((q_r − q_r0)/q_lim)² + w_rate · (dq_r/dq_lim)²
              + w_effort · (u/a_max)²

summed over ``k = 0..N−1``; in the scaled variables ``s``, ``v`` of :mod:`.scaling` the weights
become ``w (σ/limit)²`` (:func:`scaled_weights`).  The terminal cost is ``s_N^T P s_N`` with
``P`` the solution of the discrete algebraic Riccati equation of the same weights
(:func:`dare`), so that with no active limit the MPC's first move is the unconstrained
LQR's (:func:`lqr_gain`).  The soft-constraint slacks add the exact penalty of :mod:`.soft`.

The effort weight
-----------------
``effort_weight`` absent: it is chosen so that the unconstrained LQR damps the first mode
with ``damping_target`` (:func:`effort_weight`): a scan of ``log10 r`` (:func:`effort_scan`)
brackets the target, a bisection in ``log r`` finds it.  This makes the default
aggressiveness independent of the rig's motor (``a_max``) and beam.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ..config import Mpc
from ..errors import ConfigError, DesignError
from ..modal import beam_modes

if TYPE_CHECKING:
    from .description import MpcDescription

Array = NDArray[np.float64]

#: Scan of ``log10 r`` for the effort weight: the first decades, then the widening steps.
EFFORT_GRID = np.linspace(-6.0, 10.0, 17)
#: Furthest the scan widens the grid, decade by decade, on either side [log10 r].
EFFORT_GRID_LIMITS = (-20.0, 40.0)


def scaled_weights(settings: Mpc, n: int, scales: tuple[float, float, float], rate_limit: float,
                   accel_limit: float, effort: float) -> tuple[Array, float]:
    """Diagonal ``Q`` on ``s`` and ``R`` on ``v`` for variable scales ``(σ_q, σ_dq, σ_u)`` (module docstring).

    ``w_joint (σ_q/q_lim)²``, ``w_beam`` on every modal energy coordinate, ``w_rate (σ_dq/dq_lim)²``
    and ``r (σ_u/a_max)²`` with ``r = effort``.
    """
    sq, sdq, su = scales
    q = np.zeros(2 * n + 2)
    q[0] = settings.joint_weight * (sq / settings.joint_limit) ** 2
    q[1 : n + 1] = settings.beam_weight
    q[n + 1] = settings.rate_weight * (sdq / rate_limit) ** 2
    q[n + 2 :] = settings.beam_weight
    return np.diag(q), effort * (su / accel_limit) ** 2


def dare(a: Array, b: Array, q: Array, r: float) -> Array:
    """Symmetrised solution of the discrete algebraic Riccati equation; DesignError if none."""
    # The input is rescaled to unit weight (b / sqrt(r), weight 1): the same P (it depends on
    # b r^-1 b^T only), but the Schur reordering no longer fails when r is many decades from q
    # (a strong motor, whose acceleration limit makes the effort weight ~1e9, on a slow beam).
    try:
        p = sla.solve_discrete_are(a, b / math.sqrt(r), q, np.eye(1))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"the MPC's Riccati equation (terminal cost) has no solution: {exc}") from None
    if not np.all(np.isfinite(p)):
        raise DesignError("the MPC's Riccati equation (terminal cost) returned non-finite values")
    return 0.5 * (p + p.T)


def lqr_gain(a: Array, b: Array, p: Array, r: float) -> Array:
    """Discrete LQR gain ``K = (R + Bᵀ P B)⁻¹ Bᵀ P A`` of the DARE solution ``P``, (1, nx)."""
    return np.linalg.solve(np.array([[r]]) + b.T @ p @ b, b.T @ p @ a)


def _first_mode_damping(desc: MpcDescription, r: float) -> float:
    """Damping ratio of the first beam mode of the LQR with effort ``r`` (the sampled closed loop).

    Computed in limit-scaled coordinates (the gain, hence the poles, do not depend on the
    scaling) and identified by the workbench's one rule (:func:`~fsms_design.modal.beam_modes`,
    the eigenvectors mapped back to the physical state).  NaN where the Riccati equation cannot
    be solved (extreme ``r``).
    """
    from .scaling import modal_scaling  # scaling imports this module

    a, b, q, rs = desc.problem_for(desc.limit_scales, r)
    try:
        p = dare(a, b, q, rs)
    except DesignError:
        return math.nan
    k = lqr_gain(a, b, p, rs)
    z, v = np.linalg.eig(a - b @ k)
    _, unscale = modal_scaling(desc.model, desc.energy_scale, *desc.limit_scales[:2])  # x = S^-1 s
    modes = beam_modes(desc.model, z, unscale @ v, sample_time=desc.settings.sample_time)
    return float(modes.damping_ratios[0])


def effort_scan(desc: MpcDescription) -> tuple[Array, Array]:
    """``log10 r`` and the first-mode damping of the LQR there, until the target is bracketed.

    The effort weight is relative to ``(u/a_max)²``, so the ``r`` that gives a damping target
    grows with the motor's acceleration limit over what the beam needs (``a_max`` of a strong
    motor on a slow beam is ~1e4 rad/s² and ``r`` ~1e11).  The scan starts on
    :data:`EFFORT_GRID` and widens a decade at a time, upwards while every damping found is
    above the target and downwards while every one is at or below it, up to
    :data:`EFFORT_GRID_LIMITS`.
    """
    target = desc.settings.damping_target
    grid = list(EFFORT_GRID)
    zeta = [_first_mode_damping(desc, 10.0**g) for g in grid]

    def finite() -> list[float]:
        return [z for z in zeta if math.isfinite(z)]

    while grid[-1] < EFFORT_GRID_LIMITS[1] and finite() and min(finite()) > target:
        grid.append(grid[-1] + 1.0)
        zeta.append(_first_mode_damping(desc, 10.0 ** grid[-1]))
    while grid[0] > EFFORT_GRID_LIMITS[0] and finite() and max(finite()) <= target:
        grid.insert(0, grid[0] - 1.0)
        zeta.insert(0, _first_mode_damping(desc, 10.0 ** grid[0]))
    return np.asarray(grid), np.asarray(zeta)


def effort_weight(desc: MpcDescription) -> float:
    """The effort weight whose LQR damps the first mode with ``damping_target`` (bisection in log r).

    Raises
    ------
    ConfigError
        ``mpc.damping_target`` when no effort weight on the scan reaches it.
    """
    target = desc.settings.damping_target
    grid, zeta = effort_scan(desc)
    ok = np.isfinite(zeta)
    above = ok & (zeta > target)
    below = ok & (zeta <= target)
    pairs = [i for i in range(grid.size - 1) if above[i] and below[i + 1]]
    if not pairs:
        reach = (f"{np.nanmin(zeta):.3g}..{np.nanmax(zeta):.3g}" if ok.any() else "none")
        raise ConfigError("mpc.damping_target", target,
                          f"a first-mode damping ratio the LQR reaches on this rig (found {reach})")
    lo, hi = grid[pairs[0]], grid[pairs[0] + 1]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        z_mid = _first_mode_damping(desc, 10.0**mid)
        if not math.isfinite(z_mid):
            break
        if z_mid > target:
            lo = mid
        else:
            hi = mid
    return 10.0 ** (0.5 * (lo + hi))
