"""Robustness Monte Carlo: nominal gains on rigs whose parameters are drawn around the nominal ones.

A design is made on the nominal rig; the real rig differs from it.  For each sample the
parameters listed in a spread table (payload, stiffness, damping, motor, ...) are drawn
uniformly within ``±spread`` of their nominal value (relative), the rig is rebuilt with
:meth:`~fsms_design.config.Rig.with_values` (so every sample is validated like a file), and
each design's *nominal* gain row ``K`` is evaluated on it in two linear closed loops:

``ideal servo``
    The design model of the sampled rig (joint acceleration imposed exactly,
    docs/model.rst, conventions) with ``u = ddq_r = −K x``: ``A − B K``.  Only the beam and
    the link enter it (the motor does not).

``servo loop``
    The joint driven by the DC motor through the PID position servo of
    :mod:`fsms_design.controller`, linearised in continuous time (Section 3.2: "a position
    servomechanism with a PID control law").  The servo's gains and feed-forward are
    designed on the *nominal* rig (:func:`~fsms_design.controller.design_servo`), the plant
    is the sampled one, so motor errors show as tracking errors of the joint demand.
    State ``X = [x, i_a, z, q_ref, ω_ref]`` (mechanics, armature current, PID integrator,
    reference generator)::

        M(q_r0) ddq + B dq + K q = [τ, 0],   τ = n_m K_t i_a                     (Eq. 14, linearised)
        L_a di_a/dt = V − R_a i_a − K_e n_m dq_r
        V = K_p (q_ref − q_r) + z + K_d (ω_ref − dq_r) + k_v ω_ref + k_a a_ref
        dz/dt = K_i (q_ref − q_r),   dq_ref/dt = ω_ref,   dω_ref/dt = a_ref = −K (x − x_0)

    It leaves out what is not linear or not continuous: sampling (the servo's ``Ts``
    enters only through its bandwidth cap), quantisation, sensor noise, the estimator
    (``x̂ = x``), saturations and Coulomb friction.

``sampled loop``
    The exact linear prediction of the whole sampled loop (:mod:`fsms_design.prediction`) on
    the sampled rig's *truth plant* (the nominal design's default order ``P``, every beam mode
    the sensors resolve): motor, amplifier, PID servo at its rate, the sensor chains with
    their anti-alias filters, the converters' hold and the estimator — the estimator and the
    servo designed on the *nominal* rig, the plant and the sensors those of the sample.  Its
    least damping ratio is over every beam mode of the plant, modelled or not; quantisation,
    noise, saturations and Coulomb friction are left out.

The *realised damping* is the least damping ratio of the flexible modes of each closed
loop (:func:`fsms_design.modal.beam_modes`: the eigenvalues in which the beam's locked
modal coordinates participate most); the *peak joint angle* is ``max |q_r − q_r0|`` of the
servo loop released from a pluck (a static tip deflection, the rig's ``disturbance.pluck_deflection``).

Samples come from a ``numpy.random.Generator`` passed in, so a batch is reproducible on
its own (a study runs batches as independent cases).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .config import Rig
from .controller import ServoGains, design_servo
from .errors import InputError
from .frozen import readonly
from .linearize import linearize
from .modal import beam_modes
from .model import FsmsModel
from .numerics import pluck_shape

Array = NDArray[np.float64]

#: Default spreads: relative half-widths of the uniform distributions around the nominal values.
#: ``link.mass`` is the payload (the link carries it), ``beam.youngs_modulus`` the stiffness
#: (``EI``), ``beam.damping_ratio`` the open-loop damping (every mode by the same factor), the
#: motor's torque constant (the back-emf constant follows it: equal in SI units by energy
#: balance), armature resistance and rotor inertia.
DEFAULT_SPREADS: Mapping[str, float] = {
    "link.mass": 0.3,
    "beam.youngs_modulus": 0.1,
    "beam.damping_ratio": 0.5,
    "motor.torque_constant": 0.1,
    "motor.resistance": 0.2,
    "motor.rotor_inertia": 0.3,
}
#: Keys that follow another key's factor (``motor.back_emf_constant = K_t`` in SI units).
COUPLED: Mapping[str, str] = {"motor.back_emf_constant": "motor.torque_constant"}
#: Names of the two closed loops of the module docstring.
LOOPS: tuple[str, ...] = ("ideal servo", "servo loop", "sampled loop")


# --------------------------------------------------------------------------- sampling
def _nominal(rig: Rig, key: str) -> Any:
    sec, _, name = key.partition(".")
    try:
        return getattr(getattr(rig, sec), name)
    except AttributeError:
        raise InputError(f"spread key {key!r}: expected SECTION.KEY of a rig value (e.g. 'link.mass')") from None


def check_spreads(rig: Rig, spreads: Mapping[str, float]) -> dict[str, float]:
    """Validated spreads: known numeric rig keys, each a relative half-width in [0, 1)."""
    out = {}
    for key, s in spreads.items():
        v = _nominal(rig, key)
        if not isinstance(v, int | float | tuple) or isinstance(v, bool) or v is None:
            raise InputError(f"spread key {key!r}: the rig value {v!r} is not a number")
        if isinstance(s, bool) or not isinstance(s, int | float) or not math.isfinite(s) or not 0 <= s < 1:
            raise InputError(f"spread {key} = {s!r}: expected a relative half-width in [0, 1)")
        out[str(key)] = float(s)
    return out


def sample_factors(spreads: Mapping[str, float], count: int, rng: np.random.Generator) -> Array:
    """``(count, len(spreads))`` factors ``1 + s U(−1, 1)``, one column per spread key (in order)."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise InputError(f"count = {count!r}: expected an integer >= 1")
    s = np.array(list(spreads.values()), float)
    return 1.0 + s[None, :] * rng.uniform(-1.0, 1.0, size=(count, s.size))


