"""Modal analysis: natural frequencies, damping ratios, mode shapes and joint controllability.

Frequencies and damping ratios are those of the eigenvalues of the linearised model
(``ω = |λ|``, ``ζ = −Re λ / |λ|``).  Which eigenvalues are the flexible modes is decided
by one rule, :func:`beam_modes`, for this module and for every closed loop of the package
(design, robustness, the loop prediction, MPC): the eigenvalues in which the beam's locked
modal coordinates participate most (participation factors of the right and left
eigenvectors, free of the units of any further state), never the ones nearest to a frequency.
Mode shapes come from the undamped problem of the same joint condition, normalised to unit
peak and signed so that the tip deflection is positive.  The exact reference is the cantilever with a tip point
mass (docs/model.rst item 6): ``m_r + m_m`` with the joint locked, the reduced mass of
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

    def __repr__(self) -> str:  # one line (the dataclass's prints the mode shapes)
        omega = ", ".join(f"{w:.4g}" for w in self.frequencies_rad_s[:3]) + (", ..." if self.n > 3 else "")
        return f"ModalResult(joint={self.joint!r}, n={self.n}, q_r0={self.q_r0:g}, frequencies_rad_s=[{omega}])"

    @property
    def frequencies_hz(self) -> Array:
        """Frequencies [Hz]."""
        return self.frequencies_rad_s / (2 * np.pi)

    def to_json(self) -> dict[str, Any]:
        """JSON-able summary (the ``modal --json`` object).

        Returns
        -------
        dict
            Frequencies [rad/s and Hz], damping ratios, undamped and exact frequencies with
            the relative error, the joint's modal input gains and coupling factors (and the
            rigid eigenvalues with the joint free).
        """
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
    """Eigenvalues sorted by modulus, then imaginary part (the order results store).

    Parameters
    ----------
    eigs : array_like
        Complex eigenvalues.

    Returns
    -------
    ndarray of complex
        The same eigenvalues, sorted.
    """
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
        The beam's participation in each mode's eigenvalue [1] (:func:`beam_participation`;
        the smaller of the two for an overdamped mode).
    overdamped
        Indices of the overdamped modes.
    other
        Every other eigenvalue (joint, servo, motor current, filters, estimator) [1/s],
        sorted by modulus then imaginary part.
    indices
        Per mode, the index of its eigenvalue in the input (``Im > 0``; two for a real pair).
    locked_mode
        Per mode, the locked mode (0-based) that participates most in it: which mode of the
        model (of a truth plant) it is, and whether a design of ``n`` modes knows it (``< n``).
    """

    eigenvalues: CArray
    damping_ratios: Array
    frequencies_rad_s: Array
    participation: Array
    overdamped: tuple[int, ...]
    other: CArray
    indices: tuple[tuple[int, ...], ...] = ()
    locked_mode: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                object.__setattr__(self, k, readonly(v, None))


def beam_participation(model: FsmsModel, vectors: ArrayLike) -> Array:
    """Participation of each locked beam mode in each eigenvalue of a closed loop, ``(n, N)``.

    The mechanical block of the state ``[q_r, q_f, dq_r, dq_f, e]`` (``e``: any further
    states) is written in the locked modal coordinates (``q_f = Φ η``, ``Φ^T M_ff Φ = I``);
    with the right eigenvectors ``v_i`` and the left ones ``w_i`` (the rows of ``V⁻¹``) the
    participation factor of state ``j`` in eigenvalue ``i`` is ``|v_ji w_ij|``, normalised
    over the states, and mode ``k`` participates through ``η_k`` and ``η̇_k``.  It is
    dimensionless and does not depend on the units of the further states (a scaling of a
    state cancels between ``v`` and ``w``), so an anti-alias filter, an estimator or a servo
    state whose eigenvector happens to move the beam does not pass for a beam mode.

    Parameters
    ----------
    model : FsmsModel
        Its ``n`` modes are the beam coordinates (a truth plant: its ``P`` modes).
    vectors : array_like, shape (2n+2+m, N)
        Eigenvectors (columns) of the whole state, ``m >= 0``; square.

    Returns
    -------
    ndarray, shape (n, N)
        Participations in [0, 1]; a column sums to at most 1.
    """
    n = model.n
    v = np.asarray(vectors, complex)
    _, phi = model.locked_modes
    to_phi = np.eye(v.shape[0])  # x = T x_modal: q_f = Φ η, dq_f = Φ η̇
    to_phi[1 : n + 1, 1 : n + 1] = to_phi[n + 2 : 2 * n + 2, n + 2 : 2 * n + 2] = phi
    try:
        w = np.linalg.inv(v)
    except np.linalg.LinAlgError:  # a defective matrix (K = 0: the joint's double integrator)
        w = np.linalg.pinv(v)
    part = np.abs(np.linalg.solve(to_phi, v) * (w @ to_phi).T)
    part /= np.maximum(part.sum(axis=0, keepdims=True), np.finfo(float).tiny)
    return part[1 : n + 1] + part[n + 2 : 2 * n + 2]


