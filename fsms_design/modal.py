"""Modal analysis: natural frequencies, damping ratios, mode shapes and joint controllability.

Frequencies and damping ratios are those of the eigenvalues of the linearised model
(``ω = |λ|``, ``ζ = −Re λ / |λ|``).  Which eigenvalues are the flexible modes is decided
by one rule, :func:`beam_modes`, for this module and for every closed loop of the package
(design, robustness, simulation's linear prediction, MPC): the eigenvalues whose
eigenvectors carry the largest share of beam energy in the locked modal coordinates
(modal participation), never the ones nearest to a frequency.  Mode shapes come from the undamped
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
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .frozen import readonly
from .linearize import linearize
from .model import FsmsModel
from .modes import cantilever_tip_mass_frequencies

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class ModalResult:
    """Modal properties of the flexible modes, ascending in frequency.

    Attributes
    ----------
    frequencies_rad_s, damping_ratios
        ``|λ|`` [rad/s] and ``−Re λ/|λ|`` [1] of each flexible eigenvalue pair; a mode the free
        joint's friction damps beyond critical has ``sqrt(λ_1 λ_2)`` and a ratio ``>= 1``
        (:func:`beam_modes`).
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


#: ``|Im λ|`` below this times ``max(1, max|λ|)`` counts as a real eigenvalue (eigensolver round-off).
REAL_TOL = 1e-9


def sort_eigs(eigs: ArrayLike) -> CArray:
    """Eigenvalues sorted by modulus, then imaginary part (the order results store)."""
    eigs = np.asarray(eigs, complex)
    return eigs[np.lexsort((eigs.imag, np.round(np.abs(eigs), 12)))]


@dataclass(frozen=True)
class BeamModes:
    """The beam modes of a closed loop and the other poles, as :func:`beam_modes` identifies them.

    Attributes
    ----------
    eigenvalues
        One per beam mode, ascending frequency [1/s]: the eigenvalue with ``Im λ > 0``, or
        ``−ζ ω`` (real) for a mode that became overdamped.  Continuous time (``ln z / T_s``
        of a sampled loop's ``z``).
    damping_ratios, frequencies_rad_s
        ``ζ = −Re λ/|λ|`` [1] and ``ω = |λ|`` [rad/s]; an overdamped mode (two real
        eigenvalues ``λ_1, λ_2``) has ``ω = sqrt(λ_1 λ_2)``, ``ζ = −(λ_1 + λ_2)/(2ω) >= 1``.
    participation
        Beam-energy share of each mode's eigenvector [1] (:func:`beam_energy_share`; the
        smaller of the two for an overdamped mode).
    overdamped
        Indices of the overdamped modes.
    other
        Every other eigenvalue (joint, servo, motor current, filters, estimator) [1/s],
        sorted by modulus then imaginary part.
    """

    eigenvalues: CArray
    damping_ratios: Array
    frequencies_rad_s: Array
    participation: Array
    overdamped: tuple[int, ...]
    other: CArray

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                object.__setattr__(self, k, readonly(v, None))


def _modal_coordinates(model: FsmsModel, v: CArray) -> tuple[CArray, CArray]:
    """``η = Φ^T M_ff q_f`` and ``η̇`` of each column of ``v`` (locked modal coordinates)."""
    n = model.n
    _, phi = model.locked_modes
    to_eta = phi.T @ model.M_ff_locked
    return to_eta @ v[1 : n + 1], to_eta @ v[n + 2 : 2 * n + 2]


def _modal_energy(model: FsmsModel, v: CArray) -> Array:
    """``ω_k² |η_k|² + |η̇_k|²`` per locked mode (rows) and column of ``v``."""
    eta, deta = _modal_coordinates(model, v)
    return np.abs(model.locked_modes[0][:, None] * eta) ** 2 + np.abs(deta) ** 2