def perturbed_rig(rig: Rig, keys: Sequence[str], factors: Sequence[float]) -> Rig:
    """The rig with each value ``keys[j]`` multiplied by ``factors[j]`` (and its coupled keys)."""
    sections: dict[str, dict[str, Any]] = {}
    factor = dict(zip(keys, (float(f) for f in factors), strict=True))
    for coupled, leader in COUPLED.items():
        if leader in factor and coupled not in factor:
            factor[coupled] = factor[leader]
    for key, f in factor.items():
        v = _nominal(rig, key)
        sec, _, name = key.partition(".")
        new = [float(x) * f for x in v] if isinstance(v, tuple) else float(v) * f
        sections.setdefault(sec, {})[name] = new
    return rig.with_values(**sections)


# --------------------------------------------------------------------------- closed loops
def ideal_servo_matrix(model: FsmsModel, K: Array, q_r0: float = 0.0) -> Array:
    """``A − B K`` of the design model (joint acceleration imposed) [1/s]."""
    lin = linearize(model, q_r0, "design")
    return np.asarray(lin.A) - np.asarray(lin.B) @ np.asarray(K, float).reshape(1, -1)


def servo_loop_matrix(model: FsmsModel, K: Array, servo: ServoGains, q_r0: float = 0.0) -> Array:
    """Closed-loop matrix of the continuous servo loop (module docstring), ``X = [x, i_a, z, q_ref, ω_ref]``.

    Parameters
    ----------
    model
        The true plant (rig and mode count).
    K
        The vibration law's gain row ``(2n+2,)`` (``a_ref = −K (x − x_0)``).
    servo
        PID and feed-forward gains (designed on the nominal rig).
    q_r0
        Operating joint angle [rad].
    """
    n = model.n
    nx = 2 * n + 2
    m = model.rig.motor
    lin = linearize(model, q_r0, "free")
    a_m, b_tau = np.asarray(lin.A), np.asarray(lin.B)[:, 0]
    k = np.asarray(K, float).ravel()
    if k.shape != (nx,):
        raise InputError(f"K of shape {k.shape}: expected ({nx},)")
    i_cur, i_z, i_q, i_w = nx, nx + 1, nx + 2, nx + 3
    size = nx + 4
    a = np.zeros((size, size))
    a[:nx, :nx] = a_m
    a[:nx, i_cur] = b_tau * m.gear_ratio * m.torque_constant
    # voltage as a row over X: V = kp (q_ref - q_r) + z + kd (w_ref - dq_r) + kv w_ref + ka a_ref
    v = np.zeros(size)
    v[0] -= servo.kp
    v[i_q] += servo.kp
    v[i_z] += 1.0
    v[n + 1] -= servo.kd
    v[i_w] += servo.kd + servo.kv
    v[:nx] -= servo.ka * k
    a[i_cur] = v / m.inductance
    a[i_cur, i_cur] -= m.resistance / m.inductance
    a[i_cur, n + 1] -= m.back_emf_constant * m.gear_ratio / m.inductance
    a[i_z, 0] -= servo.ki
    a[i_z, i_q] += servo.ki
    a[i_q, i_w] = 1.0
    a[i_w, :nx] = -k
    return a


