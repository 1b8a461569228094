"""The exact linear prediction of the whole sampled loop: truth plant, motor, servo, sensors, estimator, law.

The realistic loop is a sampled-data system.  Linearised at rest at the joint angle
``q_r0`` — with the converters' quantisation, the noise, every saturation and the Coulomb
friction left out (they set a floor and a threshold, not the small-signal dynamics) — it
is linear and periodic with the controller period ``Ts``, so one period is a linear map

    X[k+1] = M X[k],     X = [ξ, s, q_ref, ω_ref, z, u_prev],

with ``ξ = [x_P, i_a, ζ]`` the truth plant (``P`` assumed modes, Eq. 14 linearised with the
joint torque as input), the armature current and the sensor chain (conditioning and
anti-alias filters, :class:`~fsms_design.sensors.SensorSuite`), ``s`` the estimator's state
(designed on ``n <= P`` modes), the reference generator ``(q_ref, ω_ref)``, the PID
integrator ``z`` and the acceleration demand of the previous sample.  ``M`` is built
exactly, in the order the controller acts within a sample (the simulator's order):

1. the converters sample the six channels, ``y = C ξ``;
2. the estimator updates, ``s⁺ = F s + G_y y + G_u u_prev``, ``x̂ = H s⁺ + J y``;
3. the law asks ``a = −K x̂``;
4. for each of the ``m`` servo samples inside ``Ts`` (``m = 1`` unless ``servo.sample_time``
   divides ``Ts``): the PID voltage from the potentiometer and tachometer readings (the
   first from step 1, later ones read again through the same filters), held by the DA
   converter while the continuous plant evolves exactly, ``ξ ← Φ ξ + Γ V`` with
   ``(Φ, Γ)`` the zero-order-hold discretisation over the servo sample
   (:func:`~fsms_design.numerics.zoh`); the reference generator and the integrator advance.

The eigenvalues ``z`` of ``M`` are the loop's poles; each is mapped to continuous time,
``λ = ln z / Ts``.  Beam modes of the plant are recognised by the one rule of
the workbench (:func:`~fsms_design.modal.beam_modes`: modal participation in the locked
coordinates of the *truth plant*), and a beam mode above the Nyquist frequency is
reported on the branch of ``ln z`` its eigenvector's own rate says (the samples alias, the
mode does not).  Which beam modes the design knows
(``k <= n``) and which are unmodelled is reported with each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .controller import ServoGains
from .errors import InputError
from .estimator import LinearEstimator
from .frozen import FrozenMap, readonly
from .io import finite_jsonable
from .linearize import LinearModel
from .modal import beam_modes
from .model import FsmsModel, state_names, state_units
from .numerics import zoh
from .sensors import CHANNELS, SensorSuite
from .status import Status, Verdict

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


# --------------------------------------------------------------------------- continuous plant
def _mechanics_and_motor(plant: FsmsModel, q_r0: float) -> Array:
    """``d[x, i_a]/dt`` at rest at ``q_r0``: Eq. 14 with ``τ = n_m K_t i_a``, and the armature (no input)."""
    n = plant.n
    rig = plant.rig
    mot = rig.motor
    nx = 2 * n + 2
    mc = plant.coupling * math.cos(q_r0)
    mass = np.zeros((n + 1, n + 1))
    mass[0, 0] = plant.M_rr
    mass[0, 1:] = mass[1:, 0] = mc * plant.tip
    mass[1:, 1:] = plant.M_ff_locked
    minv = np.linalg.inv(mass)
    # ddq = minv @ (force rows): stiffness, damping and the torque column.
    k_full = np.zeros((n + 1, n + 1))
    k_full[1:, 1:] = plant.K_ff
    b_full = np.zeros((n + 1, n + 1))
    b_full[0, 0] = rig.link.viscous_friction
    b_full[1:, 1:] = plant.B_f
    a = np.zeros((nx + 1, nx + 1))
    a[: n + 1, n + 1 : nx] = np.eye(n + 1)
    a[n + 1 : nx, : n + 1] = -minv @ k_full
    a[n + 1 : nx, n + 1 : nx] = -minv @ b_full
    a[n + 1 : nx, nx] = minv[:, 0] * mot.gear_ratio * mot.torque_constant
    a[nx, n + 1] = -mot.back_emf_constant * mot.gear_ratio / mot.inductance
    a[nx, nx] = -mot.resistance / mot.inductance
    return a


def plant_chain_model(plant: FsmsModel, sensors: SensorSuite, q_r0: float = 0.0) -> LinearModel:
    """The truth plant, its motor and its sensor chain, linearised at rest at ``q_r0``.

    States ``ξ = [q_r, q_f1..q_fP, dq_r, dq_f1..dq_fP, i_a, chain]``, input the motor voltage
    ``V``, outputs the six channels in engineering units as the AD converter sees them.  The
    mechanics are Eq. 14 at rest (the velocity terms are quadratic and drop out):
    ``M(q_r0) ddq = [τ − B_r dq_r, −B_f dq_f − K_ff q_f]`` with ``τ = n_m K_t i_a``; the armature
    ``L_a di/dt = V − R_a i_a − K_e n_m dq_r``.  Coulomb friction is left out (at rest it is
    a threshold, not a slope).

    Parameters
    ----------
    plant
        The truth plant's model (``P`` modes).
    sensors
        Its sensor suite (built on ``plant``, with the loop's sample times).
    q_r0
        Joint angle of the operating point [rad].

    Returns
    -------
    LinearModel
        Kind ``"plant-chain"``: continuous-time ``(A, B, C, D)`` from the voltage ``V`` to the
        channels ``pot``, ``tach``, ``strain_1..3``, ``accel``.
    """
    n = plant.n
    mot = plant.rig.motor
    nx = 2 * n + 2
    a_mech = _mechanics_and_motor(plant, q_r0)
    a_ch, e_x, e_a, c_x, c_ch = sensors.chain_model()
    acc_row = np.r_[np.zeros(n + 2), plant.tip] @ a_mech[:nx]  # tip acceleration over [x, i_a]
    n_ch = a_ch.shape[0]
    size = nx + 1 + n_ch
    a = np.zeros((size, size))
    a[: nx + 1, : nx + 1] = a_mech
    a[nx + 1 :, :nx] = e_x
    a[nx + 1 :, : nx + 1] += np.outer(e_a, acc_row)
    a[nx + 1 :, nx + 1 :] = a_ch
    b = np.zeros((size, 1))
    b[nx, 0] = 1.0 / mot.inductance
    c = np.hstack([c_x, np.zeros((len(CHANNELS), 1)), c_ch])
    chain_names = (*("f_tach", "f_strain_1", "f_strain_2", "f_strain_3", "z_acc_1", "z_acc_2", "z_acc_3"),
                   *sensors.antialias_names)
    states = (*state_names(n), "i_a", *chain_names)
    units = (*state_units(n), "A", *("",) * n_ch)
    return LinearModel(kind="plant-chain", q_r0=float(q_r0), n=n, A=a, B=b, C=c, D=np.zeros((len(CHANNELS), 1)),
                       states=states, inputs=("V",), outputs=CHANNELS, state_units=units, input_units=("V",),
                       output_units=("rad", "rad/s", "1", "1", "1", "m"))


# --------------------------------------------------------------------------- one period
@dataclass(frozen=True)
class LoopParts:
    """Everything the one-period map is made of (all built by the caller).

    Attributes
    ----------
    plant_chain
        :func:`plant_chain_model` of the truth plant.
    estimator
        The estimator (designed on the design model).
    servo
        The PID gains in use.
    gain
        The law's ``K`` (``a = −K x̂``), ``(2n+2,)``.
    sample_time, servo_sample_time
        ``Ts`` and the servo's sample time ``Ts/m`` [s].
    """

    plant_chain: LinearModel
    estimator: LinearEstimator
    servo: ServoGains
    gain: Array
    sample_time: float
    servo_sample_time: float

    @property
    def servo_steps(self) -> int:
        """``m``: servo samples per controller sample."""
        return max(1, round(self.sample_time / self.servo_sample_time))


def loop_labels(parts: LoopParts) -> tuple[str, ...]:
    """Names of the loop state ``X`` (the order of :func:`one_period_map`).

    Parameters
    ----------
    parts : LoopParts
        The loop.

    Returns
    -------
    tuple of str
        Plant and chain states, estimator states, ``q_ref``, ``w_ref``, ``z_int``, ``u_prev``.
    """
    return (*parts.plant_chain.states, *parts.estimator.state_labels, "q_ref", "w_ref", "z_int", "u_prev")


def one_period_map(parts: LoopParts) -> Array:
    """The matrix ``M`` of ``X[k+1] = M X[k]`` over one controller period (module docstring).

    Every signal is written as a row over ``X``; the servo's samples are composed in order.

    Parameters
    ----------
    parts : LoopParts
        The plant with its sensor chain, the estimator, the servo gains, the law's ``K`` and
        the sample times.

    Returns
    -------
    ndarray, shape (N, N)
        ``M``, with ``N`` the length of :func:`loop_labels`.
    """
    pc, est, sv = parts.plant_chain, parts.estimator, parts.servo
    n_xi, n_s = pc.A.shape[0], est.n_states
    size = n_xi + n_s + 4
    eye = np.eye(size)
    xi, s = eye[:n_xi], eye[n_xi : n_xi + n_s]
    q, w, z, u_prev = (eye[n_xi + n_s + j] for j in range(4))
    y = pc.C @ xi
    s_new = est.F @ s + est.G_y @ y + np.outer(est.G_u, u_prev)
    x_hat = est.H @ s_new + est.J @ y
    a = -np.asarray(parts.gain, float) @ x_hat
    h = parts.servo_sample_time
    phi, gam, _ = zoh(pc.A, pc.B, h)
    for j in range(parts.servo_steps):
        pot, tach = (y[0], y[1]) if j == 0 else (pc.C[0] @ xi, pc.C[1] @ xi)
        err = q - pot
        volts = sv.kp * err + z + sv.kd * (w - tach) + sv.kv * (w + 0.5 * h * a) + sv.ka * a
        xi = phi @ xi + np.outer(gam[:, 0], volts)
        z = z + h * sv.ki * err  # the anti-windup term vanishes while V is not saturated
        q, w = q + h * w + 0.5 * h * h * a, w + h * a
    return np.vstack([xi, s_new, q, w, z, a])


# --------------------------------------------------------------------------- modes
@dataclass(frozen=True)
class BeamMode:
    """One beam mode of the truth plant in the closed loop.

    Attributes
    ----------
    index
        Mode number of the plant (1 = first), by ascending open-loop frequency.
    designed
        Whether the design model knows it (``index <= n``).
    frequency_rad_s, damping_ratio
        ``|λ|`` and ``−Re λ/|λ|`` of its continuous-time equivalent.
    open_loop_rad_s
        Its locked-joint frequency [rad/s] (the branch ``ln z`` is unwrapped to).
    aliased
        Whether it lies above the Nyquist frequency ``π/Ts`` of the controller.
    eigenvalue
        Its eigenvalue ``z`` of the one-period map (upper half plane).
    share
        The beam's participation in its eigenvalue [1] (:func:`~fsms_design.modal.beam_participation`).
    """

    index: int
    designed: bool
    frequency_rad_s: float
    damping_ratio: float
    open_loop_rad_s: float
    aliased: bool
    share: float
    eigenvalue: complex

    def to_json(self) -> dict[str, Any]:
        """Plain values.

        Returns
        -------
        dict
            ``mode``, ``designed``, ``frequency_rad_s``, ``damping_ratio``, ``open_loop_rad_s``,
            ``aliased``, ``participation`` and ``z`` as ``[re, im]``.
        """
        return {"mode": self.index, "designed": self.designed, "frequency_rad_s": self.frequency_rad_s,
                "damping_ratio": self.damping_ratio, "open_loop_rad_s": self.open_loop_rad_s,
                "aliased": self.aliased, "participation": self.share,
                "z": [float(self.eigenvalue.real), float(self.eigenvalue.imag)]}


# --------------------------------------------------------------------------- result
@dataclass(frozen=True)
class LoopPrediction:
    """The linear prediction of a sampled closed loop.

    Attributes
    ----------
    modes
        One :class:`BeamMode` per plant mode, ascending.
    other_poles
        The loop's remaining eigenvalues as continuous-time ``λ = ln z / Ts`` (joint, servo,
        motor, filters, estimator) [1/s].
    spectral_radius
        ``max |z|`` over every eigenvalue of ``M``: below 1 for a stable loop.
    sample_time, plant_modes, design_modes
        ``Ts`` [s], ``P`` and ``n``.
    matrix
        The one-period map ``M`` as a discrete :class:`~fsms_design.linearize.LinearModel`.
    """

    modes: tuple[BeamMode, ...]
    other_poles: CArray
    spectral_radius: float
    sample_time: float
    plant_modes: int
    design_modes: int
    matrix: LinearModel
    info: FrozenMap = field(default_factory=FrozenMap)

    def __post_init__(self) -> None:
        object.__setattr__(self, "other_poles", readonly(self.other_poles, complex))

    def __repr__(self) -> str:  # one line (the dataclass's prints the one-period map)
        return (f"LoopPrediction(plant_modes={self.plant_modes}, design_modes={self.design_modes}, "
                f"stable={self.stable}, least_damped_zeta={self.least_damped_zeta:.4g}, Ts={self.sample_time:g} s)")

    @property
    def stable(self) -> bool:
        """Whether every eigenvalue of the one-period map lies inside the unit circle."""
        return self.spectral_radius < 1.0

    @property
    def least_damped_zeta(self) -> float:
        """Smallest damping ratio over the plant's beam modes (NaN if none was identified)."""
        return min((m.damping_ratio for m in self.modes), default=math.nan)

    @property
    def design_zeta(self) -> float:
        """Smallest damping ratio over the beam modes the design knows (NaN if none was identified: a loop
        so far from the plant's modes, e.g. with absurd gains, that no eigenvalue is a designed beam mode)."""
        return min((m.damping_ratio for m in self.modes if m.designed), default=math.nan)

    def verdict(self, target: float | None = None) -> Verdict:
        """``ok``, ``target-missed``, ``spillover-unstable``, ``unstable`` or ``failed`` (no designed beam mode
        identified), with the numbers.

        Parameters
        ----------
        target : float, optional
            The design's damping target: the design modes must reach 0.99 of it.

        Returns
        -------
        Verdict
            ``unstable`` (or ``spillover-unstable`` when only unmodelled modes are), else
            ``target-missed``, else ``ok``; its numbers are the spectral radius and the
            least-damped ratios.
        """
        nums = {"spectral_radius": self.spectral_radius, "least_damped_zeta": self.least_damped_zeta,
                "design_zeta": self.design_zeta}
        bad = [m for m in self.modes if m.damping_ratio <= 0.0]
        if not self.stable or bad:
            if bad and all(not m.designed for m in bad) and self.design_zeta > 0.0:
                names = ", ".join(f"mode {m.index} (zeta {m.damping_ratio:.3g})" for m in bad)
                return Verdict(Status.SPILLOVER_UNSTABLE, f"unmodelled {names} unstable", nums)
            return Verdict(Status.UNSTABLE, f"loop unstable: spectral radius {self.spectral_radius:.6g}", nums)
        if not math.isfinite(self.design_zeta):
            return Verdict(Status.FAILED, "no eigenvalue of the loop is a designed beam mode (its poles are not the "
                                          "beam's): the prediction has nothing to judge", nums)
        if target is not None and self.design_zeta < 0.99 * target:
            return Verdict(Status.TARGET_MISSED, f"design modes reach zeta {self.design_zeta:.3g} < target "
                                                 f"{target:g}", nums)
        return Verdict(Status.OK, "", nums)

    def to_json(self, target: float | None = None) -> dict[str, Any]:
        """The ``loop --json`` object.

        Parameters
        ----------
        target : float, optional
            The damping target the verdict is judged against.

        Returns
        -------
        dict
            Sample time, plant and design mode counts, stability, spectral radius, the
            least-damped ratios, one entry per beam mode, the other poles, the verdict, ``info``.
        """
        def pole(z: complex) -> list[float]:
            return [float(z.real), float(z.imag)]

        return finite_jsonable({"sample_time_s": self.sample_time, "plant_modes": self.plant_modes,
                "design_modes": self.design_modes, "stable": self.stable,
                "spectral_radius": self.spectral_radius, "least_damped_zeta": self.least_damped_zeta,
                "design_zeta": self.design_zeta, "modes": [m.to_json() for m in self.modes],
                "other_poles": [pole(p) for p in self.other_poles],
                "verdict": self.verdict(target).to_json(), "info": dict(self.info)})  # NaN (none identified): null


