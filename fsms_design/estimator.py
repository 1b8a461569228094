"""Estimators of the state ``x = [q_r, q_f, dq_r, dq_f]`` from the sampled sensor channels.

Three interchangeable estimators (:data:`ESTIMATORS`) share one signature,
``build(model, sensors, sample_time, q_r0) -> LinearEstimator``, and one linear form, so
one simulator (and one compiled sample function) runs them all:

    s_0 = G_0 y_0,
    s_k = F s_{k−1} + G_y y_k + G_u u_{k−1},      x̂_k = H s_k + J y_k,

with ``y_k`` the six channels in engineering units (:data:`~fsms_design.sensors.CHANNELS`)
and ``u_{k−1}`` the joint acceleration the controller asked for over the previous sample.

``static``
    The paper's estimator (Section 3.2, n = 1): one strain-gauge signal taken as
    proportional to ``q_f1``, ``q̂_f1 = ε_g / ((thickness/2) φ_1''(x_g))``.
``least-squares``
    ``q̂_f = C_ε^+ ε`` from the three gauges (``n <= 3``).
``kalman``
    Steady-state Kalman filter (current-estimate form) on the design model (Section 3's
    linearisation with the joint acceleration as known input) augmented with the sensors'
    analog dynamics, using every channel; any ``n``.

The static and least-squares estimators take the joint angle and rate from the
potentiometer and tachometer, and the modal rates from a backward-Euler "dirty
derivative" of ``q̂_f`` with bandwidth ``estimator.derivative_bandwidth`` (stable for any
sample time).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DesignError, InputError
from .frozen import readonly
from .linearize import LinearModel
from .model import FsmsModel, equilibrium, state_names, state_units
from .numerics import solve_dare, zoh
from .sensors import ANALOG_STATES, ANALOG_UNITS, CHANNEL_UNITS, CHANNELS, SensorSuite

Array = NDArray[np.float64]
ESTIMATORS: tuple[str, ...] = ("static", "least-squares", "kalman")


@dataclass(frozen=True)
class LinearEstimator:
    """A discrete-time linear estimator in the shared form of the module docstring.

    Attributes
    ----------
    kind
        One of :data:`ESTIMATORS`.
    sample_time
        ``Ts`` [s].
    F, G_y, G_u, H, J, G0
        The matrices of the shared form (read-only).
    state_labels
        Names of the estimator state ``s``.
    info
        Design data (Kalman gain, covariances, spectral radius) for reports.
    """

    kind: str
    n: int
    sample_time: float
    F: Array
    G_y: Array
    G_u: Array
    H: Array
    J: Array
    G0: Array
    state_labels: tuple[str, ...]
    info: dict[str, Any]

    def __post_init__(self) -> None:
        for name in ("F", "G_y", "G_u", "H", "J", "G0"):
            object.__setattr__(self, name, readonly(getattr(self, name)))

    @property
    def n_states(self) -> int:
        """Dimension of the estimator state ``s``."""
        return self.F.shape[0]

    @property
    def spectral_radius(self) -> float:
        """Largest ``|eig(F)|``: below 1 for a stable estimator."""
        return float(np.max(np.abs(np.linalg.eigvals(self.F)))) if self.n_states else 0.0

    # numpy reference implementation --------------------------------------------------
    def init(self, y0: ArrayLike) -> Array:
        """``s_0 = G_0 y_0``."""
        return self.G0 @ np.asarray(y0, float)

    def update(self, s: ArrayLike, y: ArrayLike, u_prev: float) -> Array:
        """``s_k = F s_{k−1} + G_y y_k + G_u u_{k−1}``."""
        return self.F @ np.asarray(s, float) + self.G_y @ np.asarray(y, float) + self.G_u * float(u_prev)

    def estimate(self, s: ArrayLike, y: ArrayLike) -> Array:
        """``x̂_k = H s_k + J y_k``."""
        return self.H @ np.asarray(s, float) + self.J @ np.asarray(y, float)

    # CasADi ----------------------------------------------------------------------------
    def symbolic(self, s: ca.SX, y: ca.SX, u_prev: ca.SX, first: ca.SX) -> tuple[ca.SX, ca.SX]:
        """New state and estimate as CasADi expressions (``first`` = 1 on the first sample)."""
        s0 = ca.mtimes(ca.DM(self.G0), y)
        s1 = ca.mtimes(ca.DM(self.F), s) + ca.mtimes(ca.DM(self.G_y), y) + ca.DM(self.G_u) * u_prev
        s_new = ca.if_else(first, s0, s1)
        x_hat = ca.mtimes(ca.DM(self.H), s_new) + ca.mtimes(ca.DM(self.J), y)
        return s_new, x_hat


# --------------------------------------------------------------------------- helpers
def _select(n: int) -> dict[str, Any]:
    """Row indices of ``x``: joint angle 0, modes 1..n, joint rate n+1, modal rates n+2..2n+1."""
    return {"q_r": 0, "q_f": slice(1, n + 1), "dq_r": n + 1, "dq_f": slice(n + 2, 2 * n + 2)}


def _derivative_estimator(kind: str, model: FsmsModel, sample_time: float, p_strain: Array) -> LinearEstimator:
    """Static/least-squares: ``q̂_f = P ε`` and a backward-Euler dirty derivative for ``dq̂_f``."""
    n = model.n
    tau = 1.0 / model.rig.estimator.derivative_bandwidth
    den = tau + sample_time
    p_y = np.zeros((n, 6))
    p_y[:, 2:5] = p_strain
    eye = np.eye(n)
    f = np.block([[np.zeros((n, n)), np.zeros((n, n))], [-eye / den, (tau / den) * eye]])
    g_y = np.vstack([p_y, p_y / den])
    sel = _select(n)
    h = np.zeros((2 * n + 2, 2 * n))
    h[sel["q_f"], :n] = eye
    h[sel["dq_f"], n:] = eye
    j = np.zeros((2 * n + 2, 6))
    j[sel["q_r"], 0] = 1.0
    j[sel["dq_r"], 1] = 1.0
    g0 = np.vstack([p_y, np.zeros((n, 6))])
    labels = tuple(f"{s}_hat" for s in state_names(n)[1 : n + 1]) + tuple(
        f"d{s}_filt" for s in state_names(n)[1 : n + 1]
    )
    return LinearEstimator(kind, n, sample_time, f, g_y, np.zeros(2 * n), h, j, g0, labels,
                           {"strain_to_modes": p_strain, "derivative_time_constant_s": tau})


def static_estimator(model: FsmsModel, sensors: SensorSuite, sample_time: float,
                     q_r0: float = 0.0) -> LinearEstimator:
    """The paper's static estimator: one gauge's strain proportional to ``q_f1`` (n = 1 only)."""
    if model.n != 1:
        raise InputError(f"estimator = 'static' with {model.n} modes: expected 1 mode (the paper's estimator)")
    g = model.rig.estimator.static_gauge - 1
    c = sensors.strain_matrix[g, 0]
    p = np.zeros((1, 3))
    p[0, g] = 1.0 / c
    return _derivative_estimator("static", model, sample_time, p)


def least_squares_estimator(model: FsmsModel, sensors: SensorSuite, sample_time: float,
                            q_r0: float = 0.0) -> LinearEstimator:
    """Least squares ``q̂_f = C_ε^+ ε`` from the three gauges (``n <= 3``, full column rank)."""
    c = sensors.strain_matrix
    if model.n > c.shape[0]:
        raise InputError(
            f"estimator = 'least-squares' with {model.n} modes: expected at most {c.shape[0]} modes "
            "(one per strain gauge); use 'kalman'"
        )
    s = np.linalg.svd(c, compute_uv=False)
    if s[-1] <= 1e-9 * s[0]:
        raise InputError("estimator = 'least-squares': the gauges cannot separate these modes (rank-deficient)")
    return _derivative_estimator("least-squares", model, sample_time, np.linalg.pinv(c))


def _accel_jacobians(model: FsmsModel, q_r0: float) -> tuple[Array, Array, Array]:
    """``A``, ``B`` (joint acceleration) and ``B_F`` (tip force) of the design model at ``q_r0``."""
    x = ca.SX.sym("x", 2 * model.n + 2)
    u = ca.SX.sym("u", 2)
    dx = model.f_accel_dynamics(x, u)
    jac = ca.Function("accel_jacobians", [x, u], [ca.jacobian(dx, x), ca.jacobian(dx, u)])
    a, b = jac(equilibrium(model.n, q_r0), np.zeros(2))
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a, b[:, 0], b[:, 1]


def kalman_model(model: FsmsModel, sensors: SensorSuite, q_r0: float = 0.0) -> LinearModel:
    """Continuous augmented model ``[x; ζ]`` of the design model and the whole sensor chain.

    ``ζ`` are the chain's states (:meth:`~fsms_design.sensors.SensorSuite.chain_model`): the
    conditioning (:data:`~fsms_design.sensors.ANALOG_STATES`) and, for a sampled suite, the
    anti-alias filters, so the filter knows the lag the converters see.

    Returns
    -------
    LinearModel
        ``kind = "sensed"``; states ``x`` (:func:`~fsms_design.model.state_names`) and the
        chain's states; inputs the known
        joint acceleration ``ddq_r``, the tip force ``F_tip`` and ``a_chain``, an acceleration
        seen by the accelerometer chain alone; outputs the channels
        (:data:`~fsms_design.sensors.CHANNELS`) in engineering units, ``D = 0``.  The process
        noise enters through all three inputs (an error of the joint acceleration, a tip
        force, the chain's own input): its ``G`` is ``B``.
    """
    n = model.n
    a, b, b_f = _accel_jacobians(model, q_r0)
    a_z, e_x, e_a, c_x, c_z = sensors.chain_model()
    tip = model.tip
    acc_x = tip @ a[n + 2 :]  # tip acceleration a_tip = acc_x x + acc_u u + acc_f F
    acc_u = float(tip @ b[n + 2 :])
    acc_f = float(tip @ b_f[n + 2 :])
    nx, nz = 2 * n + 2, sensors.n_chain
    big_a = np.block([[a, np.zeros((nx, nz))], [e_x + np.outer(e_a, acc_x), a_z]])
    big_b = np.column_stack([np.r_[b, e_a * acc_u], np.r_[b_f, e_a * acc_f], np.r_[np.zeros(nx), e_a]])
    c = np.hstack([c_x, c_z])
    names, units = chain_labels(sensors)
    return LinearModel(
        kind="sensed", q_r0=float(q_r0), n=n, A=big_a, B=big_b, C=c, D=np.zeros((c.shape[0], 3)),
        states=(*state_names(n), *names), inputs=("ddq_r", "F_tip", "a_chain"), outputs=CHANNELS,
        state_units=(*state_units(n), *units), input_units=("rad/s^2", "N", "m/s^2"),
        output_units=CHANNEL_UNITS,
    )


def chain_labels(sensors: SensorSuite) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names and units of the sensor chain's states (conditioning, then anti-alias filters)."""
    aa_units = tuple(CHANNEL_UNITS[c] for c in sensors.antialias_channel)
    return (*ANALOG_STATES, *sensors.antialias_names), (*ANALOG_UNITS, *aa_units)


def process_variances(model: FsmsModel) -> Array:
    """Variances per sample of the Kalman process noise inputs (columns of ``G``)."""
    est = model.rig.estimator
    return np.array([est.accel_process_noise, est.force_process_noise, est.chain_process_noise]) ** 2


def kalman_estimator(model: FsmsModel, sensors: SensorSuite, sample_time: float,
                     q_r0: float = 0.0) -> LinearEstimator:
    """Steady-state Kalman filter with the known acceleration input and all six channels.

    The process noise is piecewise constant per sample (rms ``estimator.accel_process_noise``
    on the joint acceleration, ``estimator.force_process_noise`` on the tip force,
    ``estimator.chain_process_noise`` on the accelerometer chain's input: without it the
    chain's slow 0.1 Hz states would be trusted blindly, their errors would decay only at
    that rate and bias the joint and beam estimates for seconds); the
    measurement noise is each channel's noise plus quantisation (``LSB^2/12``).  The a-priori
    covariance solves the DARE; the filter runs in current-estimate form
    ``s_k = (I − L C)(Φ s_{k−1} + Γ u_{k−1}) + L y_k``.

    Raises
    ------
    DesignError
        If the DARE has no stabilising solution or the filter is not stable.
    """
    n = model.n
    m = kalman_model(model, sensors, q_r0)
    # the known input, then the process noise on each input (G = B)
    phi, gam, _ = zoh(m.A, np.column_stack([m.input_column("ddq_r"), m.B]), sample_time)
    gamma_u, gamma_w = gam[:, 0], gam[:, 1:]
    q = gamma_w @ np.diag(process_variances(model)) @ gamma_w.T
    q = 0.5 * (q + q.T)
    r = np.diag(sensors.measurement_variance)
    c = m.C
    # Solved with whitened measurements (C / sigma, unit covariance): the same P, but the Schur
    # method stays accurate when the channels' variances span many decades (quiet sensors and
    # fine converters give 1e-21 against 1e-13; unwhitened, the "stable" filter had rho = 980).
    sigma = np.sqrt(sensors.measurement_variance)
    try:
        p = solve_dare(phi.T, (c / sigma[:, None]).T, q)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"Kalman filter: the Riccati equation has no stabilising solution ({exc})") from None
    if not np.all(np.isfinite(p)):
        raise DesignError("Kalman filter: the Riccati solution is not finite")
    s_mat = c @ p @ c.T + r
    gain = np.linalg.solve(s_mat.T, (p @ c.T).T).T
    i_lc = np.eye(phi.shape[0]) - gain @ c
    f = i_lc @ phi
    rho = float(np.max(np.abs(np.linalg.eigvals(f))))
    if not rho < 1.0:
        raise DesignError(f"Kalman filter: unstable estimator (spectral radius {rho:.6g} >= 1)")
    nx = 2 * n + 2
    h = np.hstack([np.eye(nx), np.zeros((nx, sensors.n_chain))])
    g0 = _kalman_initial(model, sensors)
    labels = tuple(f"{s}_hat" for s in (*state_names(n), *chain_labels(sensors)[0]))
    info = {"gain": gain, "covariance": p, "spectral_radius": rho, "process_noise": q,
            "measurement_noise": r}
    return LinearEstimator("kalman", n, sample_time, f, gain, i_lc @ gamma_u, h,
                           np.zeros((nx, 6)), g0, labels, info)


