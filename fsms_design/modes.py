"""Assumed-mode shape functions (Eq. 2), beam matrices (Eqs. 17 and 20) and the exact cantilever.

The shape functions of Junkins et al. (Eq. 2),

    phi_i(x) = 1 - cos(i pi x / L) + 1/2 (-1)^(i+1) (i pi x / L)^2,

satisfy the geometric boundary conditions of a clamped root (phi(0) = phi'(0) = 0) and
have zero curvature at the tip.  The beam mass matrix is Eq. 17 *corrected* (the
paper's integrand ``rho phi_i(L) phi_j(L)`` is a typo for ``rho phi_i(x) phi_j(x)``,
docs/model.rst item 1) and both integrals are evaluated by Gauss–Legendre quadrature.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from .config import Beam, check_modes

Array = NDArray[np.float64]


def quadrature_points(n: int) -> int:
    """Gauss–Legendre points that integrate the Eq. 17/20 integrands of ``n`` modes to round-off.

    The integrands are products of ``cos(i pi x/L)`` (i <= n) and polynomials of
    degree <= 4, i.e. at most ~n half-periods per factor; 16 points per mode plus a
    floor of 48 leaves the quadrature error below 1e-15 relative (checked in the tests
    against the closed form of ``K_ff``).
    """
    return max(48, 16 * n)


@lru_cache(maxsize=16)
def _legendre_rule(points: int) -> tuple[Array, Array]:
    """Gauss–Legendre nodes and weights on ``[-1, 1]`` (cached: every model of a rig family reuses them)."""
    return np.polynomial.legendre.leggauss(points)


@dataclass(frozen=True)
class AssumedModes:
    """The first ``n`` shape functions of Eq. 2 on a beam of length ``length``.

    Parameters
    ----------
    n
        Number of modes (1..12).
    length
        Beam length ``L_f`` [m].
    """

    n: int
    length: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "n", check_modes(self.n))
        if not (np.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length = {self.length!r}: expected a finite number > 0 [m]")

    @cached_property
    def _k(self) -> Array:
        """Wavenumbers ``i pi / L`` [1/m]."""
        return np.arange(1, self.n + 1) * np.pi / self.length

    @cached_property
    def _sign(self) -> Array:
        """``(-1)^(i+1)``."""
        return np.where(np.arange(1, self.n + 1) % 2 == 1, 1.0, -1.0)

    def _x(self, x: ArrayLike) -> Array:
        return np.asarray(x, dtype=float)[..., None]

    def phi(self, x: ArrayLike) -> Array:
        """Shape functions ``phi_i(x)`` (Eq. 2); shape ``x.shape + (n,)`` [1]."""
        kx = self._k * self._x(x)
        return 1.0 - np.cos(kx) + 0.5 * self._sign * kx**2

    def dphi(self, x: ArrayLike) -> Array:
        """Slopes ``phi_i'(x)`` [1/m]."""
        xx = self._x(x)
        return self._k * np.sin(self._k * xx) + self._sign * self._k**2 * xx

    def ddphi(self, x: ArrayLike) -> Array:
        """Curvatures ``phi_i''(x)`` [1/m^2]."""
        return self._k**2 * (np.cos(self._k * self._x(x)) + self._sign)

    def dddphi(self, x: ArrayLike) -> Array:
        """Third derivatives ``phi_i'''(x)`` [1/m^3] (shear force shape)."""
        return -self._k**3 * np.sin(self._k * self._x(x))

    @cached_property
    def tip(self) -> Array:
        """``phi_i(L)``, the tip values [1]: ``1 - (-1)^i + (-1)^(i+1) (i pi)^2 / 2``."""
        return self.phi(self.length)

    @cached_property
    def _gauss(self) -> tuple[Array, Array]:
        xg, wg = _legendre_rule(quadrature_points(self.n))
        return 0.5 * self.length * (xg + 1.0), 0.5 * self.length * wg

    def integrate_outer(self, which: str = "phi") -> Array:
        """``∫_0^L f_i(x) f_j(x) dx`` for ``f = phi`` or ``ddphi``, by Gauss–Legendre quadrature."""
        x, w = self._gauss
        f = self.phi(x) if which == "phi" else self.ddphi(x)
        m = (f * w[:, None]).T @ f
        return 0.5 * (m + m.T)

    def beam_mass(self, mass_per_length: float) -> Array:
        """Distributed-mass part of ``M_ff``: ``∫ rho phi_i phi_j dx`` (Eq. 17 corrected) [kg]."""
        return mass_per_length * self.integrate_outer("phi")

    def stiffness(self, EI: float) -> Array:
        """``K_ff = ∫ EI phi_i'' phi_j'' dx`` (Eq. 20) [N/m]."""
        return EI * self.integrate_outer("ddphi")

    def deflection(self, x: ArrayLike, q_f: ArrayLike) -> Array:
        """Beam deflection ``w(x) = phi(x) q_f`` (Eq. 1) [m].

        ``q_f`` has shape ``(..., n)``; the result has shape ``q_f.shape[:-1] + x.shape``.
        """
        return np.tensordot(np.asarray(q_f, dtype=float), self.phi(x), axes=([-1], [-1]))

    def curvature(self, x: ArrayLike, q_f: ArrayLike) -> Array:
        """Beam curvature ``w''(x) = phi''(x) q_f`` [1/m], shaped as :meth:`deflection`."""
        return np.tensordot(np.asarray(q_f, dtype=float), self.ddphi(x), axes=([-1], [-1]))