def z_plane_points(pred: LoopPrediction) -> dict[str, CArray]:
    """Every eigenvalue ``z`` of the one-period map, sorted into the design's beam modes, the unmodelled
    ones and the loop's other poles (both halves of the plane).

    Each beam mode (and its conjugate) takes the nearest unused eigenvalue of ``M`` to its
    :attr:`BeamMode.eigenvalue`, so the three sets together are exactly the spectrum of ``M``.

    Parameters
    ----------
    pred : LoopPrediction
        A prediction (:func:`predict`).

    Returns
    -------
    dict
        ``"design"``, ``"unmodelled"`` and ``"other"`` -> complex arrays.
    """
    eigs = np.linalg.eigvals(pred.matrix.A)
    free = list(range(eigs.size))
    sets: dict[str, list[complex]] = {"design": [], "unmodelled": [], "other": []}
    for m in pred.modes:
        for target in (m.eigenvalue, m.eigenvalue.conjugate()):
            j = min(free, key=lambda i: abs(eigs[i] - target))
            free.remove(j)
            sets["design" if m.designed else "unmodelled"].append(complex(eigs[j]))
    sets["other"] = [complex(eigs[i]) for i in free]
    return {k: np.array(v, complex) for k, v in sets.items()}


def predict_parts(parts: LoopParts, plant: FsmsModel, design_modes: int) -> LoopPrediction:
    """Build ``M``, find its eigenvalues and name the beam modes (:func:`~fsms_design.modal.beam_modes`).

    Parameters
    ----------
    parts : LoopParts
        The loop.
    plant : FsmsModel
        The truth plant (``P`` modes) whose beam modes are named.
    design_modes : int
        ``n``: the plant modes ``1..n`` are the designed ones.

    Returns
    -------
    LoopPrediction
        The prediction (empty ``info``).
    """
    m = one_period_map(parts)
    eigs, vecs = np.linalg.eig(m)
    found = beam_modes(plant, eigs, vecs, sample_time=parts.sample_time)
    return _prediction(found, plant, design_modes, eigs, m, parts.sample_time, loop_labels(parts), {})