def beam_energy_share(model: FsmsModel, vectors: ArrayLike, extra_energy: ArrayLike | None = None) -> Array:
    """Share of each eigenvector's energy that is the beam's, in locked modal coordinates.

    For a state ``[q_r, q_f, dq_r, dq_f, e]`` (``e``: any further states) and the locked
    modes ``q_f = Φ η`` (``Φ^T M_ff Φ = I``, frequencies ``ω_k``), the beam's energy is
    ``Σ_k ω_k² |η_k|² + |η̇_k|²`` (twice the modal energy, Eqs. 6/7) and the joint's
    ``M_rr (ω_1² |q_r|² + |q̇_r|²)``: the joint has no stiffness of its own, so its angle is
    weighted like a beam displacement at the lowest beam frequency (a slow joint pole then
    scores as the joint's, also the rigid-body zero ``q̇_r = 0``).  Further states carry no
    energy unless ``extra_energy`` (a Hermitian positive semi-definite weight on ``e``, in the
    same units: J per unit² times 2) gives them one, e.g. an estimator's error states.

    Parameters
    ----------
    model
        Its ``n`` modes are the beam coordinates (a truth plant: its ``P`` modes).
    vectors
        ``(2n + 2 + m, N)`` eigenvectors (columns), ``m >= 0`` further states.
    extra_energy
        ``(m, m)`` weight of the further states, or ``None``.

    Returns
    -------
    Array
        ``(N,)`` shares in [0, 1].
    """
    n = model.n
    v = np.asarray(vectors, complex)
    omega = model.locked_modes[0]
    beam = np.sum(_modal_energy(model, v), axis=0)
    total = beam + model.M_rr * (omega[0] ** 2 * np.abs(v[0]) ** 2 + np.abs(v[n + 1]) ** 2)
    if extra_energy is not None:
        e = v[2 * n + 2 :]
        total = total + np.maximum(np.real(np.sum(e.conj() * (np.asarray(extra_energy, complex) @ e), axis=0)), 0.0)
    return beam / np.maximum(total, np.finfo(float).tiny)


def beam_modes(model: FsmsModel, eigenvalues: ArrayLike, eigenvectors: ArrayLike, *,
               sample_time: float | None = None, extra_energy: ArrayLike | None = None) -> BeamModes:
    """The ``n`` beam modes of a closed loop, picked by modal participation.

    The one rule for "which eigenvalues are the flexible modes": the state must start with
    ``[q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn]`` of ``model`` and may carry any further states
    after them (servo, motor current, filters, estimator).  Each eigenvector is scored by its
    beam-energy share (:func:`beam_energy_share`); the eigenvalues of the ``N − 2n`` lowest
    scores are the other poles (a conjugate pair counted together, two slots), the ``2n``
    highest the beam's.  Never by "nearest to a frequency": a mode the loop moved far, or an
    unmodelled mode of a truth plant (``model`` with ``P > n`` modes), is found where it is.
    Of the beam's eigenvalues, each pair (``Im λ > 0``) is one mode and the real ones, in
    ascending order, pair up as overdamped modes.

    Parameters
    ----------
    model
        Gives the beam's locked modal coordinates and the mode count.
    eigenvalues, eigenvectors
        ``np.linalg.eig`` of the closed-loop matrix: ``(N,)`` and ``(2n + 2 + m, N)``.
    sample_time
        ``None``: continuous-time eigenvalues.  Else those of a sampled loop's transition
        matrix (``z``), reported as ``s = ln z / T_s`` on the branch of each eigenvector's own
        modal rate (a mode above the Nyquist rate keeps its true frequency, and its place in
        the ascending order).
    extra_energy
        Optional weight of the further states (:func:`beam_energy_share`).

    Raises
    ------
    InputError
        Fewer than ``2n`` eigenvalues or eigenvectors of the wrong shape.
    """
    n = model.n
    z = np.asarray(eigenvalues, complex).ravel()
    v = np.asarray(eigenvectors, complex)
    if z.size < 2 * n or v.ndim != 2 or v.shape[1] != z.size or v.shape[0] < 2 * n + 2:
        raise InputError(f"beam_modes: {z.size} eigenvalues with eigenvectors of shape {v.shape}: expected at "
                         f"least {2 * n} eigenvalues and ({2 * n + 2} or more, {z.size}) eigenvectors")
    share = beam_energy_share(model, v, extra_energy)
    real = np.abs(z.imag) <= REAL_TOL * max(1.0, float(np.max(np.abs(z))))
    others = _other_poles(z, real, share, z.size - 2 * n)
    s = z if sample_time is None else _continuous(model, z, v, real, float(sample_time))
    nyquist = real & (z.real < 0) if sample_time is not None else np.zeros(z.size, bool)
    beam = [i for i in range(z.size) if i not in others]
    upper = [i for i in beam if not real[i] and z[i].imag > 0]
    reals = sorted((i for i in beam if real[i]), key=lambda i: s[i].real)
    return _modes(s, share, upper, reals, nyquist, sorted(others))