def flexible_damping(model: FsmsModel, a_cl: Array) -> tuple[Array, Array]:
    """Damping ratios [1] and natural frequencies [rad/s] of the ``n`` flexible modes of a closed loop.

    The state must start with ``x = [q_r, q_f, dq_r, dq_f]``; the modes are those of
    :func:`fsms_design.modal.beam_modes` (largest participation of the locked modal
    coordinates), in ascending frequency; an overdamped one has ``ζ >= 1``.
    """
    modes = beam_modes(model, *np.linalg.eig(a_cl))
    return modes.damping_ratios, modes.frequencies_rad_s


def peak_response(a_cl: Array, x0: Array, row: Array, duration: float, max_steps: int = 40_000) -> float:
    """``max_t |row · X(t)|`` of ``dX/dt = A X`` from ``x0`` over ``[0, duration]`` (exact transitions).

    The step is 1/40 of the period of the fastest oscillatory eigenvalue (so a sampled
    maximum is within ``1 − cos(π/40) = 0.3 %`` of the true one), at most ``max_steps``
    steps; the transition matrix ``e^{A h}`` and its first 64 powers are formed once and the
    response is propagated in blocks of 64 steps.  Returns ``inf`` if the loop is unstable.
    """
    eigs = np.linalg.eigvals(a_cl)
    if np.max(eigs.real) >= 0.0:
        return math.inf
    osc = eigs[np.abs(eigs.imag) > 1e-9 * max(1.0, float(np.max(np.abs(eigs))))]
    w_max = float(np.max(np.abs(osc))) if osc.size else float(np.max(np.abs(eigs)))
    h = max(2.0 * math.pi / (40.0 * w_max), duration / max_steps)
    block = 64
    step = sla.expm(a_cl * h)
    powers = np.empty((block, *a_cl.shape))
    powers[0] = step
    for j in range(1, block):
        powers[j] = step @ powers[j - 1]
    rows = powers.transpose(0, 2, 1) @ np.asarray(row, float)  # row · P^j for j = 1..block
    x = np.asarray(x0, float)
    peak = abs(float(row @ x))
    for _ in range(math.ceil(duration / (h * block))):
        peak = max(peak, float(np.max(np.abs(rows @ x))))
        x = powers[-1] @ x
    return peak


# --------------------------------------------------------------------------- one sample
def _padded(z: Array, n: int) -> Array:
    """``z`` in ``n`` slots, ``nan`` for the modes not identified."""
    out = np.full(n, math.nan)
    out[: min(n, z.size)] = z[:n]
    return out