def _prediction(found: Any, plant: FsmsModel, design_modes: int, eigs: CArray, m: Array, ts: float,
                labels: tuple[str, ...], info: dict[str, Any]) -> LoopPrediction:
    """The :class:`LoopPrediction` of a one-period map ``m`` whose beam modes ``found`` identified."""
    omega = plant.locked_modes[0]
    modes = []
    for k in range(plant.n):
        j = found.locked_mode[k]
        lam = complex(found.eigenvalues[k])
        modes.append(BeamMode(j + 1, j < design_modes, float(found.frequencies_rad_s[k]),
                              float(found.damping_ratios[k]), float(omega[j]), bool(omega[j] > math.pi / ts),
                              float(found.participation[k]), complex(np.exp(lam * ts))))
    mat = LinearModel(kind="loop", q_r0=0.0, n=plant.n, A=m, B=np.zeros((m.shape[0], 0)),
                      C=np.zeros((0, m.shape[0])), D=np.zeros((0, 0)), states=labels, inputs=(), outputs=(),
                      state_units=("",) * len(labels), input_units=(), output_units=(), sample_time=ts)
    other = found.other[found.other.imag >= 0]
    return LoopPrediction(tuple(sorted(modes, key=lambda md: md.index)), other, float(np.max(np.abs(eigs))), ts,
                          plant.n, design_modes, mat, FrozenMap(info))


