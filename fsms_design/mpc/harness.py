"""An *ideal* sampled loop for checking MPC designs: full state, perfect acceleration servo.

This is not the realistic simulator (motor, servo, sensors, estimator live in
``fsms_design.simulate``).  It closes a :class:`~fsms_design.controller.VibrationLaw`
around the **nonlinear** acceleration-driven model ``model.f_accel_dynamics`` (the joint
acceleration is imposed exactly, the beam follows Eq. 22 with the full ``M_fr(q_r)``
and ``N_fr`` terms), holding each command over the loop sample and integrating it with
fixed-step RK4 substeps (``h ≤ 0.25/ω_max``, ω_max the highest locked-beam frequency, so the
RK4 amplitude error per step is below ``(ωh)^6/144 ≈ 2e-6``).  It also reports the
quasi-static armature voltage and current the demanded motion needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..controller import VibrationLaw
from ..frozen import readonly
from ..model import FsmsModel
from ..numerics import rk4, substep_count

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IdealLoopResult:
    """Closed-loop trajectory of :func:`ideal_accel_loop`.

    Attributes
    ----------
    t
        Sample times ``(K+1,)`` [s].
    x
        States ``(K+1, 2n+2)`` at the samples (state order of DESIGN.md).
    u
        Commands ``(K,)`` held over each sample [rad/s²].
    voltage, current
        Quasi-static armature voltage [V] and current [A] at the start of each sample
        (``V = R_a i + K_e n_m dq_r``, ``i = τ/(n_m K_t)``, ``τ`` from the joint row of Eq. 14).
    status
        ``"ok"`` or ``"diverged"`` (non-finite state: the run stops and keeps what it computed).
    """

    t: Array
    x: Array
    u: Array
    voltage: Array
    current: Array
    status: str

    def __post_init__(self) -> None:
        for name in ("t", "x", "u", "voltage", "current"):
            object.__setattr__(self, name, readonly(getattr(self, name)))


def substeps_for(model: FsmsModel, dt: float) -> int:
    """RK4 substeps per sample so that ``ω_max h ≤ 0.25`` (:func:`~fsms_design.numerics.substep_count`)."""
    return substep_count(model, dt, ratio=0.25, max_step=math.inf)


def rk4_accel(model: FsmsModel, x: ca.SX, ddq_r: ca.SX, dt: float, substeps: int) -> ca.SX:
    """The state after ``dt`` [s] of the nonlinear model with ``ddq_r`` held (no tip force).

    ``substeps`` classical RK4 steps of ``f_accel_dynamics(x, [ddq_r, 0])`` (Eq. 14 with the
    joint acceleration prescribed), symbolically.
    """
    f = model.f_accel_dynamics
    w = ca.vertcat(ddq_r, 0.0)
    return rk4(lambda y, _t: f(y, w), x, 0.0, dt / substeps, substeps)


def _step_function(model: FsmsModel, dt: float, substeps: int) -> ca.Function:
    x = ca.SX.sym("x", 2 * model.n + 2)
    u = ca.SX.sym("u")
    return ca.Function("accel_step", [x, u], [rk4_accel(model, x, u, dt, substeps)])


def accel_step(model: FsmsModel, dt: float, substeps: int | None = None) -> ca.Function:
    """CasADi ``x⁺ = F(x, ddq_r)``: one held sample of the nonlinear accel-driven model (RK4)."""
    return _step_function(model, float(dt), substeps or substeps_for(model, dt))


def motor_effort(model: FsmsModel, x: Array, u: float) -> tuple[float, float]:
    """Quasi-static armature voltage [V] and current [A] for state ``x`` and joint acceleration ``u``.

    The joint row of Eq. 14 gives the joint torque ``τ = M_rr u + M_rf(q_r) ddq_f + B_r dq_r
    + τ_c sign(dq_r)`` with ``ddq_f`` from the flexible rows (``f_accel_dynamics``).
    """
    n = model.n
    dx = model.accel_dynamics(x, u)
    rig = model.rig
    q_r, dq_r = float(x[0]), float(x[n + 1])
    tau = (model.M_rr * u + float(model.M_rf(q_r) @ dx[n + 2 :]) + rig.link.viscous_friction * dq_r
           + rig.link.coulomb_friction * float(np.sign(dq_r)))
    mot = rig.motor
    current = tau / (mot.gear_ratio * mot.torque_constant)
    voltage = mot.resistance * current + mot.back_emf_constant * mot.gear_ratio * dq_r
    return voltage, current


def ideal_accel_loop(model: FsmsModel, law: VibrationLaw, x0: Array, duration: float,
                     sample_time: float, *, substeps: int | None = None) -> IdealLoopResult:
    """Close ``law`` around the nonlinear accel-driven model with ideal state feedback.

    Parameters
    ----------
    model
        The nonlinear model.
    law
        Anything with ``reset()`` and ``command(x_hat, t)`` (reset here first).
    x0
        Initial state.
    duration
        Length of the run [s].
    sample_time
        Loop sample time [s] (commands held over it).
    substeps
        RK4 substeps per sample; default :func:`substeps_for`.
    """
    step = accel_step(model, sample_time, substeps)
    k_max = round(duration / sample_time)
    x = np.asarray(x0, float).copy()
    xs, us, vs, cs = [x.copy()], [], [], []
    law.reset()
    status = "ok"
    for k in range(k_max):
        u = float(law.command(x.copy(), k * sample_time))
        v, c = motor_effort(model, x, u)
        x = np.asarray(step(x, u), float).ravel()
        us.append(u)
        vs.append(v)
        cs.append(c)
        xs.append(x.copy())
        if not np.all(np.isfinite(x)):
            status = "diverged"
            break
    t = sample_time * np.arange(len(xs))
    return IdealLoopResult(t=t, x=np.array(xs), u=np.array(us), voltage=np.array(vs), current=np.array(cs),
                           status=status)