def _kalman_initial(model: FsmsModel, sensors: SensorSuite) -> Array:
    """``G_0``: start at the first reading, modes by minimum-norm least squares, rates from the tach."""
    n = model.n
    nx = 2 * n + 2
    g0 = np.zeros((nx + sensors.n_chain, 6))
    sel = _select(n)
    g0[sel["q_r"], 0] = 1.0
    g0[sel["q_f"], 2:5] = np.linalg.pinv(sensors.strain_matrix)
    g0[sel["dq_r"], 1] = 1.0
    g0[nx + 0, 1] = 1.0  # tach filter settled at the reading
    g0[nx + 1 : nx + 4, 2:5] = np.eye(3)  # strain filters settled at the readings
    g0[nx + 6, 5] = 1.0  # accelerometer chain output
    first = nx + sensors.n_analog
    for j, ch in enumerate(sensors.antialias_channel):  # every anti-alias stage settled at its channel's reading
        g0[first + j, ch] = 1.0
    return g0


Builder = Callable[[FsmsModel, SensorSuite, float, float], LinearEstimator]
BUILDERS: dict[str, Builder] = {
    "static": static_estimator,
    "least-squares": least_squares_estimator,
    "kalman": kalman_estimator,
}


def build_estimator(kind: str, model: FsmsModel, sensors: SensorSuite, sample_time: float,
                    q_r0: float = 0.0) -> LinearEstimator:
    """Build the estimator ``kind`` (one of :data:`ESTIMATORS`)."""
    if kind not in BUILDERS:
        raise InputError(f"estimator = {kind!r}: expected one of {list(ESTIMATORS)}")
    return BUILDERS[kind](model, sensors, sample_time, q_r0)


@lru_cache(maxsize=32)
def loop_estimator(kind: str, model: FsmsModel, sample_time: float, servo_sample_time: float,
                   q_r0: float = 0.0) -> LinearEstimator:
    """The estimator of a sampled loop: :func:`build_estimator` on the design model's sampled sensor suite.

    Cached (the estimators are immutable): the realistic loop and the loop prediction of the
    same design, rate and angle share one Riccati solve (a few ms for a Kalman filter with the
    anti-alias states) instead of one per run.
    """
    sensors = SensorSuite(model, float(sample_time), float(servo_sample_time))
    return build_estimator(kind, model, sensors, float(sample_time), float(q_r0))