def law_gain(law: Any, q_r0: float = 0.0) -> Array:
    """The law's linearisation ``K`` at rest at ``q_r0`` (``a = −K x̂``).

    Linear laws give their ``K``; Eq. 28 its exact linearisation; an MPC controller the
    unconstrained LQR of its weights (exact while no limit is active).

    Parameters
    ----------
    law : VibrationLaw
        A law with a ``linear_gain(q_r0)`` method.
    q_r0 : float, optional
        Joint angle of the operating point [rad].

    Returns
    -------
    ndarray, shape (2n+2,)
        The gain row.

    Raises
    ------
    InputError
        A law without a linearisation (``linear_gain``).
    """
    gain = getattr(law, "linear_gain", None)
    if not callable(gain):
        raise InputError(f"law {getattr(law, 'name', type(law).__name__)!r}: expected a law with a linearisation "
                         "(linear_gain) for the loop prediction")
    return np.asarray(gain(q_r0), float).ravel()


def predict(spec: Any) -> LoopPrediction:
    """The exact linear prediction of the loop a :class:`~fsms_design.sim.SimulationSpec` describes.

    The realistic loop (:func:`one_period_map`, the truth plant of ``spec.plant_modes``) or, for
    ``spec.ideal``, the ideal loop: the joint acceleration imposed, ``x̂ = Π x``
    (:attr:`~fsms_design.sim.SimulationSpec.ideal_sensing`), continuous in time when the law
    is evaluated continuously (``spec.continuous`` and a CasADi law), else the demand held over
    each sample.  Quantisation, noise, saturations and Coulomb friction are left out.

    Parameters
    ----------
    spec : SimulationSpec
        The loop: design model, law, estimator, sample time, truth-plant order, joint angle and
        the servo's gains (``spec.servo``, default :func:`~fsms_design.controller.design_servo`'s).

    Returns
    -------
    LoopPrediction
        Per beam mode of the truth plant its frequency and damping ratio, the other poles,
        stability; ``info`` names the loop and the truth plant.

    Raises
    ------
    InputError
        A law without a linearisation (:func:`law_gain`).
    """
    k = law_gain(spec.law, spec.q_r0)
    info = {"truth_plant": spec.plant_order.to_json(), "q_r0": float(spec.q_r0), "loop": "ideal" if spec.ideal
            else "realistic"}
    if spec.ideal:
        return _predict_ideal(spec, k, info)
    from .controller import design_servo
    from .estimator import loop_estimator
    from .sim import servo_rate

    model, plant, ts = spec.model, spec.plant_model, float(spec.sample_time)
    ts_servo, _ = servo_rate(model, ts)
    est = loop_estimator(spec.estimator, model, ts, ts_servo, float(spec.q_r0))
    servo = spec.servo if spec.servo is not None else design_servo(model, ts_servo)
    parts = LoopParts(plant_chain_model(plant, SensorSuite(plant, ts, ts_servo), spec.q_r0), est, servo, k, ts,
                      ts_servo)
    pred = predict_parts(parts, plant, model.n)
    info.update(estimator=spec.estimator, servo_sample_time_s=ts_servo)
    if spec.servo is not None:
        info["servo"] = spec.servo.to_json()
    return replace(pred, info=FrozenMap(info))