def beam_modes(model: FsmsModel, eigenvalues: ArrayLike, eigenvectors: ArrayLike, *,
               sample_time: float | None = None) -> BeamModes:
    """The ``n`` beam modes of a closed loop, picked by modal participation.

    The one rule for "which eigenvalues are the flexible modes": the state must start with
    ``[q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn]`` of ``model`` and may carry any further states
    after them (servo, motor current, filters, estimator).  Each eigenvalue is scored by the
    beam's participation in it (:func:`beam_participation`, summed over the locked modes);
    the ``N − 2n`` lowest scores are the other poles (a conjugate pair counted together, two
    slots), the ``2n`` highest the beam's.  Never by "nearest to a frequency": a mode the
    loop moved far, or an unmodelled mode of a truth plant (``model`` with ``P > n`` modes),
    is found where it is.  Of the beam's eigenvalues, each pair (``Im λ > 0``) is one mode
    and the real ones, in ascending order, pair up as overdamped modes.

    Parameters
    ----------
    model : FsmsModel
        Gives the beam's locked modal coordinates and the mode count.
    eigenvalues, eigenvectors : array_like
        ``np.linalg.eig`` of the closed-loop matrix: ``(N,)`` and ``(2n + 2 + m, N)``.
    sample_time : float, optional
        ``None``: continuous-time eigenvalues.  Else those of a sampled loop's transition
        matrix (``z``), reported as ``s = ln z / T_s`` on the branch of each eigenvector's own
        modal rate (a mode above the Nyquist rate keeps its true frequency, and its place in
        the ascending order).

    Returns
    -------
    BeamModes
        The ``n`` beam modes (eigenvalues, frequencies, damping ratios, participations) in
        ascending frequency and the other poles of the loop.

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
    part = beam_participation(model, v)
    share = np.sum(part, axis=0)
    real = np.abs(z.imag) <= REAL_TOL * max(1.0, float(np.max(np.abs(z))))
    others = _other_poles(z, real, share, z.size - 2 * n)
    s = z if sample_time is None else _continuous(model, z, v, np.argmax(part, axis=0), real, float(sample_time))
    nyquist = real & (z.real < 0) if sample_time is not None else np.zeros(z.size, bool)
    beam = [i for i in range(z.size) if i not in others]
    upper = [i for i in beam if not real[i] and z[i].imag > 0]
    reals = sorted((i for i in beam if real[i]), key=lambda i: s[i].real)
    return _modes(s, part, upper, reals, nyquist, sorted(others))


def _continuous(model: FsmsModel, z: CArray, v: CArray, dominant: NDArray[np.intp], real: NDArray[np.bool_],
                ts: float) -> CArray:
    """``ln z / T_s`` on the branch the eigenvector itself says (modes above the Nyquist rate alias).

    ``z`` fixes ``s`` only up to multiples of ``2π i / T_s``; a sampled eigenvector still holds
    the displacement and the rate of its dominant locked mode ``k``, whose ratio ``η̇_k / η_k``
    is ``s`` of a mode the loop hardly moves, so the branch nearest to it is taken.  A real
    ``z > 0`` keeps its real ``s``.
    """
    n = model.n
    _, phi = model.locked_modes
    to_eta = phi.T @ model.M_ff_locked
    cols = np.arange(z.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / ts
        rate = (to_eta @ v[n + 2 : 2 * n + 2])[dominant, cols] / (to_eta @ v[1 : n + 1])[dominant, cols]
        step = 2.0 * np.pi / ts
        shift = np.round((rate.imag - s.imag) / step)
    positive = real & (z.real > 0)
    s = s + 1j * step * np.where(np.isfinite(shift) & ~positive, shift, 0.0)
    return np.where(positive, s.real + 0j, s)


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


def _modes(s: CArray, part: Array, upper: list[int], reals: list[int], nyquist: NDArray[np.bool_],
           others: list[int]) -> BeamModes:
    """Frequencies, ratios and participation of the chosen beam eigenvalues, ascending frequency.

    Two real ``z < 0`` of a sampled loop (a mode at an odd multiple of the Nyquist rate) make
    one oscillatory mode with their mean decay rate, not an overdamped one.
    """
    pairs = list(zip(reals[0::2], reals[1::2], strict=True))
    aliased = [ab for ab in pairs if nyquist[ab[0]] or nyquist[ab[1]]]
    units = [(i,) for i in upper] + aliased + [ab for ab in pairs if ab not in aliased]
    lam, omegas, zetas = [], [], []
    for u in units:
        if len(u) == 1 or u in aliased:
            x = s[u[0]] if len(u) == 1 else complex(0.5 * (s[u[0]].real + s[u[1]].real),
                                                     0.5 * (abs(s[u[0]].imag) + abs(s[u[1]].imag)))
            x = x if x.imag >= 0 else x.conjugate()
            lam.append(x)
            omegas.append(abs(x))
            zetas.append(-x.real / abs(x))
        else:  # overdamped: omega = sqrt(l1 l2), zeta = -(l1 + l2) / (2 omega)
            a, b = s[u[0]].real, s[u[1]].real
            omegas.append(np.sqrt(abs(a * b)))
            zetas.append(-(a + b) / (2.0 * omegas[-1]) if omegas[-1] > 0 else np.inf)
            lam.append(complex(-omegas[-1] * zetas[-1], 0.0))
    order = np.argsort(omegas)
    units = [units[k] for k in order]
    total = part.sum(axis=0)
    return BeamModes(
        eigenvalues=np.asarray(lam, complex)[order], damping_ratios=np.asarray(zetas, float)[order],
        frequencies_rad_s=np.asarray(omegas, float)[order],
        participation=np.array([min(total[i] for i in u) for u in units]),
        overdamped=tuple(k for k, u in enumerate(units) if len(u) == 2 and u not in aliased),
        other=sort_eigs(s[others]), indices=tuple(tuple(int(i) for i in u) for u in units),
        locked_mode=tuple(int(np.argmax(part[:, list(u)].sum(axis=1))) for u in units),
    )


def shape_sign_fixed(shapes: Array) -> Array:
    """Normalise columns to unit peak, signed so the tip (last row) is positive.

    Where the tip value is negligible (a node at the tip) the largest entry is made positive.

    Parameters
    ----------
    shapes : ndarray, shape (stations, k)
        Mode shapes sampled from root to tip, one per column.

    Returns
    -------
    ndarray, shape (stations, k)
        The normalised shapes.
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
    model : FsmsModel
        The nonlinear model (its ``n`` modes are analysed).
    joint : {'locked', 'free'}, optional
        ``"locked"`` (ideal servo) or ``"free"`` (zero torque, rotor inertia on the joint).
    q_r0 : float, optional
        Joint angle [rad].
    stations : int, optional
        Number of beam stations for the mode shapes.

    Returns
    -------
    ModalResult
        Frequencies and damping ratios of the linearised model's beam modes (:func:`beam_modes`),
        the undamped frequencies, the exact cantilever-with-tip-mass reference
        (docs/model.rst item 6), the mode shapes and the joint's controllability.

    Raises
    ------
    InputError
        An unknown ``joint``.

    Examples
    --------
    The assumed modes converge on the exact cantilever from above (Rayleigh–Ritz):

    >>> from fsms_design.config import load_rig
    >>> from fsms_design.model import FsmsModel
    >>> res = modal_analysis(FsmsModel(load_rig("unitau"), 3))
    >>> round(float(res.exact_rad_s[0]), 1)          # rad/s, docs/model.rst item 2
    15.3
    >>> bool(all(res.undamped_rad_s >= res.exact_rad_s))
    True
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

    Parameters
    ----------
    model : FsmsModel
        The model (its ``n`` locked-joint modes).
    q_r0 : float, optional
        Joint angle [rad]; the coupling row ``M_rf`` scales with ``cos q_r0`` (Eq. 16).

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
