"""Assumed-mode functions (Eq. 2), the beam integrals (Eqs. 17 corrected, 20) and the exact cantilever."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad

from fsms_design.config import MAX_MODES
from fsms_design.errors import ConfigError
from fsms_design.modes import (
    AssumedModes,
    cantilever_tip_mass_eigenvalues,
    cantilever_tip_mass_frequencies,
    cantilever_tip_mass_shape,
    quadrature_points,
    stiffness_closed_form,
)
from tests.conftest import fe_cantilever_frequencies, make_rig

EPS = np.finfo(float).eps
lengths = st.floats(min_value=0.05, max_value=20.0, allow_nan=False, allow_infinity=False)
mode_counts = st.integers(min_value=1, max_value=MAX_MODES)


# --------------------------------------------------------------------------- boundary conditions
@given(n=mode_counts, length=lengths)
def test_geometric_and_natural_boundary_conditions(n: int, length: float) -> None:
    """phi(0) = phi'(0) = 0 (clamped root), phi''(L) = 0 (no tip moment), phi'''(L) = 0."""
    m = AssumedModes(n, length)
    k = np.arange(1, n + 1) * np.pi / length
    # Each term is O(1), O(k), O(k^2), O(k^3); cos(i pi) and sin(i pi) carry ~i*eps of
    # round-off, so a few hundred eps of each derivative's scale is "exactly zero".
    tol = 500 * EPS
    assert np.all(np.abs(m.phi(0.0)) <= tol)
    assert np.all(np.abs(m.dphi(0.0)) <= tol * k)
    assert np.all(np.abs(m.ddphi(length)) <= tol * k**2 * n)
    assert np.all(np.abs(m.dddphi(length)) <= tol * k**3 * n)
    # and the curvature at the root is not zero (the functions do bend: 2 k^2 or 0 per parity)
    expected_root = k**2 * (1.0 + np.where(np.arange(1, n + 1) % 2 == 1, 1.0, -1.0))
    np.testing.assert_allclose(m.ddphi(0.0), expected_root, rtol=1e-14, atol=tol * k.max() ** 2)


def test_tip_values_closed_form() -> None:
    """phi_i(L) = 1 - (-1)^i + (-1)^(i+1) (i pi)^2 / 2, independent of L."""
    i = np.arange(1, MAX_MODES + 1)
    expected = 1.0 - (-1.0) ** i + (-1.0) ** (i + 1) * (i * np.pi) ** 2 / 2
    for length in (0.3, 0.81, 7.0):
        # rtol: the tip values are O(700) sums of O(1) terms: a few eps relative.
        np.testing.assert_allclose(AssumedModes(MAX_MODES, length).tip, expected, rtol=1e-13)


# --------------------------------------------------------------------------- derivatives
def _five_point(f, x: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central difference of f at x."""
    return (-f(x + 2 * h) + 8 * f(x + h) - 8 * f(x - h) + f(x - 2 * h)) / (12 * h)


@pytest.mark.parametrize("length", [0.81, 2.5])
def test_derivatives_match_finite_differences(length: float) -> None:
    """dphi, ddphi and dddphi are the derivatives of phi, dphi, ddphi."""
    m = AssumedModes(MAX_MODES, length)
    x = np.linspace(0.03, 0.97, 23) * length
    h = 1e-4 * length
    k_max = MAX_MODES * np.pi / length
    # Truncation error of the 5-point rule ~ (k h)^4 / 30 = (12 pi 1e-4)^4/30 ~ 1e-9 of the
    # derivative's scale; rounding ~ eps * |f| / h ~ 1e-11 of it.  1e-7 leaves a wide margin.
    for f, df, scale in ((m.phi, m.dphi, k_max * m.tip.max()), (m.dphi, m.ddphi, 2 * k_max**2),
                         (m.ddphi, m.dddphi, 2 * k_max**3)):
        err = np.abs(_five_point(f, x, h) - df(x))
        assert err.max() <= 1e-7 * scale


