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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..controller import VibrationLaw
from ..frozen import readonly
from ..model import FsmsModel
from ..numerics import accel_step
from ..plant import motor_effort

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
        RK4 substeps per sample; default :func:`~fsms_design.numerics.accel_substeps`.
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