def evaluate(model: FsmsModel, K: Array, servo: ServoGains, *, q_r0: float = 0.0, pluck: float | None = None,
             duration: float = 10.0) -> dict[str, Any]:
    """Realised damping (both loops), stability and peak joint angle of one gain row on one plant.

    Returns
    -------
    dict
        ``zeta_ideal``, ``zeta_servo`` [1] (least flexible damping ratio; ``nan`` if the
        loop has no identifiable flexible mode), ``zeta_ideal_modes``, ``zeta_servo_modes``
        (``(n,)``: each beam mode's ratio in ascending frequency, ``nan`` where not identified,
        so that a design is judged on the modes it damps), ``stable_ideal``, ``stable_servo`` (0/1),
        ``peak_joint_rad`` (servo loop, ``inf`` if unstable) after a pluck of ``pluck`` [m]
        (default the rig's ``disturbance.pluck_deflection``).
    """
    n = model.n
    a_i = ideal_servo_matrix(model, K, q_r0)
    a_s = servo_loop_matrix(model, K, servo, q_r0)
    z_i, _ = flexible_damping(model, a_i)
    z_s, _ = flexible_damping(model, a_s)
    d = model.rig.disturbance.pluck_deflection if pluck is None else float(pluck)
    x0 = np.zeros(a_s.shape[0])
    x0[1 : n + 1] = d * pluck_shape(model)
    row = np.zeros(a_s.shape[0])
    row[0] = 1.0
    return {
        "zeta_ideal": float(np.min(z_i)) if z_i.size else math.nan,
        "zeta_servo": float(np.min(z_s)) if z_s.size else math.nan,
        "zeta_ideal_modes": _padded(z_i, n), "zeta_servo_modes": _padded(z_s, n),
        "stable_ideal": float(np.max(np.linalg.eigvals(a_i).real) < 0.0),
        "stable_servo": float(np.max(np.linalg.eigvals(a_s).real) < 0.0),
        "peak_joint_rad": peak_response(a_s, x0, row, duration),
    }


@dataclass(frozen=True)
class LoopPredictor:
    """The sampled-loop prediction of nominal designs on sampled rigs (module docstring, ``sampled loop``).

    The estimator, the servo, ``Ts`` and ``P`` are fixed by the nominal design model once;
    :meth:`__call__` builds the sampled rig's truth plant and sensor chain and the one-period
    map (a few tens of states).

    Attributes
    ----------
    model
        The nominal design model (``n`` modes).
    estimator
        One of :data:`~fsms_design.estimator.ESTIMATORS`.
    """

    model: FsmsModel
    estimator: str = "kalman"

    @cached_property
    def rates(self) -> tuple[float, float]:
        """``Ts`` and the servo's sample time [s]."""
        from .sim import servo_rate

        ts = float(self.model.rig.control.sample_time)
        return ts, servo_rate(self.model, ts)[0]

    @cached_property
    def plant_modes(self) -> int:
        """``P``: the nominal rig's default truth-plant order (:func:`~fsms_design.plant.truth_plant_modes`)."""
        from .plant import truth_plant_modes

        return truth_plant_modes(self.model.rig, self.model.n, self.rates[0]).modes

    @cached_property
    def servo(self) -> ServoGains:
        """The PID gains designed on the nominal rig at the servo's rate."""
        return design_servo(self.model, self.rates[1])

    def __call__(self, rig: Rig, K: Array, q_r0: float = 0.0) -> Any:
        """The :class:`~fsms_design.prediction.LoopPrediction` of gain row ``K`` on the truth plant of ``rig``."""
        from .estimator import loop_estimator
        from .prediction import LoopParts, plant_chain_model, predict_parts
        from .sensors import SensorSuite

        ts, ts_servo = self.rates
        plant = FsmsModel(rig, self.plant_modes)
        est = loop_estimator(self.estimator, self.model, ts, ts_servo, q_r0)  # cached: one design per batch
        parts = LoopParts(plant_chain_model(plant, SensorSuite(plant, ts, ts_servo), q_r0), est, self.servo,
                          np.asarray(K, float).ravel(), ts, ts_servo)
        return predict_parts(parts, plant, self.model.n)


