"""Modal analysis: natural frequencies, damping ratios, mode shapes and joint controllability.

Frequencies and damping ratios are those of the eigenvalues of the linearised model
(``ω = |λ|``, ``ζ = −Re λ / |λ|``): the flexible modes are the complex pairs, the
joint's rigid-body poles (free joint) are real.  Mode shapes come from the undamped
problem of the same joint condition, normalised to unit peak and signed so that the
tip deflection is positive.  The exact reference is the cantilever with a tip point
mass (DESIGN.md item 6): ``m_r + m_m`` with the joint locked, the reduced mass of
:meth:`FsmsModel.free_joint_tip_mass` with it free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .errors import InputError
from .frozen import readonly
from .linearize import linearize
from .model import FsmsModel
from .modes import cantilever_tip_mass_frequencies

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ModalResult:
    """Modal properties of the flexible modes, ascending in frequency.

    Attributes
    ----------
    frequencies_rad_s, damping_ratios
        ``|λ|`` [rad/s] and ``−Re λ/|λ|`` [1] of each flexible eigenvalue pair; a mode the free
        joint's friction damps beyond critical has ``sqrt(λ_1 λ_2)`` and a ratio ``>= 1``
        (:func:`overdamped_split`).
    undamped_rad_s
        Natural frequencies of the undamped problem [rad/s].
    exact_rad_s
        Exact cantilever-with-tip-mass frequencies [rad/s] (``q_r0``'s effective tip mass).
    x_m, mode_shapes
        Beam stations [m] and shapes ``(len(x_m), n)``, unit peak, tip positive.
    modal_input_gain
        ``|v_k^T M_fr(q_r0)|`` for mass-normalised locked modes ``v_k``: the modal force per
        unit joint acceleration [sqrt(kg) m].  Zero means the joint cannot reach the mode.
    coupling_factor
        ``κ_k = b_k^2 / M_rr`` [1], dimensionless joint-to-mode coupling (0 = uncontrollable).
    rigid_eigenvalues
        Joint eigenvalues (free joint only) [1/s].
    """

    joint: str
    q_r0: float
    n: int
    tip_mass_kg: float
    frequencies_rad_s: Array
    damping_ratios: Array
    undamped_rad_s: Array
    exact_rad_s: Array
    x_m: Array
    mode_shapes: Array
    modal_input_gain: Array
    coupling_factor: Array
    rigid_eigenvalues: Array

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                object.__setattr__(self, k, readonly(v, None))

    @property
    def frequencies_hz(self) -> Array:
        """Frequencies [Hz]."""
        return self.frequencies_rad_s / (2 * np.pi)

    def to_json(self) -> dict[str, Any]:
        """JSON-able summary (the ``modal --json`` object)."""
        out: dict[str, Any] = {
            "joint": self.joint,
            "angle_rad": self.q_r0,
            "modes": self.n,
            "tip_mass_kg": self.tip_mass_kg,
            "frequencies_rad_s": self.frequencies_rad_s.tolist(),
            "frequencies_hz": self.frequencies_hz.tolist(),
            "damping_ratios": self.damping_ratios.tolist(),
            "undamped_rad_s": self.undamped_rad_s.tolist(),
            "modal_input_gain": self.modal_input_gain.tolist(),
            "coupling_factor": self.coupling_factor.tolist(),
            "exact_rad_s": self.exact_rad_s.tolist(),
            "exact_error_rel": (self.undamped_rad_s / self.exact_rad_s - 1.0).tolist(),
        }
        if self.joint == "free":
            out["rigid_eigenvalues"] = self.rigid_eigenvalues.tolist()
        return out


def flexible_pairs(eigs: Array, count: int) -> tuple[Array, Array]:
    """Split eigenvalues into ``count`` flexible pairs (upper half-plane) and the rest.

    The flexible ones are the ``count`` complex eigenvalues with ``Im > 0`` of largest
    imaginary part relative to the round-off of the problem; real eigenvalues (and the
    lower-half conjugates) are returned as the rest.
    """
    eigs = np.asarray(eigs, complex)
    scale = max(1.0, float(np.max(np.abs(eigs))))
    upper = eigs[eigs.imag > 1e-9 * scale]
    if len(upper) < count:
        raise InputError(
            f"modal analysis found {len(upper)} oscillatory modes, expected {count} "
            "(an overdamped flexible mode?)"
        )
    upper = upper[np.argsort(np.abs(upper))][:count]
    rest = eigs[np.abs(eigs.imag) <= 1e-9 * scale]
    return upper, np.sort_complex(rest)


def overdamped_split(model: FsmsModel, eigs: Array, vecs: Array) -> tuple[Array, Array, Array]:
    """Flexible modes of a free-joint linearisation where some became overdamped.

    With the joint free, the joint friction ``B_r`` couples each beam mode to the link's
    inertia; a light joint inertia against a heavy link (``J_r << m_r L_r^2/4``) and a large
    ``B_r`` can damp a mode beyond critical, leaving two real eigenvalues instead of a pair.
    The two joint eigenvalues are those whose eigenvectors carry the smallest share of beam
    energy (locked modal coordinates, ``|ω_k η_k|^2 + |η'_k|^2`` against the joint's
    ``M_rr (ω_1^2 |q_r|^2 + |q'_r|^2)``); of the rest, each pair ``Im λ > 0`` is a mode and the
    real ones, in ascending order, pair up as overdamped modes with ``ω = sqrt(λ_1 λ_2)``,
    ``ζ = −(λ_1 + λ_2)/(2ω) >= 1``.

    Returns
    -------
    omega, zeta, rest
        Per flexible mode in ascending ``ω`` [rad/s], [1]; the two joint eigenvalues.
    """
    n = model.n
    omega1, phi = model.locked_modes
    to_eta = phi.T @ model.M_ff_locked
    eta, deta = to_eta @ vecs[1 : n + 1], to_eta @ vecs[n + 2 : 2 * n + 2]
    beam = np.sum(np.abs(omega1[:, None] * eta) ** 2 + np.abs(deta) ** 2, axis=0)
    joint = model.M_rr * (omega1[0] ** 2 * np.abs(vecs[0]) ** 2 + np.abs(vecs[n + 1]) ** 2)
    share = beam / np.maximum(beam + joint, np.finfo(float).tiny)
    scale = max(1.0, float(np.max(np.abs(eigs))))
    real = np.abs(eigs.imag) <= 1e-9 * scale
    # the joint pair: real eigenvalues (rigid-body zero and friction pole) of least beam share
    candidates = np.flatnonzero(real)
    joint_idx = candidates[np.argsort(share[candidates])][:2]
    keep = np.ones(eigs.size, bool)
    keep[joint_idx] = False
    upper = eigs[keep & ~real & (eigs.imag > 0)]
    reals = np.sort(eigs[keep & real].real)
    if len(upper) + reals.size // 2 != n or reals.size % 2:
        raise InputError(f"modal analysis found {len(upper)} oscillatory and {reals.size} real flexible "
                         f"eigenvalues, which do not make {n} modes")
    w = list(np.abs(upper))
    z = list(-upper.real / np.abs(upper))
    for a, b in zip(reals[0::2], reals[1::2], strict=True):
        w.append(float(np.sqrt(a * b)))
        z.append(float(-(a + b) / (2.0 * w[-1])))
    order = np.argsort(w)
    return np.asarray(w)[order], np.asarray(z)[order], np.sort_complex(eigs[joint_idx])


def shape_sign_fixed(shapes: Array) -> Array:
    """Normalise columns to unit peak, signed so the tip (last row) is positive.

    Where the tip value is negligible (a node at the tip) the largest entry is made positive.
    """
    out = np.array(shapes, float)
    for k in range(out.shape[1]):
        col = out[:, k]
        peak = np.max(np.abs(col))
        ref = col[-1] if abs(col[-1]) > 1e-6 * peak else col[np.argmax(np.abs(col))]
        out[:, k] = col / peak * np.sign(ref)
    return out


def modal_analysis(
    model: FsmsModel,
    joint: Literal["locked", "free"] = "locked",
    q_r0: float = 0.0,
    stations: int = 101,
) -> ModalResult:
    """Modal analysis of the flexible modes with the joint locked or free.

    Parameters
    ----------
    model
        The nonlinear model (its ``n`` modes are analysed).
    joint
        ``"locked"`` (ideal servo) or ``"free"`` (zero torque, rotor inertia on the joint).
    q_r0
        Joint angle [rad].
    stations
        Number of beam stations for the mode shapes.
    """
    if joint not in ("locked", "free"):
        raise InputError(f"joint = {joint!r}: expected 'locked' or 'free'")
    n = model.n
    lin = linearize(model, q_r0, joint)
    eigs, vecs = np.linalg.eig(np.asarray(lin.A))
    try:
        flex, rest = flexible_pairs(eigs, n)
        omega = np.abs(flex)
        zeta = -flex.real / omega
    except InputError:
        if joint == "locked":  # the locked beam has the configured ratios < 1: always oscillatory
            raise
        omega, zeta, rest = overdamped_split(model, eigs, vecs)

    if joint == "locked":
        w2, vecs = sla.eigh(model.K_ff, model.M_ff_locked)
        beam_vecs = vecs
        tip_mass = model.rig.tip_mass
    else:
        mass = model.mass_matrix(np.r_[q_r0, np.zeros(n)])
        w2, vecs = sla.eigh(model.stiffness, mass)
        w2, beam_vecs = w2[1:], vecs[1:, 1:]  # drop the rigid-body mode (ω = 0)
        tip_mass = model.free_joint_tip_mass(q_r0)
    undamped = np.sqrt(np.clip(w2, 0.0, None))
    x = np.linspace(0.0, model.rig.beam.length, stations)
    shapes = shape_sign_fixed(model.modes.phi(x) @ beam_vecs)
    exact = cantilever_tip_mass_frequencies(model.rig.beam, tip_mass, n)

    gain, kappa = joint_controllability(model, q_r0)
    return ModalResult(
        joint=joint, q_r0=float(q_r0), n=n, tip_mass_kg=float(tip_mass),
        frequencies_rad_s=omega, damping_ratios=zeta, undamped_rad_s=undamped,
        exact_rad_s=exact, x_m=x, mode_shapes=shapes, modal_input_gain=gain,
        coupling_factor=kappa, rigid_eigenvalues=rest.real if joint == "free" else np.zeros(0),
    )


def joint_controllability(model: FsmsModel, q_r0: float = 0.0) -> tuple[Array, Array]:
    """How strongly the joint acceleration reaches each locked-joint flexible mode.

    Returns
    -------
    gain
        ``b_k = |v_k^T M_fr(q_r0)|`` with mass-normalised locked modes ``v_k``
        [sqrt(kg) m]: in modal coordinates ``η̈_k + 2ζω η̇_k + ω² η_k = −b_k u``.
    coupling
        ``κ_k = b_k^2 / M_rr`` [1]: the share of the joint inertia the mode sees.  Because
        ``Σ_k b_k^2 = M_rf M_ff^-1 M_fr < M_rr`` (the mass matrix is positive definite),
        ``0 <= Σ κ_k < 1``; ``κ_k = 0`` means the joint cannot reach mode ``k``.
    """
    _, vecs = model.locked_modes
    b_modal = np.abs(vecs.T @ model.M_rf(q_r0))
    return b_modal, b_modal**2 / model.M_rr