# --------------------------------------------------------------------------- integrals
@pytest.mark.parametrize("n", [1, 2, 5, 12])
@pytest.mark.parametrize("length", [0.81, 1.7])
def test_stiffness_equals_closed_form(n: int, length: float) -> None:
    """K_ff by quadrature equals Eq. 20 integrated in closed form, to round-off."""
    EI = 21.13
    k = AssumedModes(n, length).stiffness(EI)
    ref = stiffness_closed_form(n, length, EI)
    # round-off of a sum of quadrature_points(n) products: ~100 eps of the largest entry
    np.testing.assert_allclose(k, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    assert np.array_equal(k, k.T)
    assert np.linalg.eigvalsh(k).min() > 0


@pytest.mark.parametrize("n", [1, 6, 12])
def test_quadrature_is_converged(n: int) -> None:
    """Doubling the Gauss–Legendre points changes neither integral beyond round-off."""
    length, rho, EI = 0.93, 0.41, 17.0
    m = AssumedModes(n, length)
    xg, wg = np.polynomial.legendre.leggauss(2 * quadrature_points(n))
    x, w = 0.5 * length * (xg + 1), 0.5 * length * wg
    mass2 = rho * (m.phi(x) * w[:, None]).T @ m.phi(x)
    stiff2 = EI * (m.ddphi(x) * w[:, None]).T @ m.ddphi(x)
    # round-off level: 1e-13 of the largest entry (the integrals are sums of ~200 terms)
    np.testing.assert_allclose(m.beam_mass(rho), mass2, rtol=0, atol=1e-13 * np.abs(mass2).max())
    np.testing.assert_allclose(m.stiffness(EI), stiff2, rtol=0, atol=1e-13 * np.abs(stiff2).max())


def test_beam_mass_matches_adaptive_quadrature() -> None:
    """∫ rho phi_i phi_j dx (Eq. 17 corrected, not the paper's phi(L)) against scipy's quad."""
    n, length, rho = 5, 0.81, 0.32
    m = AssumedModes(n, length)
    mass = m.beam_mass(rho)
    for i in range(n):
        for j in range(i, n):
            val, _err = quad(lambda x, i=i, j=j: rho * m.phi(x)[i] * m.phi(x)[j], 0.0, length,
                            epsabs=0.0, epsrel=1e-13, limit=200)
            # quad's own error estimate is ~1e-13 relative; allow 1e-11
            assert mass[i, j] == pytest.approx(val, rel=1e-11)
    # The paper's literal Eq. 17 integrand rho*phi(L)phi(L) would give rho*L*tip tip^T: not this.
    literal = rho * length * np.outer(m.tip, m.tip)
    assert np.abs(mass - literal).max() > 0.1 * np.abs(literal).max()
    assert np.linalg.eigvalsh(mass).min() > 0


# --------------------------------------------------------------------------- field helpers
def test_deflection_and_curvature_agree_with_phi(rng: np.random.Generator) -> None:
    """w(x) = phi(x) q_f and w''(x) = phi''(x) q_f, for single and stacked q_f and any x shape."""
    n, length = 4, 1.1
    m = AssumedModes(n, length)
    q1 = rng.normal(size=n)
    qs = rng.normal(size=(3, 2, n))
    x = np.linspace(0, length, 7)
    np.testing.assert_allclose(m.deflection(x, q1), m.phi(x) @ q1, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(m.curvature(x, q1), m.ddphi(x) @ q1, rtol=1e-14, atol=1e-12)
    assert m.deflection(x, qs).shape == (3, 2, 7)
    np.testing.assert_allclose(m.deflection(x, qs)[1, 0], m.phi(x) @ qs[1, 0], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(m.curvature(x, qs)[2, 1], m.ddphi(x) @ qs[2, 1], rtol=1e-14, atol=1e-12)
    assert m.deflection(length, q1) == pytest.approx(m.tip @ q1, rel=1e-14)
    assert m.deflection(0.0, q1) == pytest.approx(0.0, abs=1e-15)
    assert m.curvature(length, q1) == pytest.approx(0.0, abs=1e-10)
    # curvature is the second derivative of the deflection (central difference, h = 1e-4 L:
    # truncation (k h)^2/12 ~ 1e-7 relative, rounding eps*w/h^2 ~ 1e-8)
    h = 1e-4 * length
    xi = np.array([0.2, 0.5, 0.9]) * length
    fd = (m.deflection(xi + h, q1) - 2 * m.deflection(xi, q1) + m.deflection(xi - h, q1)) / h**2
    np.testing.assert_allclose(fd, m.curvature(xi, q1), rtol=1e-5, atol=1e-5 * np.abs(m.curvature(xi, q1)).max())


@pytest.mark.parametrize("n", [0, 13, 2.5])
def test_mode_count_validated(n: object) -> None:
    with pytest.raises(ConfigError, match="modes"):
        AssumedModes(n, 1.0)  # type: ignore[arg-type]


@pytest.mark.parametrize("length", [0.0, -1.0, float("nan"), float("inf")])
def test_length_validated(length: float) -> None:
    with pytest.raises(ValueError, match="length"):
        AssumedModes(2, length)


# --------------------------------------------------------------------------- exact reference
def test_bare_cantilever_eigenvalues() -> None:
    """μ = 0: the classic clamped-free roots 1.875104069, 4.694091133, 7.854757438, 10.99554073."""
    lam = cantilever_tip_mass_eigenvalues(4, 0.0)
    classic = [1.875104069, 4.694091133, 7.854757438, 10.99554073]
    np.testing.assert_allclose(lam, classic, rtol=1e-9)  # the classic values are quoted to 10 digits


def test_heavy_tip_mass_limit() -> None:
    """μ → ∞: λ1^4 → 3/(μ + 33/140) (spring-mass with the Rayleigh beam mass) and the next roots
    tend to those of a clamped-pinned beam, tan λ = tanh λ (3.926602312, 7.068582745)."""
    mu = 1.0e5
    lam = cantilever_tip_mass_eigenvalues(3, mu)
    # The Rayleigh estimate is exact to O(1/μ^2) relative in λ^4: ~1e-10 here.
    assert lam[0] ** 4 == pytest.approx(3.0 / (mu + 33.0 / 140.0), rel=1e-8)
    # the pinned-limit roots are approached as O(1/μ): ~1e-5 at μ = 1e5
    np.testing.assert_allclose(lam[1:], [3.926602312, 7.068582745], rtol=1e-4)


@pytest.mark.parametrize("mu", [0.0, 0.2, 1.736, 8.0, 300.0])
def test_eigenvalues_solve_the_frequency_equation(mu: float) -> None:
    """Each root satisfies 1 + cos λ cosh λ + μ λ (cos λ sinh λ − sin λ cosh λ) = 0 and they ascend."""
    lam = cantilever_tip_mass_eigenvalues(6, mu)
    res = 1 + np.cos(lam) * np.cosh(lam) + mu * lam * (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam))
    # the equation's terms are O((1 + μλ) cosh λ): residual relative to that must be round-off
    assert np.all(np.abs(res) <= 1e-12 * (1 + mu * lam) * np.cosh(lam))
    assert np.all(np.diff(lam) > 2.0)  # roots are ~π apart: none skipped, none repeated
    # one root per interval ((k-1)π, kπ + π/2): interlacing with the μ = 0 and μ = ∞ roots
    assert np.all(lam < np.arange(1, 7) * np.pi)


@pytest.mark.parametrize("mu", [0.0, 0.5, 1.736, 20.0])
def test_exact_frequencies_agree_with_finite_elements(mu: float) -> None:
    """The frequency equation against an independent Hermite finite-element beam with the tip mass."""
    beam = make_rig("unitau").beam
    m_tip = mu * beam.mass_per_length * beam.length
    exact = cantilever_tip_mass_frequencies(beam, m_tip, 3)
    fe = fe_cantilever_frequencies(beam.length, beam.EI, beam.mass_per_length, m_tip, 3, elements=30)
    # 30 Hermite cubics: frequency error O(h^4), measured < 3e-6 for mode 3; FE bounds from above.
    np.testing.assert_allclose(fe, exact, rtol=1e-5)
    assert np.all(fe >= exact * (1 - 1e-9))


def test_frequencies_scale_and_decrease_with_tip_mass() -> None:
    """ω = λ^2 sqrt(EI/(ρL^4)); more tip mass lowers every frequency."""
    beam = make_rig("stiff").beam
    base = np.sqrt(beam.EI / (beam.mass_per_length * beam.length**4))
    w0 = cantilever_tip_mass_frequencies(beam, 0.0, 3)
    np.testing.assert_allclose(w0, base * np.array([1.875104069, 4.694091133, 7.854757438]) ** 2, rtol=1e-9)
    w1 = cantilever_tip_mass_frequencies(beam, 0.2, 3)
    w2 = cantilever_tip_mass_frequencies(beam, 2.0, 3)
    assert np.all(w2 < w1) and np.all(w1 < w0)


@pytest.mark.parametrize("mu", [0.0, 1.3, 40.0])
def test_exact_shape_satisfies_boundary_conditions(mu: float) -> None:
    """W(0) = W'(0) = 0, W''(1) = 0 and the tip shear balances the mass: W'''(1) = −μ λ^4 W(1)."""
    for lam in cantilever_tip_mass_eigenvalues(3, mu):
        sigma = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))
        w = cantilever_tip_mass_shape(lam, mu, np.array([0.0, 1.0]))
        d1_0 = lam * (np.sinh(0) + np.sin(0) - sigma * (np.cosh(0) - np.cos(0)))
        d2_1 = lam**2 * (np.cosh(lam) + np.cos(lam) - sigma * (np.sinh(lam) + np.sin(lam)))
        d3_1 = lam**3 * (np.sinh(lam) - np.sin(lam) - sigma * (np.cosh(lam) + np.cos(lam)))
        scale = lam**3 * np.cosh(lam)  # size of the terms that cancel
        assert abs(w[0]) <= 1e-15
        assert abs(d1_0) <= 1e-15
        assert abs(d2_1) <= 1e-13 * scale
        assert abs(d3_1 + mu * lam**4 * w[1]) <= 1e-11 * scale * (1 + mu)


@pytest.mark.parametrize("mu", [-0.1, float("nan"), float("inf")])
def test_bad_mass_ratio_refused(mu: float) -> None:
    with pytest.raises(ValueError, match="mu"):
        cantilever_tip_mass_eigenvalues(2, mu)