def stiffness_closed_form(n: int, length: float, EI: float) -> Array:
    """Exact ``K_ff`` of Eq. 20 for the Eq. 2 functions (a reference for the quadrature).

    With ``phi_i'' = k_i^2 (cos k_i x + s_i)``, ``k_i = i pi / L``, ``s_i = (-1)^(i+1)``:
    ``∫ cos cos = L/2 δ_ij``, ``∫ cos = 0``, so ``K_ij = EI k_i^2 k_j^2 (L/2 δ_ij + s_i s_j L)``.
    """
    i = np.arange(1, n + 1)
    k2 = (i * np.pi / length) ** 2
    s = np.where(i % 2 == 1, 1.0, -1.0)
    return EI * np.outer(k2, k2) * (0.5 * length * np.eye(n) + length * np.outer(s, s))


# --------------------------------------------------------------------------- exact reference
def _cantilever_tip_mass_equation(lam: float, mu: float) -> float:
    """Frequency equation divided by cosh λ (so it stays O(1) for large λ).

    ``1 + cos λ cosh λ + μ λ (cos λ sinh λ − sin λ cosh λ) = 0`` (docs/model.rst item 6).
    """
    return 1.0 / np.cosh(lam) + np.cos(lam) + mu * lam * (np.cos(lam) * np.tanh(lam) - np.sin(lam))


def cantilever_tip_mass_eigenvalues(count: int, mu: float) -> Array:
    """First ``count`` roots λ of the clamped beam with a tip point mass ratio ``μ = M_tip/(ρL)``.

    Each root lies in ``((k-1)π, kπ]``-ish brackets: the equation changes sign between
    consecutive roots of the bare cantilever (μ = 0) and of the pinned-like limit
    (μ → ∞, ``tan λ = tanh λ``); we bracket on a fine grid and refine with Brent's method.
    """
    if mu < 0 or not np.isfinite(mu):
        raise ValueError(f"mu = {mu!r}: expected a finite number >= 0")
    roots: list[float] = []
    grid = np.linspace(1e-6, (count + 1) * np.pi + 1.0, 400 * (count + 2))
    vals = _cantilever_tip_mass_equation(grid, mu)  # vectorised: the grid is scanned once
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:], strict=True):
        if fa == 0.0:
            roots.append(a)
        elif fa * fb < 0:
            root = brentq(_cantilever_tip_mass_equation, a, b, args=(mu,), xtol=1e-14, rtol=4 * np.finfo(float).eps)
            roots.append(root)
        if len(roots) == count:
            break
    if len(roots) < count:  # pragma: no cover - the grid always spans `count` roots
        raise RuntimeError(f"found only {len(roots)} of {count} roots for mu={mu}")
    return np.asarray(roots)


def cantilever_tip_mass_frequencies(beam: Beam, tip_mass: float, count: int) -> Array:
    """Exact natural frequencies [rad/s] of a cantilever carrying a tip point mass.

    ``ω_k = λ_k^2 sqrt(EI / (ρ L^4))`` with ``λ_k`` from
    :func:`cantilever_tip_mass_eigenvalues` at ``μ = tip_mass / (ρ L)``.
    """
    mu = tip_mass / (beam.mass_per_length * beam.length)
    lam = cantilever_tip_mass_eigenvalues(count, mu)
    return lam**2 * np.sqrt(beam.EI / (beam.mass_per_length * beam.length**4))


def cantilever_tip_mass_shape(lam: float, mu: float, xi: ArrayLike) -> Array:
    """Exact mode shape at ``ξ = x/L`` for eigenvalue ``λ`` (unnormalised).

    ``W(ξ) = cosh λξ − cos λξ − σ (sinh λξ − sin λξ)`` with σ from the zero-moment tip
    condition ``W''(1) = 0``: ``σ = (cosh λ + cos λ)/(sinh λ + sin λ)``.
    """
    xi = np.asarray(xi, dtype=float)
    sigma = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))
    return np.cosh(lam * xi) - np.cos(lam * xi) - sigma * (np.sinh(lam * xi) - np.sin(lam * xi))
