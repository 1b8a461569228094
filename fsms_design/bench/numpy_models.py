"""The benchmark problems written as plain numpy code, the way a user of scipy or python-control would.

The peers of the benchmarks integrate *the same equations* as the workbench, but not
through its CasADi functions: every right-hand side here is numpy arithmetic on the
numeric blocks of the model (``M_ff``, ``K_ff``, ``B_f``, ``φ(L)``, ``m_r L_r/2``, ``M_rr``)
and of the sensors, estimator and servo (their matrices and gains).  The tests check each
one against the workbench's CasADi expressions at random states.

- :class:`IdealLoopRhs`: the ideal continuous closed loop (perfect acceleration servo,
  ideal sensors) with a linear law or the paper's Eq. 28 law plus joint regulation:
  ``ddq_r = u(x)``, ``M_ff ddq_f = (c sin q_r dq_r² − c cos q_r ddq_r) φ(L) − B_f dq_f − K_ff q_f``
  (Eqs. 14–18 with the joint acceleration prescribed, Eq. 22).
- :class:`PlantRhs`: the realistic loop's plant — mechanics of Eq. 14 with the joint torque
  of the DC motor, the armature ``L_a di/dt = V − R_a i − K_e n_m dq_r``, and the sensors'
  analog filters.
- :func:`per_sample_solve_ivp_loop`: the realistic sampled-data loop as a straightforward
  Python loop that calls :func:`scipy.integrate.solve_ivp` once per sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..controller import Eq28Law, LinearLaw, VibrationLaw
from ..errors import InputError
from ..model import FsmsModel

Array = NDArray[np.float64]


def _minv(model: FsmsModel) -> Array:
    """Symmetrised ``M_ff^{-1}`` (the beam's mass matrix with the tip mass, Eq. 17)."""
    m = np.linalg.inv(model.M_ff_locked)
    return 0.5 * (m + m.T)


def _check_disturbance(kind: str) -> None:
    if kind not in ("pluck", "none"):
        raise InputError(f"disturbance = {kind!r}: the numpy peers implement 'pluck' and 'none' only")


# --------------------------------------------------------------------------- ideal continuous loop
@dataclass(frozen=True, eq=False)
class IdealLoopRhs:
    """``dx/dt`` of the ideal continuous closed loop in numpy (see module docstring).

    Parameters
    ----------
    model
        The FSMS model.
    law
        A :class:`~fsms_design.controller.LinearLaw` or :class:`~fsms_design.controller.Eq28Law`.
    """

    model: FsmsModel
    law: VibrationLaw

    def __post_init__(self) -> None:
        if not isinstance(self.law, LinearLaw | Eq28Law):
            raise InputError(f"law {type(self.law).__name__}: the numpy right-hand side implements "
                             "LinearLaw and Eq28Law")

    @cached_property
    def _data(self) -> dict[str, Any]:
        m = self.model
        minv = _minv(m)
        tip = m.tip
        law = self.law
        out: dict[str, Any] = {
            "n": m.n, "c": m.coupling, "minv_tip": minv @ tip, "minv_k": minv @ m.K_ff, "minv_b": minv @ m.B_f,
            "x_ref": np.asarray(law.x_ref, float),
        }
        if isinstance(law, Eq28Law):
            tt = float(tip @ tip)
            scale = 1.0 / (m.coupling * tt)
            out.update(eq28=True, gp=scale * (tip @ law.G_P), gd=scale * (tip @ law.G_D),
                       reg=np.asarray(law.regulation, float))
        else:
            out.update(eq28=False, k=np.asarray(law.K, float))
        return out

    def command(self, x: Array) -> float:
        """The law's joint-acceleration demand at state ``x`` [rad/s²] (no singularity guard)."""
        d = self._data
        n = d["n"]
        if d["eq28"]:
            along = d["gp"] @ x[1 : n + 1] + d["gd"] @ x[n + 2 :] + math.sin(x[0]) * x[n + 1] ** 2
            return float(along / math.cos(x[0]) - d["reg"] @ (x - d["x_ref"]))
        return float(-d["k"] @ (x - d["x_ref"]))

    def __call__(self, t: float, x: Array) -> Array:
        """``dx/dt`` at time ``t`` [s] and state ``x`` (signature of ``solve_ivp``)."""
        d = self._data
        n = d["n"]
        c = d["c"]
        acc = self.command(x)
        q_r, dq_r = x[0], x[n + 1]
        out = np.empty_like(x)
        out[: n + 1] = x[n + 1 :]
        out[n + 1] = acc
        out[n + 2 :] = (c * math.sin(q_r) * dq_r**2 - c * math.cos(q_r) * acc) * d["minv_tip"] \
            - d["minv_b"] @ x[n + 2 :] - d["minv_k"] @ x[1 : n + 1]
        return out


# --------------------------------------------------------------------------- realistic plant
@dataclass(frozen=True, eq=False)
class PlantRhs:
    """``dξ/dt`` of the realistic loop's plant and analog sensor filters, in numpy.

    ``ξ = [q_r, q_f, dq_r, dq_f, i_a, z]`` with ``z`` the seven analog filter states of
    :mod:`fsms_design.sensors`; the voltage ``V`` [V] and tip force ``F`` [N] are held.

    Parameters
    ----------
    model
        The FSMS model.
    sensors
        The :class:`~fsms_design.sensors.SensorSuite` whose filters are integrated.
    """

    model: FsmsModel
    sensors: Any

    @cached_property
    def _data(self) -> dict[str, Any]:
        m = self.model
        rig = m.rig
        minv = _minv(m)
        u = minv @ m.tip
        r = self.sensors.rates
        mot = rig.motor
        return {
            "n": m.n, "minv": minv, "u": u, "g": float(m.tip @ u), "tip": m.tip, "c": m.coupling, "k": m.K_ff,
            "b": m.B_f, "m_rr": m.M_rr, "b_r": rig.link.viscous_friction, "f_c": rig.link.coulomb_friction,
            "v_c": rig.simulation.coulomb_velocity, "k_drive": mot.gear_ratio * mot.torque_constant,
            "r_a": mot.resistance, "l_a": mot.inductance, "k_emf": mot.back_emf_constant * mot.gear_ratio,
            "lam_z": np.asarray(self.sensors.lam, float), "strain": np.asarray(self.sensors.strain_matrix, float),
            "w_t": r["tach"], "w_s": r["strain"], "w_c": r["highpass"],
            "aa_k": self.sensors.antialias_orders, "aa_start": self.sensors.antialias_starts,
            "aa_p": np.asarray(self.sensors.antialias_pole, float),
        }

    def __call__(self, t: float, xi: Array, voltage: float, f_tip: float = 0.0) -> Array:
        """``dξ/dt`` (signature of ``solve_ivp`` with ``args=(voltage, f_tip)``)."""
        d = self._data
        n = d["n"]
        q_r, q_f, dq_r, dq_f, cur = xi[0], xi[1 : n + 1], xi[n + 1], xi[n + 2 : 2 * n + 2], xi[2 * n + 2]
        z = xi[2 * n + 3 :]
        tau = d["k_drive"] * cur
        if d["f_c"] != 0.0:
            tau -= d["f_c"] * math.tanh(dq_r / d["v_c"])
        mc = d["c"] * math.cos(q_r)
        # Eq. 14 by block elimination with the constant M_ff (velocity terms in the flexible rows, Eq. 18)
        r_f = (f_tip + d["c"] * math.sin(q_r) * dq_r**2) * d["tip"] - d["b"] @ dq_f - d["k"] @ q_f
        ddq_r = (tau - d["b_r"] * dq_r - mc * (d["u"] @ r_f)) / (d["m_rr"] - mc * mc * d["g"])
        ddq_f = d["minv"] @ r_f - mc * d["u"] * ddq_r
        di = (voltage - d["r_a"] * cur - d["k_emf"] * dq_r) / d["l_a"]
        a_tip = float(d["tip"] @ ddq_f)
        out = np.empty_like(xi)
        out[: n + 1] = xi[n + 1 : 2 * n + 2]
        out[n + 1] = ddq_r
        out[n + 2 : 2 * n + 2] = ddq_f
        out[2 * n + 2] = di
        lz = d["lam_z"]
        out[2 * n + 3] = lz[0] * z[0] + d["w_t"] * dq_r
        out[2 * n + 4 : 2 * n + 7] = lz[1:4] * z[1:4] + d["w_s"] * (d["strain"] @ q_f)
        out[2 * n + 7] = lz[4] * z[4] + a_tip
        out[2 * n + 8] = lz[5] * z[5] + a_tip - d["w_c"] * z[4]
        out[2 * n + 9] = lz[6] * z[6] + z[5]
        w = z[7:]
        if w.size:  # anti-alias filters: k_c identical real poles per channel, fed by the conditioned signal
            raw = np.array([q_r, z[0], z[1], z[2], z[3], z[6]])
            dw = out[2 * n + 10 :]
            for c, (k, i0) in enumerate(zip(d["aa_k"], d["aa_start"], strict=True)):
                if k:
                    stage_in = np.r_[raw[c], w[i0 : i0 + k - 1]]
                    dw[i0 : i0 + k] = d["aa_p"][c] * (stage_in - w[i0 : i0 + k])
        return out


def channel_signals(sensors: Any, xi: Array, n: int) -> Array:
    """The six signals the AD converter sees [engineering units]: anti-alias outputs, or the conditioned chain."""
    z = xi[2 * n + 3 :]
    raw = np.array([xi[0], z[0], z[1], z[2], z[3], z[6]])
    w = z[7:]
    return np.array([w[i0 + k - 1] if k else raw[c] for c, (k, i0) in
                     enumerate(zip(sensors.antialias_orders, sensors.antialias_starts, strict=True))])


# --------------------------------------------------------------------------- per-sample solve_ivp loop
@dataclass(frozen=True)
class PeerRun:
    """What :func:`per_sample_solve_ivp_loop` computed, one row per sample.

    Attributes
    ----------
    states
        Mechanical states ``(N, 2n+2)`` at the samples (before each sample's update).
    adc_volts
        The six AD converter readings [V] (quantised), ``(N, 6)``.
    voltage
        Amplifier voltage held over each sample [V], ``(N,)``.
    """

    states: Array
    adc_volts: Array
    voltage: Array


def _check_peer_loop(loop: Any) -> None:
    """Refuse the loops the plain peer does not model (one line each)."""
    _check_disturbance(loop.spec.disturbance.kind)
    if loop.m_servo != 1:
        raise InputError("servo.sample_time: the per-sample peer runs the servo at the loop's sample time only")
    if loop.spec.plant_model.rig.motor.current_limit is not None:
        raise InputError("motor.current_limit: the per-sample peer has no current limit")


def _pid_voltage(sv: Any, ts: float, v_max: float, a: float, e: float, w_ref: float, w_meas: float,
                 z_int: float) -> tuple[float, float]:
    """One PID step with feed-forward and back-calculation anti-windup: (saturated voltage, new integrator)."""
    w_mid = w_ref + 0.5 * ts * a
    v = sv.kp * e + z_int + sv.kd * (w_ref - w_meas) + sv.kv * w_mid + sv.ka * a
    if sv.kc:
        v += sv.kc * math.tanh(w_mid / sv.coulomb_velocity)
    v_sat = min(max(v, -v_max), v_max)
    return v_sat, z_int + ts * (sv.ki * e + (v_sat - v) / sv.tracking_time)


def per_sample_solve_ivp_loop(loop: Any, law: VibrationLaw, *, rtol: float, atol: float,
                              method: str = "RK45") -> PeerRun:
    """The realistic sampled-data loop as a plain Python loop around ``solve_ivp``.

    Every sample ``t_k = k Ts``, as the workbench's loop (:mod:`fsms_design.sim`): read the six channels
    (clean voltages plus the *same* seeded noise as the workbench, 12-bit AD conversion), update the
    estimator, evaluate the law (numpy), limit the acceleration, run the PID (:func:`_pid_voltage`),
    DA-convert and saturate the voltage, integrate the plant and analog filters over the sample with
    ``solve_ivp`` (voltage held) and the reference generator.

    Parameters
    ----------
    loop
        The workbench's :class:`~fsms_design.sim.RealisticLoop` of the spec (its sensors, estimator, servo
        gains, initial carry and noise inputs are reused: both simulate the same rig, noise and controller).
    law
        The vibration law (``command(x_hat, t)`` is called, as the plain Python loop does).
    rtol, atol, method
        ``solve_ivp`` settings.

    Returns
    -------
    PeerRun
        States, converter readings and voltages at the samples.
    """
    _check_peer_loop(loop)
    model = loop.spec.plant_model
    n, mot, ts = model.n, model.rig.motor, loop.ts
    sens, est, sv = loop.sensors, loop.estimator, loop.servo
    g = np.asarray(sens.gains, float)
    a_lim, v_max, k_amp = model.rig.servo.acceleration_limit, loop.plant.max_voltage, mot.amplifier_gain
    rhs = PlantRhs(model, sens)
    inputs = loop.inputs()
    c0 = loop.carry0()
    xi = np.array(c0[: 2 * n + 3 + sens.n_chain], float)
    q_ref, w_ref, z_int, u_prev = float(c0[-5]), 0.0, 0.0, 0.0
    s: Array | None = None
    law.reset()
    m = inputs.shape[0]
    out, readings, voltages = np.empty((m, 2 * n + 2)), np.empty((m, 6)), np.empty(m)
    for k in range(m):
        t = float(inputs[k, 0])
        out[k] = xi[: 2 * n + 2]
        volts = g * channel_signals(sens, xi, n) + inputs[k, 1:7]
        reading, _ = sens.adc.convert_numpy(volts)
        readings[k], y = reading, reading / g
        s = est.init(y) if s is None else est.update(s, y, u_prev)
        x_hat = est.estimate(s, y)
        a = min(max(float(law.command(x_hat, t)), -a_lim), a_lim)
        v_sat, z_int = _pid_voltage(sv, ts, v_max, a, q_ref - y[0], w_ref, y[1], z_int)
        dac_v, _ = sens.dac.convert_numpy(np.array([v_sat / k_amp]))
        voltage = min(max(k_amp * float(dac_v[0]), -mot.voltage_limit), mot.voltage_limit)
        voltages[k] = voltage
        sol = solve_ivp(rhs, (t, t + ts), xi, method=method, args=(voltage, 0.0), rtol=rtol, atol=atol)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp failed at t = {t:.6g} s: {sol.message}")
        xi = sol.y[:, -1]
        q_ref, w_ref = q_ref + ts * w_ref + 0.5 * ts * ts * a, w_ref + ts * a
        u_prev = a
    return PeerRun(out, readings, voltages)
