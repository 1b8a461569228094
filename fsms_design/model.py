"""Nonlinear FSMS model derived symbolically with CasADi from the energies (Eqs. 3–13).

Generalised coordinates ``q = [q_r, q_f1..q_fn]``; state ``x = [q, dq]`` (the order of docs/model.rst).
The kinetic energy is built from the link's centre-of-mass position (Eq. 3)::

    T = 1/2 m_r |dr/dt|^2 + 1/2 J_r dq_r^2 + 1/2 m_m w_t'^2 + 1/2 dq_f^T M_b dq_f   (Eqs. 4, 6)
    V = 1/2 q_f^T K_ff q_f                                                           (Eq. 7)

with ``M_b = ∫ rho phi phi^T dx`` and ``J_r = link.inertia + n_m^2 J_rotor``.  The Lagrange
equations (Eq. 12) give ``M(q) ddq + N(q, dq) dq + B dq + K q = Q`` (Eq. 14): ``M`` is the
Hessian of ``T`` in ``dq`` and the velocity terms are ``(∂/∂q ∂T/∂dq) dq − ∂T/∂q``.
Nothing of Eqs. 15–20 is typed in; the tests compare the derivation with them.

Generalised forces come from the virtual work (Eq. 13) of the joint torque ``tau_r``
(at the joint, after the gear), the joint friction ``B_r``, the beam damping ``B_f`` and
a force ``F_tip`` on the beam tip along ``y`` (``δW = F_tip φ(L)^T δq_f``).

``B_f`` is not the paper's ``diag(B_fi)``: the assumed modes are not orthogonal, so a
diagonal matrix would not give the configured ratios.  It is built so that the
locked-joint beam has exactly the configured modal damping ratios:
``B_f = M_ff Φ diag(2 ζ_k ω_k) Φ^T M_ff`` with ``Φ`` the mass-normalised locked modes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from .config import Rig, check_modes
from .modes import AssumedModes

Array = NDArray[np.float64]


def state_names(n: int) -> list[str]:
    """State names in the order of docs/model.rst ``[q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn]``.

    Parameters
    ----------
    n : int
        Number of assumed modes.

    Returns
    -------
    list of str
        ``2n + 2`` names.

    Examples
    --------
    >>> state_names(2)
    ['q_r', 'q_f1', 'q_f2', 'dq_r', 'dq_f1', 'dq_f2']
    """
    q = ["q_r"] + [f"q_f{i}" for i in range(1, n + 1)]
    return q + ["d" + s for s in q]


def state_units(n: int) -> list[str]:
    """Units of :func:`state_names` (modal coordinates carry metres: φ is dimensionless).

    Parameters
    ----------
    n : int
        Number of assumed modes.

    Returns
    -------
    list of str
        ``2n + 2`` units, e.g. ``['rad', 'm', 'rad/s', 'm/s']`` for one mode.
    """
    return ["rad"] + ["m"] * n + ["rad/s"] + ["m/s"] * n


@dataclass(frozen=True)
class FsmsModel:
    """The nonlinear FSMS model of a rig with ``n`` assumed modes (Eqs. 1–20, derived by Lagrange).

    Parameters
    ----------
    rig : Rig
        Validated rig description.
    n : int, optional
        Number of assumed modes (1..12); default ``rig.model.modes``.

    Notes
    -----
    CasADi functions (SX graphs, cheap to evaluate, differentiable, code-generatable):
    :attr:`f_mass`, :attr:`f_velocity`, :attr:`f_dynamics`, :attr:`f_accel_dynamics`,
    :attr:`f_energy`.  Plain numpy-callable wrappers: :meth:`mass_matrix`,
    :meth:`velocity_terms`, :meth:`dynamics`, :meth:`accel_dynamics`, :meth:`energy`.

    Examples
    --------
    >>> from fsms_design.config import load_rig
    >>> model = FsmsModel(load_rig("unitau"), 2)
    >>> model.mass_matrix([0.0, 0.0, 0.0]).shape   # M(q) of Eq. 14
    (3, 3)
    >>> bool(abs(model.M_rr - (0.45 * 0.30**2 / 4 + model.rig.joint_inertia)) < 1e-15)  # Eq. 15
    True
    """

    rig: Rig
    n: int = field(default=0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "n", check_modes(self.n or self.rig.model.modes))

    def __getstate__(self) -> dict[str, object]:
        # Only the description is pickled (e.g. to worker processes); the CasADi graphs
        # and numeric blocks are rebuilt lazily on the other side.
        return {"rig": self.rig, "n": self.n}

    def __repr__(self) -> str:  # one line (the dataclass's would print the whole rig)
        return f"FsmsModel(rig={self.rig.name!r}, n={self.n})"

    # ----------------------------------------------------------------- numeric blocks
    @cached_property
    def modes(self) -> AssumedModes:
        """The assumed-mode functions (Eq. 2)."""
        return AssumedModes(self.n, self.rig.beam.length)

    @cached_property
    def tip(self) -> Array:
        """``φ(L_f)`` [1]."""
        return self.modes.tip

    @cached_property
    def beam_mass(self) -> Array:
        """``∫ ρ φ φ^T dx`` [kg]."""
        return self.modes.beam_mass(self.rig.beam.mass_per_length)

    @cached_property
    def K_ff(self) -> Array:  # noqa: N802 - the paper's symbol
        """Beam stiffness (Eq. 20) [N/m]."""
        return self.modes.stiffness(self.rig.beam.EI)

    @cached_property
    def M_ff_locked(self) -> Array:  # noqa: N802
        """``M_ff`` of Eq. 17 (corrected): beam plus the tip mass ``m_r + m_m`` [kg]."""
        return self.beam_mass + self.rig.tip_mass * np.outer(self.tip, self.tip)

    @cached_property
    def locked_modes(self) -> tuple[Array, Array]:
        """Undamped locked-joint modes: frequencies ω [rad/s] and mass-normalised Φ (columns)."""
        w2, phi = sla.eigh(self.K_ff, self.M_ff_locked)
        return np.sqrt(w2), phi

    @cached_property
    def B_f(self) -> Array:  # noqa: N802
        """Beam damping giving the configured locked-joint modal ratios exactly [N s/m]."""
        omega, phi = self.locked_modes
        zeta = np.asarray(self.rig.beam.damping_ratios(self.n))
        mphi = self.M_ff_locked @ phi
        b = mphi @ np.diag(2.0 * zeta * omega) @ mphi.T
        return 0.5 * (b + b.T)

    @property
    def coupling(self) -> float:
        """``m_r L_r / 2`` [kg m]: ``M_rf = coupling · cos q_r · φ(L)^T`` (Eq. 16)."""
        return 0.5 * self.rig.link.mass * self.rig.link.length

    @property
    def M_rr(self) -> float:  # noqa: N802
        """Joint inertia (Eq. 15) ``m_r L_r^2/4 + J_r`` [kg m^2]."""
        return 0.25 * self.rig.link.mass * self.rig.link.length**2 + self.rig.joint_inertia

    def M_rf(self, q_r: float) -> Array:  # noqa: N802
        """Coupling row (Eq. 16) at joint angle ``q_r`` [kg m].

        Parameters
        ----------
        q_r : float
            Joint angle [rad].

        Returns
        -------
        ndarray, shape (n,)
            ``m_r L_r / 2 · cos q_r · φ(L_f)``.
        """
        return self.coupling * np.cos(q_r) * self.tip

    @property
    def damping(self) -> Array:
        """``B = diag(B_r, B_f)`` of Eq. 14."""
        b = np.zeros((self.n + 1, self.n + 1))
        b[0, 0] = self.rig.link.viscous_friction
        b[1:, 1:] = self.B_f
        return b

    @property
    def stiffness(self) -> Array:
        """``K = diag(0, K_ff)`` of Eq. 14."""
        k = np.zeros((self.n + 1, self.n + 1))
        k[1:, 1:] = self.K_ff
        return k

    # ----------------------------------------------------------------- symbolic derivation
    @cached_property
    def _sym(self) -> dict[str, ca.SX]:
        n = self.n
        rig = self.rig
        q = ca.SX.sym("q", n + 1)
        dq = ca.SX.sym("dq", n + 1)
        q_r, q_f = q[0], q[1:]
        dq_r, dq_f = dq[0], dq[1:]
        tip = ca.DM(self.tip)
        w_tip = ca.dot(tip, q_f)
        # Eq. 3: centre of mass of the link (small deflection, no tip slope).
        r = ca.vertcat(
            rig.beam.length + 0.5 * rig.link.length * ca.cos(q_r),
            w_tip + 0.5 * rig.link.length * ca.sin(q_r),
        )
        dr = ca.jtimes(r, q, dq)
        dw_tip = ca.dot(tip, dq_f)
        kinetic = (
            0.5 * rig.link.mass * ca.dot(dr, dr)
            + 0.5 * rig.joint_inertia * dq_r**2
            + 0.5 * rig.link.hub_mass * dw_tip**2
            + 0.5 * ca.bilin(ca.DM(self.beam_mass), dq_f, dq_f)
        )
        potential = 0.5 * ca.bilin(ca.DM(self.K_ff), q_f, q_f)
        dT_ddq = ca.gradient(kinetic, dq)
        mass = ca.simplify(ca.jacobian(dT_ddq, dq))
        mass = 0.5 * (mass + mass.T)
        velocity = ca.jtimes(dT_ddq, q, dq) - ca.gradient(kinetic, q)
        tau = ca.SX.sym("tau_r")
        force = ca.SX.sym("F_tip")
        gen_force = ca.vertcat(tau, force * tip)
        dissipation = ca.mtimes(ca.DM(self.damping), dq)
        elastic = ca.gradient(potential, q)
        rest = gen_force - velocity - dissipation - elastic
        ddq = _spd_solve(mass, rest)
        # Joint acceleration prescribed: the flexible rows with ddq_r = a given.
        a = ca.SX.sym("ddq_r")
        ddq_f = _spd_solve(mass[1:, 1:], rest[1:] - mass[1:, 0] * a)
        return {
            "q": q, "dq": dq, "tau": tau, "F": force, "a": a, "mass": mass,
            "velocity": velocity, "ddq": ddq, "ddq_f": ddq_f, "T": kinetic, "V": potential,
            "w_tip": w_tip,
        }

    @cached_property
    def f_mass(self) -> ca.Function:
        """CasADi ``M(q)``."""
        s = self._sym
        return ca.Function("M", [s["q"]], [s["mass"]], ["q"], ["M"])

    @cached_property
    def f_velocity(self) -> ca.Function:
        """CasADi velocity terms ``N(q, dq) dq`` (Coriolis/centripetal), (n+1,)."""
        s = self._sym
        return ca.Function("N", [s["q"], s["dq"]], [s["velocity"]], ["q", "dq"], ["Ndq"])

    @cached_property
    def f_dynamics(self) -> ca.Function:
        """CasADi ``dx/dt = f(x, [tau_r, F_tip])`` with the joint torque as input."""
        s = self._sym
        x = ca.vertcat(s["q"], s["dq"])
        u = ca.vertcat(s["tau"], s["F"])
        dx = ca.vertcat(s["dq"], s["ddq"])
        return ca.Function("fsms_torque", [x, u], [dx], ["x", "u"], ["dx"])

    @cached_property
    def f_accel_dynamics(self) -> ca.Function:
        """CasADi ``dx/dt = f(x, [ddq_r, F_tip])`` with the joint acceleration prescribed."""
        s = self._sym
        x = ca.vertcat(s["q"], s["dq"])
        u = ca.vertcat(s["a"], s["F"])
        dx = ca.vertcat(s["dq"], s["a"], s["ddq_f"])
        return ca.Function("fsms_accel", [x, u], [dx], ["x", "u"], ["dx"])

    @cached_property
    def f_energy(self) -> ca.Function:
        """CasADi kinetic and potential energy ``(T, V)`` of state ``x`` [J]."""
        s = self._sym
        x = ca.vertcat(s["q"], s["dq"])
        return ca.Function("energy", [x], [s["T"], s["V"]], ["x"], ["T", "V"])

    # ----------------------------------------------------------------- numpy wrappers
    def mass_matrix(self, q: ArrayLike) -> Array:
        """``M(q)`` of Eq. 14 as a numpy array [kg, kg m, kg m^2].

        Parameters
        ----------
        q : array_like, shape (n+1,)
            Generalised coordinates ``[q_r, q_f1..q_fn]``.

        Returns
        -------
        ndarray, shape (n+1, n+1)
            The symmetric positive definite mass matrix (Eqs. 15–17).
        """
        return np.asarray(self.f_mass(np.asarray(q, float)), dtype=float)

    def velocity_terms(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """The velocity terms ``N(q, dq) dq`` of Eq. 14 (Coriolis and centripetal).

        Parameters
        ----------
        q, dq : array_like, shape (n+1,)
            Generalised coordinates and their rates.

        Returns
        -------
        ndarray, shape (n+1,)
            Joint row first; the beam rows are ``N_fr dq_r`` of Eq. 18.
        """
        return np.asarray(self.f_velocity(np.asarray(q, float), np.asarray(dq, float))).ravel()

    def dynamics(self, x: ArrayLike, tau_r: float = 0.0, f_tip: float = 0.0) -> Array:
        """``dx/dt`` of Eq. 14 with the joint torque as input.

        Parameters
        ----------
        x : array_like, shape (2n+2,)
            State ``[q_r, q_f, dq_r, dq_f]``.
        tau_r : float, optional
            Joint torque [N m] (after the gear).
        f_tip : float, optional
            Force on the beam tip along ``y`` [N].

        Returns
        -------
        ndarray, shape (2n+2,)
            The state derivative.
        """
        return np.asarray(self.f_dynamics(np.asarray(x, float), [tau_r, f_tip])).ravel()

    def accel_dynamics(self, x: ArrayLike, ddq_r: float = 0.0, f_tip: float = 0.0) -> Array:
        """``dx/dt`` with the joint acceleration prescribed (the beam rows of Eq. 14, Eq. 22).

        Parameters
        ----------
        x : array_like, shape (2n+2,)
            State ``[q_r, q_f, dq_r, dq_f]``.
        ddq_r : float, optional
            Joint acceleration [rad/s^2].
        f_tip : float, optional
            Force on the beam tip along ``y`` [N].

        Returns
        -------
        ndarray, shape (2n+2,)
            The state derivative; its ``dq_r`` rate is ``ddq_r``.
        """
        return np.asarray(self.f_accel_dynamics(np.asarray(x, float), [ddq_r, f_tip])).ravel()

    def energy(self, x: ArrayLike) -> float:
        """Total mechanical energy ``T + V`` (Eqs. 4–7) [J].

        Parameters
        ----------
        x : array_like, shape (2n+2,)
            State ``[q_r, q_f, dq_r, dq_f]``.

        Returns
        -------
        float
            Kinetic plus potential energy.
        """
        t, v = self.f_energy(np.asarray(x, float))
        return float(t) + float(v)

    def tip_deflection(self, x: ArrayLike) -> Array:
        """Beam tip deflection ``w(L_f) = φ(L)^T q_f`` (Eq. 1) [m].

        Parameters
        ----------
        x : array_like, shape (..., 2n+2)
            One state or a series of states.

        Returns
        -------
        ndarray, shape (...)
            The tip deflection of each state.
        """
        return np.asarray(x, float)[..., 1 : self.n + 1] @ self.tip

    def strain(self, x_pos: ArrayLike, x: ArrayLike) -> Array:
        """Surface bending strain ``(thickness/2) w''(x_pos)`` [1], what a strain gauge reads.

        Parameters
        ----------
        x_pos : array_like
            Position(s) along the beam [m], in ``[0, L_f]``.
        x : array_like, shape (..., 2n+2)
            One state or a series of states.

        Returns
        -------
        ndarray
            The strain at each position for each state.
        """
        q_f = np.asarray(x, float)[..., 1 : self.n + 1]
        return 0.5 * self.rig.beam.thickness * self.modes.curvature(x_pos, q_f)

    def free_joint_tip_mass(self, q_r0: float = 0.0) -> float:
        """Tip mass the beam sees with the joint free at ``q_r0`` [kg].

        Eliminating ``ddq_r`` from the zero-torque joint row leaves
        ``m_m + m_r − (m_r L_r cos q_r0 / 2)^2 / M_rr``; at ``q_r0 = 0`` this is
        ``m_m + m_r J_r / (J_r + m_r L_r^2/4)``.

        Parameters
        ----------
        q_r0 : float, optional
            Joint angle [rad].

        Returns
        -------
        float
            The reduced tip mass [kg] (docs/model.rst item 6).
        """
        return self.rig.tip_mass - (self.coupling * np.cos(q_r0)) ** 2 / self.M_rr


def _spd_solve(a: ca.SX, b: ca.SX) -> ca.SX:
    """Solve ``a x = b`` for a symmetric positive definite ``a`` by an LDL^T factorisation.

    CasADi's default symbolic ``solve`` (QR by Gram–Schmidt) is not backward stable: with
    the ill-conditioned assumed-mode mass matrix (cond ~1e9 at n = 12) it loses ~7 more
    digits than LAPACK (1e-3 relative error in the design model's input column at n = 12).
    LDL^T of an SPD matrix (``M`` is the Hessian of a positive kinetic energy) needs no
    pivoting and is backward stable.
    """
    d, lt, p = ca.ldl(a)
    return ca.ldl_solve(b, d, lt, p)


def equilibrium(n: int, q_r0: float = 0.0) -> Array:
    """The rest state at joint angle ``q_r0``: ``[q_r0, 0, ..., 0]``.

    Parameters
    ----------
    n : int
        Number of assumed modes.
    q_r0 : float, optional
        Joint angle [rad].

    Returns
    -------
    ndarray, shape (2n+2,)
        The state.
    """
    x = np.zeros(2 * n + 2)
    x[0] = q_r0
    return x