def _continuous(model: FsmsModel, z: CArray, v: CArray, real: NDArray[np.bool_], ts: float) -> CArray:
    """``ln z / T_s`` on the branch the eigenvector itself says (modes above the Nyquist rate alias).

    ``z`` fixes ``s`` only up to multiples of ``2π i / T_s``; a sampled eigenvector still holds
    the displacement and the rate of its dominant locked mode ``k``, whose ratio ``η̇_k / η_k``
    is ``s`` of a mode the loop hardly moves, so the branch nearest to it is taken.  A real
    ``z > 0`` keeps its real ``s``.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / ts
        eta, deta = _modal_coordinates(model, v)
        k = np.argmax(_modal_energy(model, v), axis=0)
        cols = np.arange(z.size)
        rate = deta[k, cols] / eta[k, cols]
        step = 2.0 * np.pi / ts
        shift = np.round((rate.imag - s.imag) / step)
    shift = np.where(np.isfinite(shift) & ~(real & (z.real > 0)), shift, 0.0)
    s = s + 1j * step * shift
    return np.where(real & (z.real > 0), s.real + 0j, s)


def _other_poles(z: CArray, real: NDArray[np.bool_], share: Array, slots: int) -> set[int]:
    """Indices of the ``slots`` eigenvalues of least beam share, a conjugate pair filling two slots."""
    out: set[int] = set()
    for i in np.argsort(share, kind="stable"):
        if len(out) >= slots:
            break
        if i in out:
            continue
        if real[i]:
            out.add(int(i))
        elif slots - len(out) >= 2:
            rest = [j for j in range(z.size) if j != i and j not in out and not real[j]]
            out |= {int(i), min(rest, key=lambda j: abs(z[j] - z[i].conjugate()))}
    return out


def _modes(s: CArray, share: Array, upper: list[int], reals: list[int], nyquist: NDArray[np.bool_],
           others: list[int]) -> BeamModes:
    """Frequencies, ratios and participation of the chosen beam eigenvalues, ascending frequency.

    Two real ``z < 0`` of a sampled loop (a mode at an odd multiple of the Nyquist rate) make
    one oscillatory mode with their mean decay rate, not an overdamped one.
    """
    lam, omegas, zetas, part, over = [], [], [], [], []
    pairs = list(zip(reals[0::2], reals[1::2], strict=True))
    aliased = [(a, b) for a, b in pairs if nyquist[a] or nyquist[b]]
    for x, p in [(s[i], share[i]) for i in upper] + [
            (complex(0.5 * (s[a].real + s[b].real), 0.5 * (abs(s[a].imag) + abs(s[b].imag))),
             min(share[a], share[b])) for a, b in aliased]:
        x = x if x.imag >= 0 else x.conjugate()
        lam.append(x)
        omegas.append(abs(x))
        zetas.append(-x.real / abs(x))
        part.append(p)
    for a, b in (ab for ab in pairs if ab not in aliased):
        w = np.sqrt(abs(s[a].real * s[b].real))
        omegas.append(w)
        zetas.append(-(s[a].real + s[b].real) / (2.0 * w) if w > 0 else np.inf)
        lam.append(complex(-w * zetas[-1], 0.0))
        part.append(min(share[a], share[b]))
        over.append(len(omegas) - 1)
    order = np.argsort(omegas)
    rank = {int(j): k for k, j in enumerate(order)}
    return BeamModes(
        eigenvalues=np.asarray(lam, complex)[order], damping_ratios=np.asarray(zetas, float)[order],
        frequencies_rad_s=np.asarray(omegas, float)[order], participation=np.asarray(part, float)[order],
        overdamped=tuple(sorted(rank[k] for k in over)), other=sort_eigs(s[others]),
    )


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
    if joint == "locked":  # states [q_f, dq_f]: the full state's eigenvectors with the joint at rest
        vecs = np.insert(vecs, [0, n], 0.0, axis=0)
    modes = beam_modes(model, eigs, vecs)
    omega, zeta, rest = modes.frequencies_rad_s, modes.damping_ratios, np.sort_complex(modes.other)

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
