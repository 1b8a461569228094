"""Shared fixtures: reproducible single-threaded linear algebra and a set of rigs.

The physics checks run on the default preset *and* on rigs that are not in the
repository (built with :meth:`Rig.with_values`), because the model must be right for
any valid configuration, not only for the paper's numbers.
"""

from __future__ import annotations

import os

# Pin BLAS/OpenMP threads before numpy/scipy load their libraries: results are then
# bit-reproducible and the 2-core machine is not oversubscribed by parallel test runs.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ[_var] = "1"

from collections.abc import Callable, Iterator  # noqa: E402
from functools import cache  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.linalg as sla  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from fsms_design.config import Rig, load_rig  # noqa: E402
from fsms_design.model import FsmsModel  # noqa: E402
from fsms_design.modes import AssumedModes, stiffness_closed_form  # noqa: E402

# Hypothesis: few examples (the model evaluations are cheap but the suite must stay fast),
# no deadline (CasADi's first call JIT-builds graphs), derandomised for reproducibility.
settings.register_profile(
    "fsms", max_examples=25, deadline=None, derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
settings.load_profile("fsms")


@pytest.fixture(scope="session", autouse=True)
def _single_thread() -> Iterator[None]:
    """Limit every BLAS/OpenMP pool to one thread for the whole session."""
    with threadpool_limits(limits=1):
        yield


# --------------------------------------------------------------------------- rigs
#: Non-preset rigs: each changes many values at once so that no code path can silently
#: rely on a preset's numbers (hub mass, per-mode damping, steel beam, massless link...).
NON_PRESET: dict[str, dict[str, dict]] = {
    # Longer, thinner beam; heavy link with a hub mass; a distinct damping ratio per mode.
    "heavy": {
        "beam": {"length": 1.2, "thickness": 0.004, "mass_per_length": 0.27,
                 "damping_ratio": [0.004, 0.011, 0.017, 0.023, 0.031, 0.037, 0.041, 0.047,
                                   0.053, 0.061, 0.067, 0.073]},
        "link": {"mass": 1.2, "length": 0.45, "inertia": 0.02, "hub_mass": 0.3,
                 "viscous_friction": 0.05},
    },
    # Short, stiff steel beam; light link on a high-ratio gear; a different sample time.
    "stiff": {
        "beam": {"length": 0.5, "youngs_modulus": 2.1e11, "width": 0.03, "thickness": 0.003,
                 "mass_per_length": 0.7, "density": 7850.0, "damping_ratio": 0.02},
        "link": {"mass": 0.1, "length": 0.15, "inertia": 1.0e-4, "hub_mass": 0.05},
        "motor": {"rotor_inertia": 2.0e-6, "gear_ratio": 50.0},
        "control": {"sample_time": 0.002},
    },
    # Literal-I preset as base with another explicit I; a point-mass link (J_r = 0) and no
    # hub mass: with the joint free at q_r0 = 0 the beam then carries no tip mass at all.
    "point_link": {
        "beam": {"area_moment": 1.5e-9, "damping_ratio": 0.015},
        "link": {"mass": 0.2, "length": 0.6, "inertia": 0.0, "hub_mass": 0.0},
        "motor": {"rotor_inertia": 0.0},
    },
}
_BASES = {"heavy": "unitau", "stiff": "unitau", "point_link": "paper-table1"}
#: Rigs every physics check runs on: the default preset plus the non-preset ones.
RIG_NAMES: tuple[str, ...] = ("unitau", *NON_PRESET)


@cache
def make_rig(name: str) -> Rig:
    """A preset by name, or one of :data:`NON_PRESET`."""
    if name in NON_PRESET:
        return load_rig(_BASES[name]).with_values(**NON_PRESET[name])
    return load_rig(name)


@cache
def undamped_rig(name: str) -> Rig:
    """The rig with no beam damping and no joint friction (a conservative system)."""
    return make_rig(name).with_values(beam={"damping_ratio": 0.0}, link={"viscous_friction": 0.0})


@cache
def frictionless_rig(name: str) -> Rig:
    """The rig without joint friction (beam damping kept): the joint is truly free."""
    return make_rig(name).with_values(link={"viscous_friction": 0.0})


@cache
def make_model(name: str, n: int, variant: str = "as-configured") -> FsmsModel:
    """Cached model of a named rig (``variant``: as-configured, undamped, frictionless)."""
    rig = {"as-configured": make_rig, "undamped": undamped_rig, "frictionless": frictionless_rig}[variant](name)
    return FsmsModel(rig, n)


@pytest.fixture(scope="session", params=RIG_NAMES)
def rig_name(request: pytest.FixtureRequest) -> str:
    """Name of each rig in :data:`RIG_NAMES` in turn."""
    return request.param


@pytest.fixture(scope="session")
def rig(rig_name: str) -> Rig:
    """Each rig of :data:`RIG_NAMES` in turn."""
    return make_rig(rig_name)


@pytest.fixture(scope="session")
def models() -> Callable[..., FsmsModel]:
    """The cached :func:`make_model` factory."""
    return make_model


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator (tests never use global random state)."""
    return np.random.default_rng(20240611)


# --------------------------------------------------------------------------- independent references
def fe_cantilever_frequencies(length: float, EI: float, rho: float, tip_mass: float,
                              count: int, elements: int = 30) -> np.ndarray:
    """Natural frequencies [rad/s] of a clamped beam with a tip point mass by finite elements.

    An independent reference for the exact frequency equation: Hermite-cubic
    Euler–Bernoulli elements with consistent mass, clamped at x = 0, the point mass on
    the tip translation.  Built in ξ = x/L with unit EI, ρ, L (so the matrices are well
    conditioned) and scaled back by ``sqrt(EI / (ρ L^4))``.
    """
    h = 1.0 / elements
    k_e = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                    [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    m_e = np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                    [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]]) * h / 420
    dof = 2 * (elements + 1)
    k = np.zeros((dof, dof))
    m = np.zeros((dof, dof))
    for e in range(elements):
        s = slice(2 * e, 2 * e + 4)
        k[s, s] += k_e
        m[s, s] += m_e
    m[-2, -2] += tip_mass / (rho * length)  # μ in ξ units
    lam4 = sla.eigh(k[2:, 2:], m[2:, 2:], eigvals_only=True)[:count]
    return np.sqrt(lam4) * np.sqrt(EI / (rho * length**4))


# --------------------------------------------------------------------------- closed forms (Eqs. 15–20)
# Written from the rig's raw values, not from the model's helpers, so a slip in the
# derivation or in a helper cannot cancel out.
def joint_inertia(rig: Rig) -> float:
    """J_r = link inertia + gear^2 * rotor inertia (docs/model.rst)."""
    return rig.link.inertia + rig.motor.gear_ratio**2 * rig.motor.rotor_inertia


def closed_form_mass(rig: Rig, n: int, q_r: float) -> np.ndarray:
    """M(q) of Eqs. 15–17 (Eq. 17 with the corrected integrand)."""
    m_r, l_r, m_m = rig.link.mass, rig.link.length, rig.link.hub_mass
    modes = AssumedModes(n, rig.beam.length)
    tip = modes.tip
    m = np.zeros((n + 1, n + 1))
    m[0, 0] = 0.25 * m_r * l_r**2 + joint_inertia(rig)
    m[0, 1:] = m[1:, 0] = 0.5 * m_r * l_r * tip * np.cos(q_r)
    m[1:, 1:] = (m_r + m_m) * np.outer(tip, tip) + modes.beam_mass(rig.beam.mass_per_length)
    return m


def closed_form_velocity(rig: Rig, n: int, q_r: float, dq_r: float) -> np.ndarray:
    """N(q, dq) dq of Eq. 14/18: no joint-row term, N_fr dq_r = −1/2 m_r L_r φ(L) sin q_r dq_r^2."""
    tip = AssumedModes(n, rig.beam.length).tip
    return np.r_[0.0, -0.5 * rig.link.mass * rig.link.length * tip * np.sin(q_r) * dq_r**2]


def closed_form_stiffness(rig: Rig, n: int) -> np.ndarray:
    """K_ff of Eq. 20 in closed form with I from the rig's raw values."""
    b = rig.beam
    area_moment = b.area_moment if b.area_moment is not None else b.width * b.thickness**3 / 12
    return stiffness_closed_form(n, b.length, b.youngs_modulus * area_moment)
