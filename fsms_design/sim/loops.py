"""The sampled closed loops of the simulator, each one sample as a CasADi SX function.

Realistic loop (:class:`RealisticLoop`), every sample ``t_k = k Ts``:

1. the sensors (:mod:`~fsms_design.sensors`) are read: analog channel voltages plus
   seeded noise, AD conversion;
2. the estimator (:mod:`~fsms_design.estimator`) updates ``x̂_k``;
3. the vibration law gives the joint-acceleration demand (limited to
   ``servo.acceleration_limit``), the reference generator adds the joint doublet (if any)
   and the PID servo (:mod:`~fsms_design.controller`) computes the motor voltage;
4. DA conversion, amplifier saturation, zero-order hold;
5. the plant (:mod:`~fsms_design.plant`: mechanics of Eq. 14, motor, friction, tip force,
   analog sensor filters) is integrated over the sample with ``S`` substeps of
   exponential RK4 (exact on the stiff electrical pole and the filter poles).

The plant is the *truth plant* (:attr:`~fsms_design.sim.spec.SimulationSpec.plant_model`,
``P >= n`` modes, docs/model.rst item 8): the sensors read its physical quantities (the joint
angle and rate, the gauges' curvature of its deflection, its tip acceleration) through their
conditioning and anti-alias filters; the estimator and the law know the design model's ``n``
modes only.

Ideal loops: ideal sensors and a perfect acceleration servo (the joint acceleration is
imposed, the beam follows the flexible rows of Eq. 14).  The law gets
``x̂ = Π x`` (:attr:`~fsms_design.sim.spec.SimulationSpec.ideal_sensing`: ``x`` itself when
``P = n``, else the mass projection of the plant's deflection on the design's modes).
:class:`IdealSampledLoop` holds the law's demand over each sample (any law);
:class:`IdealContinuousLoop` evaluates a law with a CasADi form at every RK4 stage.

One sample of a loop is a single function ``F(c, in, p) -> (c', out)``: the carry ``c``
(plant, sensor filters, estimator, servo), the per-sample inputs ``in`` (time, the seeded
sensor noise generated beforehand) and the parameters ``p`` (the law's gains, the
disturbance amplitude).  A law with a CasADi form (:class:`~fsms_design.controller.LinearLaw`,
:class:`~fsms_design.controller.Eq28Law`) is part of ``F`` (:meth:`_Loop.full`, compiled by
:mod:`~fsms_design.sim.codegen`); any other law runs in a plain Python loop over the *same*
function split at the law (:attr:`_Loop.split_functions`: ``F_pre``, ``F_post``), so every
path integrates, senses and estimates identically.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..controller import SingularLawError, VibrationLaw, design_servo, reference_step, servo_step
from ..errors import InputError
from ..estimator import LinearEstimator, loop_estimator
from ..model import FsmsModel, state_names, state_units
from ..numerics import ExponentialRK4, substep_count
from ..plant import DisturbanceSpec, Plant, disturbance_signals
from ..sensors import CHANNELS, SensorSuite
from ..status import Status
from .codegen import FUNCTION_NAME
from .fold import UNROLL_MAX, Repeated
from .spec import SimulationSpec

Array = NDArray[np.float64]


@dataclass(frozen=True)
class _Signal:
    """Named slices of a flat vector."""

    names: tuple[str, ...]
    sizes: tuple[int, ...]

    @property
    def size(self) -> int:
        return sum(self.sizes)

    def split(self, v: Any) -> dict[str, Any]:
        out, i = {}, 0
        for nm, sz in zip(self.names, self.sizes, strict=True):
            out[nm] = v[i : i + sz]
            i += sz
        return out


def law_parameters(law: VibrationLaw) -> Array:
    """The law's numeric parameters (inputs ``p`` of the sample function); none without ``parameters()``."""
    get = getattr(law, "parameters", None)
    return np.asarray(get(), float).ravel() if callable(get) else np.zeros(0)


