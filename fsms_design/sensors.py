"""The rig's sensors, their analog conditioning, the AD/DA converters (Section 4 of the paper).

Channels, in this order everywhere (:data:`CHANNELS`):

``pot``
    One-turn potentiometer on the joint, ``v = k_pot q_r``.
``tach``
    DC tachometer driven through the 5:1 belt, ``v = k_tach n_r dq_r`` after a
    first-order ripple filter.
``strain_1..3``
    Half-bridge strain gauges at ``L/4, L/2, 3L/4``: surface strain
    ``ε = (thickness/2) w''(x)``, bridge output ``GF V_exc ε / 2`` (two active arms),
    amplified and low-passed (first order).
``accel``
    Piezoelectric tip accelerometer, charge amplifier (high-pass ``s/(s+ω_c)`` on the
    acceleration) and vibration pre-amplifier with a leaky double integrator
    ``1/(s+ω_i)^2``: from the tip deflection the chain is ``k_acc s^3/((s+ω_c)(s+ω_i)^2)``,
    a third-order high-pass with no DC response.

An **anti-alias filter** follows each channel's conditioning, before the AD converter
(``[sensors] antialias_order`` identical real poles per channel, one number for all or
one per channel, 0 for none): its -3 dB frequency is ``antialias_corner`` or
``antialias_corner_ratio`` times the Nyquist frequency of the rate the channel is sampled
at — the servo rate for the potentiometer and the tachometer (the
servo reads them), the controller rate for the gauges and the accelerometer.  A suite built
without a sample time (a continuous sensor chain) has none.  Real poles, not Butterworth:
the cascade does not overshoot, has the least phase lag for its attenuation, and each pole
goes into the exact diagonal part of the integrator.

The analog filter states are integrated with the plant (their poles go into the exact
diagonal part of :class:`~fsms_design.numerics.ExponentialRK4`).  At each sample the
channel voltages get seeded white noise (rms per sample) and pass the AD converter:
mid-tread rounding ``code = floor(v/LSB + 1/2)`` clipped to the ``bits``-bit range,
``LSB = 2 range / 2^bits``.  The DA converter quantises the motor command the same way,
and the zero-order hold keeps it for the sample.

Engineering units of the channels (what the estimators receive): rad, rad/s, strain [1]
(three) and metres of high-passed tip deflection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .linearize import GAUGE_FRACTIONS
from .model import FsmsModel

Array = NDArray[np.float64]

CHANNELS: tuple[str, ...] = ("pot", "tach", "strain_1", "strain_2", "strain_3", "accel")
#: Engineering units of each channel after dividing by its gain.
CHANNEL_UNITS: tuple[str, ...] = ("rad", "rad/s", "m/m", "m/m", "m/m", "m")
#: Analog filter states: tach filter, three strain filters, accelerometer chain z1..z3.
ANALOG_STATES: tuple[str, ...] = ("f_tach", "f_strain_1", "f_strain_2", "f_strain_3",
                                  "z_acc_1", "z_acc_2", "z_acc_3")
ANALOG_UNITS: tuple[str, ...] = ("rad/s", "m/m", "m/m", "m/m", "m/s", "m/s", "m")


@dataclass(frozen=True)
class Converter:
    """A ``bits``-bit converter spanning ``±span`` volts (mid-tread rounding).

    Parameters
    ----------
    bits
        Resolution.
    span
        Half range [V].
    """

    bits: int
    span: float

    @property
    def lsb(self) -> float:
        """Quantisation step ``2 span / 2^bits`` [V]."""
        return 2.0 * self.span / 2**self.bits

    @property
    def code_range(self) -> tuple[int, int]:
        """Lowest and highest code, ``−2^(bits−1)`` and ``2^(bits−1) − 1``."""
        return -(2 ** (self.bits - 1)), 2 ** (self.bits - 1) - 1

    def convert(self, v: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Quantised value [V] and a 0/1 flag per element for codes clipped at the range ends."""
        lo, hi = self.code_range
        raw = ca.floor(v / self.lsb + 0.5)
        code = ca.fmin(ca.fmax(raw, lo), hi)
        return code * self.lsb, ca.fabs(raw - code) > 0

    def convert_numpy(self, v: Array) -> tuple[Array, Array]:
        """:meth:`convert` for numpy arrays (an independent implementation, used by checks)."""
        lo, hi = self.code_range
        raw = np.floor(np.asarray(v, float) / self.lsb + 0.5)
        code = np.clip(raw, lo, hi)
        return code * self.lsb, raw != code


