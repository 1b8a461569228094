"""Linearisation of the nonlinear model at a joint angle ``q_r0``, three ways.

- ``locked``: the joint held at ``q_r0`` by an ideal servo; states ``[q_f, dq_f]``,
  input the tip force.  The beam carries the tip mass ``m_r + m_m``.
- ``free``: zero joint torque with the rotor inertia still on the joint; states
  ``[q_r, q_f, dq_r, dq_f]``, inputs joint torque and tip force.
- ``design``: the joint acceleration ``u = ddq_r`` is the input (docs/model.rst), so
  ``M_ff ddq_f + B_f dq_f + K_ff q_f = −M_fr(q_r0) u`` and the joint is a double integrator.

All three are Jacobians of the CasADi model at the rest state (the velocity terms are
quadratic in ``dq`` and drop out); each is exported as a python-control ``StateSpace``
with named states, inputs and outputs, wrapped with the units of each signal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca
import control as ct
import numpy as np
from numpy.typing import NDArray

from .checks import check_angle
from .errors import InputError
from .frozen import readonly
from .model import FsmsModel, equilibrium, state_names, state_units

Array = NDArray[np.float64]
Joint = Literal["locked", "free", "design"]
JOINTS: tuple[str, ...] = ("locked", "free", "design")

#: Strain-gauge positions along the beam as fractions of L_f (Section 4 of the paper).
GAUGE_FRACTIONS: tuple[float, ...] = (0.25, 0.5, 0.75)


@dataclass(frozen=True)
class LinearModel:
    """A linearised FSMS with labelled signals.

    Attributes
    ----------
    kind
        ``"locked"``, ``"free"`` or ``"design"`` (:func:`linearize`), or ``"sensed"`` (the
        design model with the analog sensor chain, :func:`fsms_design.estimator.kalman_model`).
    q_r0
        Joint angle of the operating point [rad].
    A, B, C, D
        State-space matrices (read-only arrays).
    states, inputs, outputs
        Signal names; ``*_units`` give their units.
    sample_time
        ``None`` for a continuous-time model, else the sample time [s] of a discrete one
        (``x[k+1] = A x[k] + B u[k]``).
    """

    kind: str
    q_r0: float
    n: int
    A: Array
    B: Array
    C: Array
    D: Array
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    state_units: tuple[str, ...]
    input_units: tuple[str, ...]
    output_units: tuple[str, ...]
    sample_time: float | None = None

    def __post_init__(self) -> None:
        for name in ("A", "B", "C", "D"):
            object.__setattr__(self, name, readonly(getattr(self, name)))

    @property
    def ss(self) -> ct.StateSpace:
        """The python-control ``StateSpace`` with named signals."""
        return ct.ss(
            self.A, self.B, self.C, self.D,
            states=list(self.states), inputs=list(self.inputs), outputs=list(self.outputs),
            name=f"fsms_{self.kind}", dt=0 if self.sample_time is None else self.sample_time,
        )

    def input_column(self, name: str) -> Array:
        """Column of ``B`` for input ``name``.

        Parameters
        ----------
        name : str
            One of :attr:`inputs`, e.g. ``"ddq_r"``.

        Returns
        -------
        ndarray, shape (n_states,)
            The input's column.
        """
        return self.B[:, self.inputs.index(name)]

    def output_row(self, name: str) -> tuple[Array, Array]:
        """Row of ``C`` and of ``D`` for output ``name``.

        Parameters
        ----------
        name : str
            One of :attr:`outputs`, e.g. ``"w_tip"``.

        Returns
        -------
        c : ndarray, shape (n_states,)
            The output's row of ``C``.
        d : ndarray, shape (n_inputs,)
            The output's row of ``D``.
        """
        i = self.outputs.index(name)
        return self.C[i], self.D[i]


def _jacobians(f: ca.Function, x0: Array, u0: Array) -> tuple[Array, Array]:
    x = ca.SX.sym("x", f.size1_in(0))
    u = ca.SX.sym("u", f.size1_in(1))
    dx = f(x, u)
    jac = ca.Function("linearization", [x, u], [ca.jacobian(dx, x), ca.jacobian(dx, u)])
    a, b = jac(x0, u0)
    return np.asarray(a, float), np.asarray(b, float)


def _output_rows(model: FsmsModel, q_r0: float) -> tuple[list[str], list[str], Array]:
    """Output map on the full state ``[q_r, q_f, dq_r, dq_f]`` (position/velocity outputs)."""
    n = model.n
    rig = model.rig
    names, units, rows = [], [], []

    def add(name: str, unit: str, row: Array) -> None:
        names.append(name)
        units.append(unit)
        rows.append(row)

    e = np.eye(2 * n + 2)
    add("q_r", "rad", e[0])
    add("dq_r", "rad/s", e[n + 1])
    w = np.zeros(2 * n + 2)
    w[1 : n + 1] = model.tip
    add("w_tip", "m", w)
    dw = np.zeros(2 * n + 2)
    dw[n + 2 :] = model.tip
    add("dw_tip", "m/s", dw)
    ee = w.copy()
    ee[0] = rig.link.length * np.cos(q_r0)
    add("y_ee", "m", ee)  # end of the link across the beam, linearised
    half_t = 0.5 * rig.beam.thickness
    for k, frac in enumerate(GAUGE_FRACTIONS, start=1):
        row = np.zeros(2 * n + 2)
        row[1 : n + 1] = half_t * model.modes.ddphi(frac * rig.beam.length)
        add(f"strain_{k}", "1", row)
    return names, units, np.array(rows)


def _state_matrices(model: FsmsModel, q_r0: float, joint: str) -> tuple[Array, Array, tuple[str, ...],
                                                                         tuple[str, ...], Array]:
    """``A``, ``B`` of a joint condition, its input names and units, and the states it keeps."""
    n = model.n
    x0 = equilibrium(n, q_r0)
    if joint == "free":
        a, b = _jacobians(model.f_dynamics, x0, np.zeros(2))
        return a, b, ("tau_r", "F_tip"), ("N m", "N"), np.arange(2 * n + 2)
    a, b = _jacobians(model.f_accel_dynamics, x0, np.zeros(2))
    if joint == "design":
        return a, b[:, :1], ("ddq_r",), ("rad/s^2",), np.arange(2 * n + 2)
    keep = np.r_[1 : n + 1, n + 2 : 2 * n + 2]
    return a[np.ix_(keep, keep)], b[keep, 1:], ("F_tip",), ("N",), keep


def linearize(model: FsmsModel, q_r0: float = 0.0, joint: Joint = "design") -> LinearModel:
    """Linearise the model at rest at joint angle ``q_r0``.

    Parameters
    ----------
    model : FsmsModel
        The nonlinear model.
    q_r0 : float, optional
        Joint angle [rad].
    joint : {'design', 'locked', 'free'}, optional
        ``"locked"``, ``"free"`` or ``"design"`` (see module docstring).

    Returns
    -------
    LinearModel
        Outputs: ``q_r``, ``dq_r``, ``w_tip``, ``dw_tip``, ``y_ee``, ``strain_1..3`` (at
        ``GAUGE_FRACTIONS`` of the length) and ``a_tip`` (tip acceleration, with feed-through);
        the locked model drops the joint outputs.

    Raises
    ------
    InputError
        An unknown ``joint`` or a non-finite ``q_r0``.

    Examples
    --------
    The design model (docs/model.rst, conventions): the joint is a double integrator of the
    input ``u = ddq_r``, and ``.ss`` is a python-control system:

    >>> from fsms_design.config import load_rig
    >>> from fsms_design.model import FsmsModel
    >>> lin = linearize(FsmsModel(load_rig("unitau"), 1), joint="design")
    >>> lin.states, lin.inputs
    (('q_r', 'q_f1', 'dq_r', 'dq_f1'), ('ddq_r',))
    >>> float(lin.input_column("ddq_r")[2])
    1.0
    >>> lin.ss.nstates
    4
    """
    if joint not in JOINTS:
        raise InputError(f"joint = {joint!r}: expected one of {list(JOINTS)}")
    q_r0 = check_angle(q_r0)
    n = model.n
    a, b, inputs, in_units, keep = _state_matrices(model, q_r0, joint)
    names, units, c_full = _output_rows(model, q_r0)
    c = c_full[:, keep]
    if joint == "locked":
        drop = {"q_r", "dq_r", "y_ee"}
        sel = [i for i, nm in enumerate(names) if nm not in drop]
        names = [names[i] for i in sel]
        units = [units[i] for i in sel]
        c = c[sel]
    d = np.zeros((len(names), b.shape[1]))
    # Tip acceleration: the tip-velocity row applied to dx/dt = A x + B u.
    dw = c[names.index("dw_tip")]
    c = np.vstack([c, dw @ a])
    d = np.vstack([d, dw @ b])
    names.append("a_tip")
    units.append("m/s^2")
    all_states = state_names(n)
    all_units = state_units(n)
    return LinearModel(
        kind=joint, q_r0=q_r0, n=n, A=a, B=b, C=c, D=d,
        states=tuple(all_states[i] for i in keep), inputs=inputs, outputs=tuple(names),
        state_units=tuple(all_units[i] for i in keep), input_units=in_units,
        output_units=tuple(units),
    )