def loop_metrics(pred: Any) -> dict[str, float]:
    """``zeta_loop`` (least ζ over the plant's beam modes), ``zeta_loop_modelled``, ``stable_loop``,
    ``loop_mode`` (the least-damped plant mode) of a loop prediction."""
    j = int(np.argmin([m.damping_ratio for m in pred.modes]))
    return {"zeta_loop": float(pred.least_damped_zeta), "zeta_loop_modelled": float(pred.design_zeta),
            "stable_loop": float(pred.stable), "loop_mode": float(pred.modes[j].index)}


# --------------------------------------------------------------------------- the Monte Carlo
@dataclass(frozen=True)
class MonteCarloResult:
    """Samples of a robustness Monte Carlo (arrays read-only).

    Attributes
    ----------
    keys
        The perturbed rig values (``SECTION.KEY``), the columns of ``factors``.
    factors
        ``(count, len(keys))`` multipliers of the nominal values [1].
    designs
        Design labels, the keys of ``metrics``.
    metrics
        ``design -> metric -> (count,)``: the entries of :func:`evaluate`.
    """

    keys: tuple[str, ...]
    factors: Array
    designs: tuple[str, ...]
    metrics: Mapping[str, Mapping[str, Array]]

    def __post_init__(self) -> None:
        object.__setattr__(self, "factors", readonly(self.factors))
        metrics = {d: {k: readonly(v) for k, v in m.items()} for d, m in self.metrics.items()}
        object.__setattr__(self, "metrics", metrics)

    def to_plain(self) -> dict[str, Any]:
        """Plain data (lists and arrays) for a study case or a JSON file."""
        return {"keys": list(self.keys), "factors": np.array(self.factors),
                "designs": list(self.designs),
                "metrics": {d: {k: np.array(v) for k, v in m.items()} for d, m in self.metrics.items()}}


def monte_carlo(rig: Rig, n: int, designs: Mapping[str, Array], count: int, rng: np.random.Generator, *,
                spreads: Mapping[str, float] | None = None, q_r0: float = 0.0, pluck: float | None = None,
                duration: float = 10.0, estimator: str | None = "kalman") -> MonteCarloResult:
    """Evaluate nominal gain rows on ``count`` rigs drawn around ``rig`` (module docstring).

    Parameters
    ----------
    rig
        The nominal rig; the servo is designed on it at its controller sample time.
    n
        Assumed modes of the plant models (the gains' size is ``2n + 2``).
    designs
        Label -> nominal gain row ``K``.
    count
        Number of samples.
    rng
        The random generator (seeded by the caller).
    spreads
        Key -> relative half-width (default :data:`DEFAULT_SPREADS`).
    q_r0, pluck, duration
        Operating angle [rad], pluck size [m] (default the rig's) and length of the pluck
        response searched for the peak joint angle [s].
    estimator
        The estimator of the ``sampled loop`` (:class:`LoopPredictor`); ``None`` leaves that
        loop out.
    """
    from .sim import servo_rate

    spreads = check_spreads(rig, DEFAULT_SPREADS if spreads is None else spreads)
    keys = tuple(spreads)
    nominal = FsmsModel(rig, n)
    servo = design_servo(nominal, servo_rate(nominal, rig.control.sample_time)[0])
    gains = {lab: np.asarray(k, float).ravel() for lab, k in designs.items()}
    factors = sample_factors(spreads, count, rng)
    metrics: dict[str, dict[str, list[float]]] = {lab: {} for lab in gains}
    predictor = None if estimator is None else LoopPredictor(nominal, estimator)
    for row in factors:
        sampled = perturbed_rig(rig, keys, row)
        model = FsmsModel(sampled, n)
        for lab, k in gains.items():
            vals = evaluate(model, k, servo, q_r0=q_r0, pluck=pluck, duration=duration)
            if predictor is not None:
                vals.update(loop_metrics(predictor(sampled, k, q_r0)))
            for key, val in vals.items():
                metrics[lab].setdefault(key, []).append(val)
    return MonteCarloResult(keys, factors, tuple(gains), {d: {k: np.asarray(v) for k, v in m.items()}
                                                          for d, m in metrics.items()})