@dataclass(frozen=True)
class SensorSuite:
    """Gains, bandwidths, noise, anti-alias filters and converters of the rig's sensors.

    Parameters
    ----------
    model
        The model the sensors read (the gauges need its mode curvatures): the *truth plant*
        in a simulation, the design model inside an estimator.
    sample_time
        Controller sample time [s] (gauges, accelerometer); ``None``: a continuous chain
        without anti-alias filters.
    servo_sample_time
        Rate at which the servo reads the potentiometer and tachometer [s] (default
        ``sample_time``).
    modal
        Whether the flexible coordinates the gauges read are the model's locked-joint modal
        amplitudes ``η`` (``q_f = Φ η``, as in a :class:`~fsms_design.plant.Plant` with
        ``modal=True``) instead of the assumed-mode coordinates (:attr:`strain_matrix`).
    """

    model: FsmsModel
    sample_time: float | None = None
    servo_sample_time: float | None = None
    modal: bool = False

    @property
    def n_channels(self) -> int:
        """Number of measured channels (6)."""
        return len(CHANNELS)

    @property
    def n_analog(self) -> int:
        """Number of analog filter states (7)."""
        return len(ANALOG_STATES)

    # ----------------------------------------------------------------- gains
    @cached_property
    def gains(self) -> Array:
        """Volts per engineering unit of each channel (pot, tach, 3 strains, accel)."""
        s = self.model.rig.sensors
        strain = 0.5 * s.gauge_factor * s.bridge_excitation * s.strain_amplifier_gain
        return np.array([s.pot_gain, s.tach_gain * s.tach_belt_ratio, strain, strain, strain, s.accel_gain])

    @cached_property
    def noise_std(self) -> Array:
        """Noise rms per sample of each channel [V]."""
        s = self.model.rig.sensors
        return np.array([s.pot_noise, s.tach_noise, s.strain_noise, s.strain_noise, s.strain_noise,
                         s.accel_noise])

    @cached_property
    def adc(self) -> Converter:
        """The AD converter."""
        s = self.model.rig.sensors
        return Converter(s.adc_bits, s.adc_range)

    @cached_property
    def dac(self) -> Converter:
        """The DA converter of the motor command."""
        s = self.model.rig.sensors
        return Converter(s.dac_bits, s.dac_range)

    @cached_property
    def measurement_variance(self) -> Array:
        """Variance of each channel in engineering units: noise plus quantisation ``LSB^2/12``."""
        return (self.noise_std**2 + self.adc.lsb**2 / 12.0) / self.gains**2

    # ----------------------------------------------------------------- strain
    @cached_property
    def gauge_positions(self) -> Array:
        """Gauge stations ``L/4, L/2, 3L/4`` [m]."""
        return np.asarray(GAUGE_FRACTIONS) * self.model.rig.beam.length

    @cached_property
    def strain_matrix(self) -> Array:
        """``C_ε`` (3 × n): surface strain ``(thickness/2) φ''(x_k)`` per unit modal coordinate [1/m].

        Per unit locked-mode amplitude (``C_ε Φ``) when :attr:`modal`.
        """
        t = self.model.rig.beam.thickness
        c = 0.5 * t * self.model.modes.ddphi(self.gauge_positions)
        return c @ self.model.locked_modes[1] if self.modal else c

    # ----------------------------------------------------------------- analog dynamics
    @cached_property
    def rates(self) -> dict[str, float]:
        """Filter corner rates [rad/s]: tach, strain, charge amp ``ω_c``, integrators ``ω_i``."""
        s = self.model.rig.sensors
        two_pi = 2.0 * math.pi
        return {"tach": two_pi * s.tach_bandwidth, "strain": two_pi * s.strain_bandwidth,
                "highpass": two_pi * s.accel_highpass, "integrator": two_pi * s.accel_integrator_corner}

    @cached_property
    def lam(self) -> Array:
        """Diagonal linear part of the analog filter dynamics [1/s]."""
        r = self.rates
        return -np.array([r["tach"], r["strain"], r["strain"], r["strain"],
                          r["highpass"], r["integrator"], r["integrator"]])

    def analog_nonlinear(self, dq_r: ca.SX, q_f: ca.SX, a_tip: ca.SX, z: ca.SX) -> ca.SX:
        """Non-diagonal part ``N`` of ``dz/dt = λ ∘ z + N`` for the analog states ``z``.

        tach: ``ω_t dq_r``; strain: ``ω_s ε_k``; charge amplifier ``z1' = −ω_c z1 + a``;
        integrators ``z2' = −ω_i z2 + (a − ω_c z1)`` and ``z3' = −ω_i z3 + z2``.
        """
        r = self.rates
        strain = ca.mtimes(ca.DM(self.strain_matrix), q_f)
        highpassed = a_tip - r["highpass"] * z[4]
        return ca.vertcat(r["tach"] * dq_r, r["strain"] * strain, a_tip, highpassed, z[5])

    # ----------------------------------------------------------------- anti-alias filters
    @cached_property
    def antialias_orders(self) -> tuple[int, ...]:
        """Poles of each channel's anti-alias filter (:data:`CHANNELS` order; all 0 without a sample time)."""
        if self.sample_time is None:
            return (0,) * len(CHANNELS)
        k = self.model.rig.sensors.antialias_order
        return tuple(int(v) for v in (k * len(CHANNELS) if len(k) == 1 else k))

    @cached_property
    def antialias_corners(self) -> Array:
        """-3 dB frequency of each channel's anti-alias filter [Hz] (0 where a channel has none)."""
        if not any(self.antialias_orders):
            return np.zeros(len(CHANNELS))
        s = self.model.rig.sensors
        ts = float(self.sample_time)  # type: ignore[arg-type]
        ts_servo = ts if self.servo_sample_time is None else float(self.servo_sample_time)
        rates = np.array([ts_servo, ts_servo, ts, ts, ts, ts])
        ratio = np.broadcast_to(np.asarray(s.antialias_corner_ratio, float), (len(CHANNELS),))
        fixed = None if s.antialias_corner is None else np.broadcast_to(np.asarray(s.antialias_corner, float),
                                                                         (len(CHANNELS),))
        corners = ratio * 0.5 / rates if fixed is None else np.array(fixed, float)
        return np.where(np.array(self.antialias_orders) > 0, corners, 0.0)

    @cached_property
    def antialias_pole(self) -> Array:
        """Pole rate of each channel's stages [rad/s]: ``2π f_c / sqrt(2^{1/k} − 1)`` (cascade −3 dB at ``f_c``)."""
        k = np.array(self.antialias_orders, float)
        out = np.zeros(len(CHANNELS))
        on = k > 0
        out[on] = 2.0 * math.pi * self.antialias_corners[on] / np.sqrt(2.0 ** (1.0 / k[on]) - 1.0)
        return out

    @property
    def n_antialias(self) -> int:
        """Number of anti-alias filter states (the channels' orders summed, channel by channel)."""
        return sum(self.antialias_orders)

    @property
    def n_chain(self) -> int:
        """All sensor-chain states: conditioning (:data:`ANALOG_STATES`) then anti-alias filters."""
        return self.n_analog + self.n_antialias

    @cached_property
    def antialias_starts(self) -> tuple[int, ...]:
        """Index of each channel's first anti-alias state within the anti-alias block."""
        return tuple(int(v) for v in np.r_[0, np.cumsum(self.antialias_orders)[:-1]])

    @cached_property
    def antialias_channel(self) -> tuple[int, ...]:
        """The channel (index into :data:`CHANNELS`) of every anti-alias state."""
        return tuple(c for c, k in enumerate(self.antialias_orders) for _ in range(k))

    @cached_property
    def antialias_names(self) -> tuple[str, ...]:
        """``aa_<channel>_<stage>`` for every anti-alias state."""
        return tuple(f"aa_{ch}_{j + 1}" for ch, k in zip(CHANNELS, self.antialias_orders, strict=True)
                     for j in range(k))

    @cached_property
    def chain_lam(self) -> Array:
        """Diagonal linear part of every chain state [1/s] (conditioning, then anti-alias poles)."""
        return np.r_[self.lam, -np.repeat(self.antialias_pole, self.antialias_orders)]

    def raw_outputs(self, x_mech: ca.SX, z: ca.SX) -> ca.SX:
        """The six conditioned channel signals before the anti-alias filters [engineering units]."""
        return ca.vertcat(x_mech[0], z[0], z[1], z[2], z[3], z[6])

    def antialias_nonlinear(self, raw: ca.SX, w: ca.SX) -> ca.SX:
        """Non-diagonal part of the anti-alias states: stage 1 driven by the raw channel, stage j by stage j − 1."""
        out = []
        for c, (k, i0) in enumerate(zip(self.antialias_orders, self.antialias_starts, strict=True)):
            p = float(self.antialias_pole[c])
            if k:
                out.append(p * raw[c])
                out.extend(p * w[i0 + j - 1] for j in range(1, k))
        return ca.vertcat(*out)

    def chain_nonlinear(self, dq_r: ca.SX, q_f: ca.SX, a_tip: ca.SX, x_mech: ca.SX, zw: ca.SX) -> ca.SX:
        """Non-diagonal part of every chain state (conditioning, then anti-alias)."""
        z, w = zw[: self.n_analog], zw[self.n_analog :]
        n_z = self.analog_nonlinear(dq_r, q_f, a_tip, z)
        if self.n_antialias == 0:
            return n_z
        return ca.vertcat(n_z, self.antialias_nonlinear(self.raw_outputs(x_mech, z), w))

    def chain_outputs(self, x_mech: ca.SX, zw: ca.SX) -> ca.SX:
        """The six channel signals the converter sees [engineering units]: the filters' last stages."""
        z, w = zw[: self.n_analog], zw[self.n_analog :]
        raw = self.raw_outputs(x_mech, z)
        if self.n_antialias == 0:
            return raw
        return ca.vertcat(*[w[i0 + k - 1] if k else raw[c] for c, (k, i0) in
                            enumerate(zip(self.antialias_orders, self.antialias_starts, strict=True))])

    def chain_initial(self, x_mech: Array) -> Array:
        """Chain states at rest in a static state: conditioning settled, every filter stage at its input."""
        z = self.analog_initial(x_mech)
        raw = np.array([x_mech[0], z[0], z[1], z[2], z[3], z[6]])
        return np.r_[z, np.repeat(raw, self.antialias_orders)]

    def chain_model(self) -> tuple[Array, Array, Array, Array, Array]:
        """The whole chain as a linear system: ``dζ/dt = A ζ + E_x x + e_a a_tip``, ``y = C_x x + C ζ``.

        Returns
        -------
        (A, E_x, e_a, C_x, C)
            ``ζ = [z, w]`` (conditioning and anti-alias states); ``y`` the six channels in
            engineering units as the converter sees them.
        """
        n = self.model.n
        a_z, e_x, e_a = self.linear_model()
        c_x, c_z = self.output_matrices()
        if self.n_antialias == 0:
            return a_z, e_x, e_a, c_x, c_z
        nz, nw = self.n_analog, self.n_antialias
        a = np.zeros((nz + nw, nz + nw))
        a[:nz, :nz] = a_z
        ex = np.zeros((nz + nw, 2 * n + 2))
        ex[:nz] = e_x
        cx = c_x.copy()
        cw = np.hstack([c_z, np.zeros((len(CHANNELS), nw))])
        for c, (k, i0) in enumerate(zip(self.antialias_orders, self.antialias_starts, strict=True)):
            if not k:
                continue
            p, i0 = self.antialias_pole[c], nz + i0
            for j in range(k):
                a[i0 + j, i0 + j] = -p
                if j:
                    a[i0 + j, i0 + j - 1] = p
            a[i0, :nz] += p * c_z[c]  # the first stage is driven by the raw channel
            ex[i0] += p * c_x[c]
            cx[c] = 0.0
            cw[c] = 0.0
            cw[c, i0 + k - 1] = 1.0
        return a, ex, np.r_[e_a, np.zeros(nw)], cx, cw

    def analog_initial(self, x_mech: Array) -> Array:
        """Analog states at rest in a (possibly deflected) static state: filters settled, chain at 0."""
        n = self.model.n
        z = np.zeros(self.n_analog)
        z[0] = x_mech[n + 1]
        z[1:4] = self.strain_matrix @ x_mech[1 : n + 1]
        return z

    def voltages(self, x_mech: ca.SX, zw: ca.SX) -> ca.SX:
        """Clean channel voltages the converter sees, before noise and conversion [V].

        ``zw``: the chain's states (conditioning, then anti-alias filters if any).
        """
        g = self.gains
        y = self.chain_outputs(x_mech, zw)
        return ca.vertcat(*[g[c] * y[c] for c in range(len(CHANNELS))])

    def linear_model(self) -> tuple[Array, Array, Array]:
        """The analog chain as a linear system driven by the mechanical state and tip acceleration.

        Returns
        -------
        (A_z, E_x, e_a)
            ``dz/dt = A_z z + E_x x + e_a a_tip`` with ``x`` the mechanical state (for the
            Kalman filter's augmented model).
        """
        n = self.model.n
        r = self.rates
        a_z = np.diag(self.lam)
        a_z[5, 4] = -r["highpass"]
        a_z[6, 5] = 1.0
        e_x = np.zeros((self.n_analog, 2 * n + 2))
        e_x[0, n + 1] = r["tach"]
        e_x[1:4, 1 : n + 1] = r["strain"] * self.strain_matrix
        e_a = np.zeros(self.n_analog)
        e_a[4] = 1.0
        e_a[5] = 1.0
        return a_z, e_x, e_a

    def output_matrices(self) -> tuple[Array, Array]:
        """Engineering-unit outputs ``y = C_x x + C_z z`` of the channels (noise-free)."""
        n = self.model.n
        c_x = np.zeros((self.n_channels, 2 * n + 2))
        c_x[0, 0] = 1.0
        c_z = np.zeros((self.n_channels, self.n_analog))
        c_z[1, 0] = 1.0
        c_z[2, 1] = c_z[3, 2] = c_z[4, 3] = 1.0
        c_z[5, 6] = 1.0
        return c_x, c_z

    def sample(self, x_mech: ca.SX, zw: ca.SX, noise: ca.SX) -> dict[str, ca.SX]:
        """Sample the channels: add noise [V], convert; readings [V], engineering units, clip flags."""
        v = self.voltages(x_mech, zw) + noise
        reading, clipped = self.adc.convert(v)
        return {"volts": reading, "y": reading / ca.DM(self.gains), "clipped": clipped}