class _Loop(ABC):
    """Common machinery of a sampled loop: pre (sense, estimate) and post (actuate, integrate)."""

    carry: _Signal
    aux: _Signal
    n_in: int
    out_names: tuple[str, ...]
    out_units: tuple[str, ...]
    flag_names: tuple[str, ...]
    #: Whether the result gets the quasi-static motor effort of the imposed joint acceleration.
    reports_effort: bool = False

    def __init__(self, spec: SimulationSpec) -> None:
        self.spec = spec
        self.model = spec.model
        self.n = spec.model.n
        self.plant_model = spec.plant_model
        self.p = self.plant_model.n
        self.ts = float(spec.sample_time)
        self.plant = Plant(self.plant_model)
        self.dist = spec.disturbance
        self.n_par = law_parameters(spec.law).size + 1  # law parameters + disturbance amplitude

    # provided by each loop ------------------------------------------------------
    @abstractmethod
    def pre(self, c: dict[str, Any], inp: Any) -> dict[str, Any]:
        """Symbolic part of a sample before the law: the estimate ``x_hat`` and auxiliaries."""

    @abstractmethod
    def post(self, c: dict[str, Any], inp: Any, pre: dict[str, Any], a: Any, sing: Any,
             amp: Any) -> tuple[Any, Any]:
        """Symbolic part after the law: next carry and the sample's output row."""

    @abstractmethod
    def carry0(self) -> Array:
        """Initial carried state (plant, sensors, estimator, servo)."""

    @abstractmethod
    def inputs(self) -> Array:
        """Per-sample input rows (time, noise, disturbance shape)."""

    def structure_key(self) -> tuple[Hashable, ...]:
        """Everything :meth:`full` (besides the law) and :attr:`split_functions` depend on.

        The rig, ``n`` and ``P`` (plant, sensors, servo, limits), ``Ts``, the substeps, the
        disturbance's shape (its amplitude is an input), ``q_r0`` and the parameter count.
        """
        d = self.dist
        key = (type(self).__qualname__, self.model.rig, self.n, self.ts, self.substeps(), d.kind, d.width, d.start,
               float(self.spec.q_r0), self.n_par)
        if self.plant_model.rig != self.model.rig:
            key = (*key, "plant rig", self.plant_model.rig)
        return key if self.p == self.n else (*key, "plant", self.p)

    # assembled -------------------------------------------------------------------
    def _syms(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        return ca.SX.sym("c", self.carry.size), ca.SX.sym("in", self.n_in), ca.SX.sym("p", self.n_par)

    def full(self, law: VibrationLaw) -> ca.Function:
        """``F(c, in, p) -> (c', out)`` with the law's CasADi form inside."""
        c, inp, p = self._syms()
        cd = self.carry.split(c)
        pre = self.pre(cd, inp)
        a, sing = law.symbolic(pre["x_hat"], inp[0], p[:-1])  # type: ignore[attr-defined]
        c_next, out = self.post(cd, inp, pre, a, sing, p[-1])
        return ca.Function(FUNCTION_NAME, [c, inp, p], [c_next, out], ["c", "in", "p"], ["c_next", "out"])

    @cached_property
    def split_functions(self) -> tuple[ca.Function, ca.Function]:
        """``F_pre(c, in, p) -> (x_hat, aux)`` and ``F_post(c, in, aux, a, p) -> (c', out)``."""
        c, inp, p = self._syms()
        cd = self.carry.split(c)
        pre = self.pre(cd, inp)
        aux = ca.vertcat(*[pre[k] for k in self.aux.names])
        f_pre = ca.Function("fsms_pre", [c, inp, p], [pre["x_hat"], aux])
        aux_sym = ca.SX.sym("aux", self.aux.size)
        a = ca.SX.sym("a")
        c_next, out = self.post(cd, inp, self.aux.split(aux_sym), a, 0.0 * a, p[-1])
        f_post = ca.Function("fsms_post", [c, inp, aux_sym, a, p], [c_next, out])
        return f_pre, f_post

    def run_python(self, law: VibrationLaw, p: Array, functions: tuple[ca.Function, ca.Function] | None = None,
                   progress: Callable[[int], object] | None = None) -> tuple[Array, Status | None, str]:
        """The plain Python sample loop (the reference implementation).

        ``functions`` are :attr:`split_functions` built earlier for the same structure;
        ``progress(samples)`` is told every 100 samples.
        """
        f_pre, f_post = self.split_functions if functions is None else functions
        inputs = self.inputs()
        c = self.carry0()
        rows: list[Array] = []
        law.reset()
        for k in range(inputs.shape[0]):
            inp = inputs[k]
            x_hat, aux = f_pre(c, inp, p)
            x_hat = np.asarray(x_hat, float).ravel()
            try:
                a = float(law.command(x_hat, float(inp[0])))
            except SingularLawError as exc:
                return np.array(rows).reshape(-1, len(self.out_names)), Status.SINGULAR, str(exc)
            except Exception as exc:  # a user law failing must not lose the run
                return (np.array(rows).reshape(-1, len(self.out_names)), Status.FAILED,
                        f"law raised {type(exc).__name__}: {exc} at t = {inp[0]:.6g} s")
            if not math.isfinite(a):
                return (np.array(rows).reshape(-1, len(self.out_names)), Status.FAILED,
                        f"law returned {a!r} at t = {inp[0]:.6g} s")
            c_next, out = f_post(c, inp, aux, a, p)
            c = np.asarray(c_next, float).ravel()
            rows.append(np.asarray(out, float).ravel())
            if progress is not None and (k + 1) % 100 == 0:
                progress(100)
        if progress is not None and inputs.shape[0] % 100:
            progress(inputs.shape[0] % 100)
        return np.array(rows).reshape(-1, len(self.out_names)), None, ""

    @abstractmethod
    def substeps(self) -> int:
        """Plant integration substeps per sample."""

    def substep_reason(self) -> str:
        """What sets :meth:`substeps`, in words (for the work-cap error)."""
        w_max = float(np.max(self.plant_model.locked_modes[0]))
        return (f"the {self.p}-mode plant (highest modal frequency {w_max:.4g} rad/s, substep "
                f"{self.ts / self.substeps():.3g} s)")


class RealisticLoop(_Loop):
    """Sensors, ADC, estimator, law, reference generator, PID, DAC, amplifier, plant."""

    def __init__(self, spec: SimulationSpec) -> None:
        super().__init__(spec)
        self.ts_servo, self.m_servo = servo_rate(spec.model, self.ts)
        #: The sensors on the truth plant, with the loop's rates (the anti-alias corners).
        self.sensors = SensorSuite(self.plant_model, self.ts, self.ts_servo)
        # The held intervals integrate the truth plant in its locked-joint modes (diagonal
        # K_ff, B_f and M_ff = I: a third of the arithmetic of the dense assumed-mode form);
        # the carry, the sampled sensors and the outputs stay in assumed-mode coordinates.
        self.plant = Plant(self.plant_model, modal=True)
        self._modal_sensors = SensorSuite(self.plant_model, self.ts, self.ts_servo, modal=True)
        self.estimator: LinearEstimator = loop_estimator(spec.estimator, spec.model, self.ts, self.ts_servo,
                                                         float(spec.q_r0))
        self.servo = spec.servo if spec.servo is not None else design_servo(spec.model, self.ts_servo)
        n, p = self.n, self.p
        self.n_p = self.plant.n_states
        self.n_xi = self.n_p + self.sensors.n_chain
        self.lam = np.r_[self.plant.lam, self.sensors.chain_lam]
        # The anti-alias stages feed each other through N: their poles are rates RK4 must resolve.
        self.S = substep_count(self.plant_model, self.ts_servo, tuple(self.sensors.antialias_pole))
        self.h = self.ts_servo / self.S
        self.etd = ExponentialRK4(tuple(self.lam), self.h)
        self.carry = _Signal(("xi", "s", "q_ref", "w_ref", "z_int", "u_prev", "first"),
                             (self.n_xi, self.estimator.n_states, 1, 1, 1, 1, 1))
        self.aux = _Signal(("x_hat", "s_new", "y", "volts", "clipped"),
                           (2 * n + 2, self.estimator.n_states, 6, 6, 6))
        self.n_in = 1 + len(CHANNELS) + 2 * (self.m_servo - 1)
        sn, su = state_names(n), state_units(n)
        self.flag_names = ("singular", "voltage", "dac", "acceleration", "current",
                           *(f"adc_{ch}" for ch in CHANNELS))
        self.out_names = (*state_names(p), "current", "voltage", *(f"adc_{ch}" for ch in CHANNELS),
                          *(f"{s}_hat" for s in sn), "ddq_r_cmd", "ddq_r_ref", "q_r_ref", "dq_r_ref", "f_tip",
                          *(f"flag_{f}" for f in self.flag_names))
        self.out_units = (*state_units(p), "A", "V", *("V",) * 6, *su, "rad/s^2", "rad/s^2", "rad", "rad/s", "N",
                          *("1",) * len(self.flag_names))

    def substeps(self) -> int:
        return self.S * self.m_servo

    def structure_key(self) -> tuple[Hashable, ...]:
        """The common key plus the estimator kind, the servo rate and, when given, the servo's gains.

        The servo's gains are constants of the sample function: a loop with explicit gains
        (:attr:`SimulationSpec.servo <fsms_design.sim.SimulationSpec.servo>`) has them in its
        key; without them the key is what it was (the designed servo follows from the rig).
        """
        key = (*super().structure_key(), self.spec.estimator, self.ts_servo, self.m_servo)
        return key if self.spec.servo is None else (*key, "servo", self.spec.servo)

    def carry0(self) -> Array:
        x0 = self.spec.x0
        xi = np.r_[x0, 0.0, self.sensors.chain_initial(x0)]
        return np.r_[xi, np.zeros(self.estimator.n_states), self.spec.q_r0, 0.0, 0.0, 0.0, 1.0]

    def inputs(self) -> Array:
        n_s, n_ch = self.spec.n_samples, len(CHANNELS)
        rng = np.random.default_rng(int(self.spec.seed))
        rows = np.empty((n_s, self.n_in))  # written in place: the run's inputs are large (40 s at 1 ms: 2 MB)
        np.multiply(np.arange(n_s), self.ts, out=rows[:, 0])
        np.multiply(rng.standard_normal((n_s, n_ch)), self.sensors.noise_std, out=rows[:, 1 : 1 + n_ch])
        if self.m_servo > 1:  # the servo's own readings of pot and tach inside the sample
            np.multiply(rng.standard_normal((n_s, 2 * (self.m_servo - 1))),
                        np.tile(self.sensors.noise_std[:2], self.m_servo - 1), out=rows[:, 1 + n_ch :])
        return rows

    def pre(self, c: dict[str, Any], inp: Any) -> dict[str, Any]:
        xi = c["xi"]
        meas = self.sensors.sample(xi[: 2 * self.p + 2], xi[self.n_p :], inp[1 : 1 + len(CHANNELS)])
        s_new, x_hat = self.estimator.symbolic(c["s"], meas["y"], c["u_prev"], c["first"])
        return {"x_hat": x_hat, "s_new": s_new, "y": meas["y"], "volts": meas["volts"],
                "clipped": meas["clipped"]}

    def _analog(self, yp: Any, a_tip: Any, z: Any) -> Any:
        p = self.p
        return self._modal_sensors.chain_nonlinear(yp[p + 1], yp[1 : p + 1], a_tip, yp[: 2 * p + 2], z)

    def _held_interval(self) -> Callable[[Any, Any, Any, Any], tuple[Any, Any]]:
        """``hold(xi, t0, voltage, amp) -> (xi', limited)``: the plant over one servo sample, voltage held.

        The ``S`` substeps of :meth:`~fsms_design.plant.Plant.integrate`; with more than
        :data:`~fsms_design.sim.fold.UNROLL_MAX` the graded first step is written out and the
        ``S - 1`` uniform ones are one loop (:class:`~fsms_design.sim.fold.Repeated`, built once
        for all servo samples of the sample).
        """
        def f_tip_of(amp: Any) -> Callable[[Any], Any]:
            return lambda t: disturbance_signals(self.dist, t, amp)["f_tip"]

        def modal(integrate: Callable[[Any, Any, Any, Any], tuple[Any, Any]]) -> Callable[..., tuple[Any, Any]]:
            def hold(xi: Any, t0: Any, v: Any, amp: Any) -> tuple[Any, Any]:
                k = 2 * self.p + 2
                y, limited = integrate(ca.vertcat(self.plant.to_internal(xi[:k]), xi[k:]), t0, v, amp)
                return ca.vertcat(self.plant.to_physical(y[:k]), y[k:]), limited
            return hold

        if self.S - 1 <= UNROLL_MAX:
            return modal(lambda xi, t0, v, amp: self.plant.integrate(self.etd, xi, t0, v, f_tip_of(amp), self.S,
                                                                     self._analog))
        h = self.etd.h

        def uniform(y: Any, j: Any, consts: Any) -> tuple[Any, Any]:
            v, amp = consts
            xi, flag = self.plant.substep(self.etd, y[:-1], y[-1], v, f_tip_of(amp), self._analog)
            return ca.vertcat(xi, y[-1] + h), flag

        tail = Repeated(uniform, self.n_xi + 1, (1, 1), self.S - 1, "fsms_hold")

        def hold(xi: Any, t0: Any, v: Any, amp: Any) -> tuple[Any, Any]:
            y, limited = self.plant.integrate(self.etd, xi, t0, v, f_tip_of(amp), 1, self._analog)
            y_t, more = tail(ca.vertcat(y, t0 + h), (v, amp))
            return y_t[:-1], limited + more

        return modal(hold)

    def _servo_reading(self, xi: Any, noise: Any) -> tuple[Any, Any]:
        """Potentiometer and tachometer read again inside the sample (multi-rate servo), through their filters."""
        v = self.sensors.voltages(xi[: 2 * self.p + 2], xi[self.n_p :])[:2] + noise
        g = self.sensors.gains
        reading, clipped = self.sensors.adc.convert(v)
        return reading / ca.DM(g[:2]), clipped

    def post(self, c: dict[str, Any], inp: Any, pre: dict[str, Any], a: Any, sing: Any,
             amp: Any) -> tuple[Any, Any]:
        t = inp[0]
        lim = self.model.rig.servo.acceleration_limit
        a_lim = ca.fmin(ca.fmax(a, -lim), lim)
        k_amp = self.plant_model.rig.motor.amplifier_gain
        ts = self.ts_servo
        xi, q_ref, w_ref, z_int = c["xi"], c["q_ref"], c["w_ref"], c["z_int"]
        y_servo, clip_servo = pre["y"][:2], 0.0 * pre["clipped"][:2]
        n_sat = n_dac = n_lim = 0.0
        hold = self._held_interval()
        for j in range(self.m_servo):
            tj = t + j * ts
            if j > 0:
                y_servo, clip = self._servo_reading(xi, inp[1 + len(CHANNELS) + 2 * (j - 1) :][:2])
                clip_servo = clip_servo + clip
            sig = disturbance_signals(self.dist, tj, amp)
            a_ref = a_lim + sig["ddq_d"]
            sv = servo_step(self.servo, ts, self.plant.max_voltage, q_ref=q_ref + sig["q_d"],
                            w_ref=w_ref + sig["dq_d"], a_ref=a_ref, q_meas=y_servo[0], w_meas=y_servo[1],
                            integrator=z_int)
            dac_v, dac_flag = self.sensors.dac.convert(sv.v_sat / k_amp)
            voltage = self.plant.amplifier(dac_v)
            if j == 0:
                first = {"voltage": voltage, "a_ref": a_ref, "q": q_ref + sig["q_d"], "w": w_ref + sig["dq_d"],
                         "f_tip": sig["f_tip"]}
            xi, limited = hold(xi, tj, voltage, amp)
            q_ref, w_ref = reference_step(q_ref, w_ref, a_lim, ts)
            z_int = sv.integrator
            n_sat, n_dac, n_lim = n_sat + sv.saturated, n_dac + dac_flag, n_lim + limited
        c_next = ca.vertcat(xi, pre["s_new"], q_ref, w_ref, z_int, first["a_ref"], 0.0 * t)
        clipped = pre["clipped"] + ca.vertcat(clip_servo, ca.DM.zeros(len(CHANNELS) - 2))
        flags = ca.vertcat(sing, n_sat, n_dac, ca.fabs(a) > lim, n_lim, clipped)
        x0 = c["xi"]
        out = ca.vertcat(x0[: 2 * self.p + 2], x0[2 * self.p + 2], first["voltage"], pre["volts"], pre["x_hat"], a,
                         first["a_ref"], first["q"], first["w"], first["f_tip"], flags)
        return c_next, out


def servo_rate(model: FsmsModel, sample_time: float) -> tuple[float, int]:
    """Servo sample time and servo samples per controller sample (``servo.sample_time`` divides Ts)."""
    ts_s = model.rig.servo.sample_time
    if ts_s is None:
        return sample_time, 1
    m = round(sample_time / ts_s)
    if m < 1 or abs(m * ts_s - sample_time) > 1e-9 * sample_time:
        raise InputError(f"servo.sample_time = {ts_s!r}: expected Ts / k for an integer k >= 1 "
                         f"(Ts = {sample_time:g} s)")
    return float(ts_s), int(m)


class IdealSampledLoop(_Loop):
    """Ideal sensors, perfect acceleration servo, the demand held over each sample (RK4 substeps).

    The nonlinear model is integrated with the joint acceleration ``a + ddq_d`` held over
    the sample by ``S`` classical RK4 substeps, ``S`` by the one substep rule of the
    workbench (:func:`~fsms_design.numerics.substep_count`: ``h <= simulation.max_step`` and
    ``h ω_max <= simulation.step_frequency_ratio``), the rule of
    :func:`~fsms_design.numerics.accel_step` too.  Any law runs here (an MPC controller
    through the Python backend); the result also carries the quasi-static armature voltage
    and current the imposed motion needs (:func:`~fsms_design.plant.motor_effort`), so an
    effort limit can be checked without a motor model in the loop.
    """

    reports_effort = True

    def __init__(self, spec: SimulationSpec) -> None:
        super().__init__(spec)
        n, p = self.n, self.p
        self.S = substep_count(self.plant_model, self.ts)
        self.h = self.ts / self.S
        self.rk4 = ExponentialRK4(tuple(np.zeros(2 * p + 2)), self.h)
        self.carry = _Signal(("x",), (2 * p + 2,))
        self.aux = _Signal(("x_hat",), (2 * n + 2,))
        self.n_in = 1
        self.flag_names = ("singular",)
        self.out_names = (*state_names(p), "ddq_r_cmd", "ddq_r_ref", "f_tip", "flag_singular")
        self.out_units = (*state_units(p), "rad/s^2", "rad/s^2", "N", "1")

    def sensed(self, x: Any) -> Any:
        """The design state an ideal sensor gives: ``Π x`` (``x`` itself when ``P = n``)."""
        if self.p == self.n:
            return x
        return ca.mtimes(ca.DM(self.spec.ideal_sensing), x)

    def substeps(self) -> int:
        return self.S

    def carry0(self) -> Array:
        return self.spec.x0

    def inputs(self) -> Array:
        return (np.arange(self.spec.n_samples) * self.ts)[:, None]

    def pre(self, c: dict[str, Any], inp: Any) -> dict[str, Any]:
        return {"x_hat": self.sensed(c["x"])}

    def post(self, c: dict[str, Any], inp: Any, pre: dict[str, Any], a: Any, sing: Any,
             amp: Any) -> tuple[Any, Any]:
        p = self.p
        t = inp[0]

        def step(x: Any, j: Any, consts: Any) -> tuple[Any, Any]:
            a_, amp_, t_ = consts

            def rhs(xx: Any, tt: Any) -> Any:
                sig = disturbance_signals(self.dist, tt, amp_)
                acc = a_ + sig["ddq_d"]
                return ca.vertcat(xx[p + 1 :], acc, self.plant.accel_mechanics(xx, acc, sig["f_tip"]))

            return self.rk4.step(rhs, x, t_ + j * self.h), 0.0

        x, _ = Repeated(step, 2 * p + 2, (1, 1, 1), self.S, "fsms_held")(c["x"], (a, amp, t))
        sig = disturbance_signals(self.dist, t, amp)
        out = ca.vertcat(c["x"], a, a + sig["ddq_d"], sig["f_tip"], sing)
        return x, out


def ideal_sample_step(model: FsmsModel, sample_time: float) -> Callable[[Array, float, float], Array]:
    """One sample of the ideal sampled loop without a disturbance: ``x_{k+1} = step(x_k, a_k, t_k)``.

    The demand ``a_k`` [rad/s^2] is held over the sample.  This is the simulator's own
    post-law function (``F_post`` of the Python backend), so a loop stepped with it — the MPC
    benchmark's lockstep loop — follows :func:`~fsms_design.sim.simulate` to the last bit.
    """
    loop = IdealSampledLoop(SimulationSpec(model, None, disturbance=DisturbanceSpec("none"), ideal=True,
                                           continuous=False, duration=sample_time, sample_time=sample_time,
                                           plant_modes=model.n))
    f_post = loop.split_functions[1]
    p = np.zeros(loop.n_par)

    def step(x: Array, a: float, t: float = 0.0) -> Array:
        return np.asarray(f_post(x, t, x, a, p)[0], float).ravel()

    return step


class IdealContinuousLoop(IdealSampledLoop):
    """The ideal loop in continuous time: the law evaluated at every RK4 stage (CasADi laws only).

    The substep resolves the fastest eigenvalue of the linearised closed loop ``A − B K`` as
    well as the locked modes (``h |λ| <= simulation.ideal_step_frequency_ratio``, 0.1: RK4's
    relative frequency error ``(h|λ|)^4/120`` is then below 1e-6), so a high-gain law cannot
    make the fixed step unstable or inaccurate.  It is the reference for CasADi laws and
    reports no motor effort (computing it would cost as much as the compiled run).
    """

    reports_effort = False

    def __init__(self, spec: SimulationSpec) -> None:
        super().__init__(spec)
        rates: list[float] = []
        gain = getattr(spec.law, "linear_gain", None)
        if callable(gain):
            from ..linearize import linearize

            lm = linearize(self.plant_model, spec.q_r0, "design")
            k = np.asarray(gain(spec.q_r0), float).reshape(1, -1) @ spec.ideal_sensing
            rates = [float(np.max(np.abs(np.linalg.eigvals(lm.A - lm.B @ k))))]
        sim = self.model.rig.simulation
        self.S = substep_count(self.plant_model, self.ts, rates, sim.ideal_step_frequency_ratio)
        self.h = self.ts / self.S
        self.rk4 = ExponentialRK4(tuple(np.zeros(2 * self.p + 2)), self.h)

    def full(self, law: VibrationLaw) -> ca.Function:
        """``F(c, in, p) -> (c', out)``: RK4 substeps of the continuous closed loop."""
        n = self.p
        c, inp, p = self._syms()
        t, p_law, amp = inp[0], p[:-1], p[-1]

        def step(x: Any, j: Any, consts: Any) -> tuple[Any, Any]:
            k_law, amp_, t_ = consts

            def rhs(xx: Any, tt: Any) -> Any:
                cmd, _ = law.symbolic(self.sensed(xx), tt, k_law)  # type: ignore[attr-defined]
                sig = disturbance_signals(self.dist, tt, amp_)
                acc = cmd + sig["ddq_d"]
                return ca.vertcat(xx[n + 1 :], acc, self.plant.accel_mechanics(xx, acc, sig["f_tip"]))

            return self.rk4.step(rhs, x, t_ + j * self.h), 0.0

        x, _ = Repeated(step, 2 * n + 2, (self.n_par - 1, 1, 1), self.S, "fsms_continuous")(c, (p_law, amp, t))
        cmd0, sing0 = law.symbolic(self.sensed(c), t, p_law)  # type: ignore[attr-defined]
        sig0 = disturbance_signals(self.dist, t, amp)
        out = ca.vertcat(c, cmd0, cmd0 + sig0["ddq_d"], sig0["f_tip"], sing0)
        return ca.Function(FUNCTION_NAME, [c, inp, p], [x, out], ["c", "in", "p"], ["c_next", "out"])