def _predict_ideal(spec: Any, k: Array, info: dict[str, Any]) -> LoopPrediction:
    """The ideal loop: ``A − B K Π`` of the plant's design linearisation (continuous or held over ``Ts``)."""
    from .controller import is_symbolic
    from .linearize import linearize

    plant, ts = spec.plant_model, float(spec.sample_time)
    lin = linearize(plant, spec.q_r0, "design")
    kp = k @ spec.ideal_sensing
    continuous = bool(spec.continuous and is_symbolic(spec.law) and spec.backend != "python")
    if continuous:
        m = sla.expm((lin.A - lin.B @ kp[None, :]) * ts)  # the same eigenvectors, z = e^{λ Ts}
    else:
        phi, gam, _ = zoh(lin.A, lin.B, ts)
        m = phi - gam @ kp[None, :]
    eigs, vecs = np.linalg.eig(m)
    found = beam_modes(plant, eigs, vecs, sample_time=ts)
    info["loop"] = "ideal, continuous" if continuous else "ideal, demand held over Ts"
    return _prediction(found, plant, spec.model.n, eigs, m, ts, tuple(lin.states), info)


def predict_loop(model: FsmsModel, gain: Any, *, plant_modes: int | None = None, estimator: str = "kalman",
                 sample_time: float | None = None, q_r0: float = 0.0, ideal: bool = False,
                 servo: ServoGains | None = None) -> LoopPrediction:
    """The exact linear prediction of the loop of a gain row ``K`` (see :func:`predict`).

    Parameters
    ----------
    model : FsmsModel
        The design model (``n`` modes: what the estimator and the law know).
    gain : array_like, shape (2n+2,)
        The law's ``K`` (``a = −K x̂``), e.g. ``DesignResult.K``.
    plant_modes : int, optional
        ``P`` of the truth plant (default :func:`~fsms_design.plant.truth_plant_modes`).
    estimator : str, optional
        One of :data:`~fsms_design.estimator.ESTIMATORS`.
    sample_time : float, optional
        Controller sample time [s] (default ``control.sample_time``).
    q_r0 : float, optional
        Joint angle of the operating point [rad].
    ideal : bool, optional
        The ideal loop (perfect servo, ideal sensing) instead of the realistic one.
    servo : ServoGains, optional
        The joint servo's PID gains (default :func:`~fsms_design.controller.design_servo`'s).

    Returns
    -------
    LoopPrediction
        Per beam mode of the truth plant its frequency and damping ratio, the other poles,
        stability and the least-damped ratio.

    Examples
    --------
    A one-mode LQR design on the rig's default loop (1 ms, Kalman filter, a truth plant with
    more modes than the design, docs/model.rst item 8):

    >>> from fsms_design.config import load_rig
    >>> from fsms_design.design import tune
    >>> from fsms_design.model import FsmsModel
    >>> model = FsmsModel(load_rig("unitau"), 1)
    >>> pred = predict_loop(model, tune(model, "lqr", 0.05).K)
    >>> pred.stable, pred.plant_modes > model.n, pred.modes[0].designed
    (True, True, True)
    """
    from .controller import LinearLaw
    from .sim import SimulationSpec

    x_ref = np.zeros(2 * model.n + 2)
    x_ref[0] = q_r0
    spec = SimulationSpec(model, LinearLaw(np.asarray(gain, float).ravel(), x_ref), estimator=estimator,
                          sample_time=sample_time, q_r0=q_r0, plant_modes=plant_modes, ideal=ideal,
                          duration=sample_time or model.rig.control.sample_time, servo=servo)
    return predict(spec)
