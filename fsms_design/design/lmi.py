"""Robust regional pole placement by LMIs (Chilali–Gahinet D-stability), solved with cvxpy.

Region: every closed-loop pole in the damping cone ``zeta >= target``, with decay rate
``-Re(lambda) >= alpha`` and modulus ``|lambda| <= r``.  With ``M = A_cl X = A X - B Y``,
``X = X^T > 0`` common to every vertex and ``K = Y X^-1`` (Lyapunov shaping):

    decay:  M + M^T + 2 alpha X < 0
    cone:   [[sin t (M + M^T), cos t (M - M^T)], [cos t (M^T - M), sin t (M + M^T)]] < 0,  cos t = zeta
    disc:   [[-r X, M], [M^T, -r X]] < 0

imposed at every vertex of the uncertain set: payload (link) mass range x joint-angle range.
The design model is linear in ``cos q_r0`` (``B = e_dqr + cos q_r0 (B(0) - e_dqr)``) but not
in the mass (``M_ff^-1``), so the polytope of vertex models is an approximation: the result is
verified afterwards by the eigenvalues on a dense grid of the set; if a grid point fails, the
worst one is added as a vertex and the LMIs are solved again (``options.lmi_refinements``).

Objective: ``X >= I`` fixes the scale of the homogeneous LMIs and ``min t`` with
``[[t, Y], [Y^T, X]] >= 0`` bounds ``|K|^2 <= t`` in the energy coordinates: the smallest
gain that meets the region.

Numerics: energy coordinates (:mod:`~fsms_design.design.analysis`), time divided by
``omega_1`` and the input scaled to a unit column, so the SDP data are O(1).  The problem is
built once per (rig, vertex set) with the region as cvxpy parameters (DPP), so a sweep of
targets only re-solves it.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cvxpy as cp
import numpy as np

from ..config import Rig
from ..errors import DesignError, InputError
from ..linearize import linearize
from ..model import FsmsModel
from .analysis import Array, DesignModel, scaling
from .options import DesignOptions

#: Strictness of the LMIs in the scaled units.
LMI_EPS = 1e-7
#: Longest SDP solve [s]: the solve is one call into the solver, which no signal interrupts, so
#: it is bounded by the solver's own limit (measured with Clarabel: 5 s for 6 modes, over 5 min
#: for 12; 8 modes fail after 20 s).
LMI_TIME_LIMIT_S = 30.0
#: Each solver's name for its time limit.
SOLVER_TIME_LIMIT = {"CLARABEL": "time_limit", "SCS": "time_limit_secs"}


@lru_cache(maxsize=256)
def vertex_matrices(rig: Rig, n: int, mass: float) -> tuple[Array, Array]:
    """Design-model ``A`` and ``B`` at ``q_r0 = 0`` for link mass ``mass`` [kg] (read-only)."""
    model = FsmsModel(rig.with_values(link={"mass": float(mass)}), n)
    lin = linearize(model, 0.0, "design")
    return lin.A, lin.B


def design_matrices(rig: Rig, n: int, mass: float, cos_q: float) -> tuple[Array, Array]:
    """``A``, ``B`` of the design model at link mass ``mass`` and ``cos q_r0 = cos_q``."""
    a, b0 = vertex_matrices(rig, n, float(mass))
    e = np.zeros((2 * n + 2, 1))
    e[n + 1, 0] = 1.0
    return a, e + cos_q * (b0 - e)


def cos_range(lo: float, hi: float, min_cos: float) -> tuple[float, float]:
    """Extremes of ``cos q`` over ``[lo, hi]``; refuses ranges that reach ``|cos q| < min_cos``."""
    k = np.arange(np.ceil(lo / np.pi), np.floor(hi / np.pi) + 1)
    values = np.r_[np.cos(lo), np.cos(hi), np.cos(k * np.pi)]
    zeros = np.arange(np.ceil(lo / np.pi - 0.5), np.floor(hi / np.pi - 0.5) + 1)
    min_abs = 0.0 if zeros.size else float(np.min(np.abs(values)))
    if min_abs < min_cos:
        raise InputError(
            f"options.angle_range = [{lo:g}, {hi:g}] rad: |cos q_r| drops to {min_abs:.3g} < {min_cos:g}; "
            "expected a range that stays clear of +-90 deg (M_rf vanishes there)"
        )
    return float(np.min(values)), float(np.max(values))


@dataclass(frozen=True)
class UncertainSet:
    """Payload-mass and joint-angle ranges of a robust design."""

    mass: tuple[float, float]
    angle: tuple[float, float]
    cos: tuple[float, float]

    def vertices(self) -> tuple[tuple[float, float], ...]:
        out = {(m, c) for m in self.mass for c in self.cos}
        return tuple(sorted(out))


def uncertain_set(dm: DesignModel, options: DesignOptions) -> UncertainSet:
    """The ranges of ``options`` (defaults: mass ``-+ mass_tolerance``, angle ``-+ angle_tolerance``)."""
    m0 = dm.model.rig.link.mass
    mass = options.mass_range or (m0 * (1.0 - options.mass_tolerance), m0 * (1.0 + options.mass_tolerance))
    if mass[0] <= 0.0:
        raise InputError(f"options.mass_range = {list(mass)}: expected positive link masses [kg]")
    angle = options.angle_range or (dm.q_r0 - options.angle_tolerance, dm.q_r0 + options.angle_tolerance)
    cos = cos_range(float(angle[0]), float(angle[1]), options.min_cos_angle)
    if cos[0] < 0.0 < cos[1]:
        raise InputError(f"options.angle_range = {list(angle)}: cos q_r changes sign inside the range")
    return UncertainSet(mass=(float(mass[0]), float(mass[1])), angle=(float(angle[0]), float(angle[1])), cos=cos)


class _Problem:
    """The parametrised SDP for one rig and vertex set (built once, re-solved per target)."""

    def __init__(self, rig: Rig, n: int, joint_bandwidth: float, vertices: tuple[tuple[float, float], ...],
                 disc: bool) -> None:
        nominal = FsmsModel(rig, n)
        omega, phi = nominal.locked_modes
        T = scaling(nominal, omega, phi, joint_bandwidth)
        self.Tinv = np.linalg.inv(T)
        self.omega_ref = float(omega[0])
        N = 2 * n + 2
        mats = []
        for m, c in vertices:
            a, b = design_matrices(rig, n, m, c)
            mats.append((self.Tinv @ a @ T / self.omega_ref, self.Tinv @ b / self.omega_ref))
        self.u_scale = 1.0 / max(np.linalg.norm(b) for _, b in mats)
        self.max_open_loop = max(float(np.max(np.abs(np.linalg.eigvals(a)))) for a, _ in mats) * self.omega_ref
        X = cp.Variable((N, N), symmetric=True)
        Y = cp.Variable((1, N))
        t = cp.Variable((1, 1))
        self.sin = cp.Parameter(nonneg=True)
        self.cos = cp.Parameter(nonneg=True)
        self.alpha = cp.Parameter(nonneg=True)
        self.radius = cp.Parameter(pos=True)
        eye, eye2 = np.eye(N), np.eye(2 * N)
        cons = [X >> eye, cp.bmat([[t, Y], [Y.T, X]]) >> 0]
        for a, b in mats:
            M = a @ X - (b * self.u_scale) @ Y
            H = M + M.T
            S = M - M.T
            cons += [
                H + 2.0 * self.alpha * X << -LMI_EPS * eye,
                cp.bmat([[self.sin * H, self.cos * S], [-self.cos * S, self.sin * H]]) << -LMI_EPS * eye2,
            ]
            if disc:
                cons.append(cp.bmat([[-self.radius * X, M], [M.T, -self.radius * X]]) << -LMI_EPS * eye2)
        self.X, self.Y = X, Y
        self.n_modes = n
        self.problem = cp.Problem(cp.Minimize(t[0, 0]), cons)

    def solve(self, zeta: float, alpha: float, radius: float, solver: str) -> tuple[Array, str, float]:
        """Gain ``K`` in the energy coordinates for the region, the solver status and solve time."""
        self.sin.value = float(np.sqrt(1.0 - zeta * zeta))
        self.cos.value = float(zeta)
        self.alpha.value = alpha / self.omega_ref
        self.radius.value = radius / self.omega_ref
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate": status says it
                # warm_start=False: cvxpy would otherwise reuse the previous Clarabel workspace, making
                # the result depend on what was solved before (same inputs must give the same gains).
                self.problem.solve(solver=solver, warm_start=False, **{SOLVER_TIME_LIMIT[solver]: LMI_TIME_LIMIT_S})
        except cp.error.SolverError as exc:
            raise DesignError(f"lmi: the SDP solver {solver} failed ({exc})") from None
        elapsed = time.perf_counter() - t0
        status = self.problem.status
        if status == cp.USER_LIMIT:
            raise DesignError(f"lmi: the SDP solver {solver} stopped at its time limit of {LMI_TIME_LIMIT_S:g} s "
                              f"({self.n_modes} mode(s): fewer modes, or another method)")
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
            return np.zeros(0), status, elapsed
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.X.value is None:
            raise DesignError(f"lmi: the SDP solver {solver} returned status {status!r}")
        K_s = np.linalg.solve(self.X.value, self.Y.value.ravel()) * self.u_scale  # Y X^-1, X symmetric
        return K_s, status, elapsed


@lru_cache(maxsize=32)
def _problem(rig: Rig, n: int, joint_bandwidth: float, vertices: tuple[tuple[float, float], ...],
             disc: bool) -> _Problem:
    return _Problem(rig, n, joint_bandwidth, vertices, disc)


@dataclass(frozen=True)
class GridCheck:
    """The a-posteriori eigenvalue check on the uncertain grid and its worst point."""

    points: int
    min_damping: float
    max_real: float
    max_modulus: float
    cone_decay_ok: bool
    radius_ok: bool
    worst_mass: float
    worst_angle: float
    worst_cos: float

    @property
    def ok(self) -> bool:
        return self.cone_decay_ok and self.radius_ok


def grid_check(dm: DesignModel, K: Array, uset: UncertainSet, points: int, zeta: float, alpha: float,
               radius: float) -> GridCheck:
    """Eigenvalues of ``A(m, q) - B(m, q) K`` on a ``points x points`` grid of the uncertain set.

    The grid includes the range ends (the vertices).  The worst point is the one that violates
    the damping cone or the decay rate most (in damping-ratio units and ``alpha / omega_1``).
    """
    rig, n = dm.model.rig, dm.n
    masses = np.linspace(*uset.mass, points)
    angles = np.linspace(*uset.angle, points)
    cosines = np.cos(angles)
    e = np.zeros(2 * n + 2)
    e[n + 1] = 1.0
    viol, worst = -np.inf, (np.nan, np.nan, np.nan)
    zmin, rmax, mmax = np.inf, -np.inf, 0.0
    for m in masses:
        a, b0 = vertex_matrices(rig, n, float(m))
        stack = (a - np.outer(e, K))[None] - cosines[:, None, None] * np.outer(b0[:, 0] - e, K)[None]
        eigs = np.linalg.eigvals(stack)
        mod = np.abs(eigs)
        z = np.min(-eigs.real / mod, axis=1)
        re = np.max(eigs.real, axis=1)
        v = np.maximum(zeta - z, (re + alpha) / dm.omega_ref)
        i = int(np.argmax(v))
        zmin, rmax, mmax = min(zmin, float(z.min())), max(rmax, float(re.max())), max(mmax, float(mod.max()))
        if v[i] > viol:
            viol, worst = float(v[i]), (float(m), float(angles[i]), float(cosines[i]))
    return GridCheck(points=points * points, min_damping=zmin, max_real=rmax, max_modulus=mmax,
                     cone_decay_ok=viol <= 0.0, radius_ok=mmax <= radius,
                     worst_mass=worst[0], worst_angle=worst[1], worst_cos=worst[2])


def region(dm: DesignModel, zeta: float, options: DesignOptions, max_open_loop: float) -> tuple[float, float]:
    """Decay rate [1/s] and radius [rad/s] of the region (options or their defaults)."""
    alpha = options.decay_rate
    if alpha is None:
        alpha = 0.5 * min(zeta * dm.omega[0], dm.joint_damping * dm.joint_bandwidth)
    radius = options.max_radius if options.max_radius is not None else options.radius_factor * max_open_loop
    return float(alpha), float(radius)


def design(dm: DesignModel, zeta: float, options: DesignOptions) -> tuple[Array, Array, Array, dict[str, Any]]:
    """Robust gains: every pole of every rig in the uncertain set in the region (checked on a grid).

    The disc LMI is added only when the grid shows a pole outside the radius: with the
    minimum-gain objective it is inactive for most designs, and it doubles the solve time.
    """
    uset = uncertain_set(dm, options)
    vertices = list(uset.vertices())
    rig, n = dm.model.rig, dm.n
    disc = False
    prob = _problem(rig, n, dm.joint_bandwidth, tuple(vertices), disc)
    alpha, radius = region(dm, zeta, options, prob.max_open_loop)
    if alpha >= radius:
        raise InputError(f"options.decay_rate = {alpha:g} 1/s: expected below the radius {radius:g} rad/s")
    zeta_d = min(zeta + options.lmi_margin, 0.999)
    grow = 1.0 + options.lmi_margin
    history: list[dict[str, Any]] = []
    refinements = 0
    while True:
        K_s, status, elapsed = prob.solve(zeta_d, alpha * grow, radius / grow, options.lmi_solver)
        if K_s.size == 0:
            raise DesignError(
                f"lmi: infeasible specification (solver status {status}): no common Lyapunov gain puts every "
                f"pole of the uncertain set (link mass {uset.mass[0]:.4g}..{uset.mass[1]:.4g} kg, angle "
                f"{uset.angle[0]:.3g}..{uset.angle[1]:.3g} rad) in zeta >= {zeta:g}, decay >= {alpha:.4g} 1/s"
                + (f", |lambda| <= {radius:.4g} rad/s" if disc else "")
            )
        K = K_s @ prob.Tinv
        check = grid_check(dm, K, uset, options.grid_points, zeta, alpha, radius)
        history.append({"vertices": len(vertices), "disc": disc, "status": status, "solve_time_s": elapsed,
                        "grid_min_damping": check.min_damping, "grid_max_modulus": check.max_modulus})
        if check.ok:
            break
        if not check.radius_ok and not disc:
            disc = True
        elif refinements < options.lmi_refinements and not check.cone_decay_ok:
            refinements += 1
            vertices.append((check.worst_mass, check.worst_cos))
        else:
            what = (f"damping {check.min_damping:.4g} < {zeta:g} or decay below {alpha:.4g} 1/s at link mass "
                    f"{check.worst_mass:.4g} kg, angle {check.worst_angle:.3g} rad" if not check.cone_decay_ok
                    else f"pole modulus {check.max_modulus:.4g} > {radius:.4g} rad/s")
            raise DesignError(
                f"lmi: the LMI gain fails the grid check of the uncertain set ({what}) after "
                f"{refinements} refinement(s)"
            )
        prob = _problem(rig, n, dm.joint_bandwidth, tuple(vertices), disc)
    g_p, g_d = dm.gains_from_k(K)
    region_info = {"zeta_min": zeta, "zeta_imposed": zeta_d, "decay_rate": alpha, "max_radius": radius,
                   "disc_lmi": disc}
    return K, g_p, g_d, _info(options, status, elapsed, region_info, uset, vertices, check, history, prob)


def _info(options: DesignOptions, status: str, elapsed: float, region_info: dict[str, Any], uset: Any,
          vertices: list[Any], check: Any, history: list[dict[str, Any]], prob: Any) -> dict[str, Any]:
    """The design's ``info``: solver, region, uncertain set, vertices, the grid check and the iterations."""
    return {
        "solver": options.lmi_solver,
        "status": status,
        "solve_time_s": elapsed,
        "region": region_info,
        "uncertain_set": {"link_mass_kg": list(uset.mass), "angle_rad": list(uset.angle),
                          "cos_angle": list(uset.cos)},
        "vertices": [list(v) for v in vertices],
        "grid": {"points": check.points, "min_damping": check.min_damping, "max_real": check.max_real,
                 "max_modulus": check.max_modulus, "worst_mass_kg": check.worst_mass,
                 "worst_angle_rad": check.worst_angle, "worst_cos": check.worst_cos, "ok": check.ok},
        "iterations": history,
        "gain_bound_scaled": float(prob.problem.value),
        "warnings": ([f"solver status {status}: accepted because the grid check passed"]
                     if status != cp.OPTIMAL else []),
    }
