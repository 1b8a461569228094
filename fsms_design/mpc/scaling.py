"""Scaled coordinates of the MPC: the modal-energy map ``S``, the variable scales and the scaled model.

Why
---
The raw state is badly scaled: modal coordinates are ~1e-3 m while the joint angle is
~1 rad, and the beam frequencies span 15..2000 rad/s, so ``dq_f`` entries are up to 1e3
times the ``q_f`` ones.  A QP written in them is ill conditioned and OSQP hits its
iteration limit.

How
---
Every controller works in

    s = S (x − x_eq(q_r0)),   v = u / σ_u,

where ``S`` maps, block by block (:func:`modal_scaling`),

- ``q_r − q_r0``        → ``/ σ_q``,
- ``dq_r``              → ``/ σ_dq``,
- ``q_f, dq_f``         → modal energy coordinates ``(ω_k η_k, dη_k) / sqrt(2 E_ref)`` with
  ``η = Φ^T M_ff q_f`` (``Φ`` the mass-normalised locked modes, ``Φ^T M_ff Φ = I``,
  ``Φ^T K_ff Φ = diag(ω²)``),

``E_ref`` is the strain energy of a reference pluck (a static tip deflection
``deflection_scale`` made by a tip force, :func:`rest_energy_scale`), and ``(σ_q, σ_dq, σ_u)``
are the expected magnitudes of the joint angle, rate and acceleration for that pluck: the
peaks of the unconstrained LQR of the same weights, kept within ``[0.1, 1]`` of the limits
(:func:`variable_scales`).  The beam's modal energy ``E = ½ dq_f^T M_ff dq_f + ½ q_f^T K_ff q_f``
is then exactly ``E_ref · |s_beam|²`` and every entry of ``s`` and ``v`` is O(1) for a
disturbance of the reference size.  (Scaling the joint and input by their *limits* instead
fails on rigs whose limits are far above what the beam needs — a slow beam under a strong
motor leaves the relevant motion at ~1e-3 and the effort weight at ~1e6; OSQP then stalls.)
In these coordinates the linear prediction model (:func:`scaled_linear_model`) is block
diagonal (joint block plus one 2×2 block per mode, coupled only through ``v``): ``Φ``
decouples ``M_ff``, ``K_ff`` and ``B_f`` (``B_f`` is built from ``Φ``, see :mod:`fsms_design.model`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..linearize import LinearModel
from ..model import FsmsModel, state_names
from ..numerics import pluck_state, tip_compliance
from .weights import dare, lqr_gain

if TYPE_CHECKING:
    from .description import MpcDescription

Array = NDArray[np.float64]

#: Lower bound of the variable scales as a fraction of their limits (see :func:`variable_scales`).
SCALE_FLOOR = 0.1


def rest_energy_scale(model: FsmsModel, deflection: float) -> float:
    """Strain energy of a static tip deflection ``deflection`` made by a tip force [J].

    ``q_f = K_ff⁻¹ φ(L) F`` gives ``w = φ^T K_ff⁻¹ φ F``, hence ``V = ½ w² / (φ^T K_ff⁻¹ φ)``.
    """
    return 0.5 * deflection**2 / tip_compliance(model)


def modal_scaling(model: FsmsModel, energy_scale: float, sigma_q: float, sigma_dq: float) -> tuple[Array, Array]:
    """``S`` and ``S⁻¹`` for joint-angle and joint-rate scales (beam: modal energy coordinates)."""
    n = model.n
    nx = 2 * n + 2
    omega, phi = model.locked_modes
    to_eta = phi.T @ model.M_ff_locked  # η = Φ^T M_ff q_f
    e = math.sqrt(2.0 * energy_scale)
    s = np.zeros((nx, nx))
    s[0, 0] = 1.0 / sigma_q
    s[1 : n + 1, 1 : n + 1] = np.diag(omega) @ to_eta / e
    s[n + 1, n + 1] = 1.0 / sigma_dq
    s[n + 2 :, n + 2 :] = to_eta / e
    t = np.zeros((nx, nx))  # exact inverse: (Φ^T M_ff)⁻¹ = Φ
    t[0, 0] = sigma_q
    t[1 : n + 1, 1 : n + 1] = e * phi @ np.diag(1.0 / omega)
    t[n + 1, n + 1] = sigma_dq
    t[n + 2 :, n + 2 :] = e * phi
    return s, t


def variable_scales(desc: MpcDescription) -> tuple[float, float, float]:
    """Scales ``(σ_q, σ_dq, σ_u)`` of the joint angle [rad], rate [rad/s] and input [rad/s²].

    The *expected magnitudes*: the peaks of the unconstrained, saturated LQR of the same
    weights after the reference pluck (a static tip deflection ``deflection_scale``),
    each kept within ``[SCALE_FLOOR, 1] = [0.1, 1]`` of its limit.  With limits far above
    what the disturbance needs (a slow beam, a strong motor), scaling by the limits would
    leave the relevant joint motion and input at ~1e-3 and the effort weight at ~1e6, which
    stalls OSQP; scaled by the expected magnitudes every variable and weight is O(1).  The
    floor keeps the large transients (recovery from beyond a stop, where the input runs
    at its limit) within an order of magnitude too: measured over four rigs, floors of
    1e-3, 0.03 and 0.1 gave the same closed loops and 0.1 the fewest OSQP iterations.
    """
    lim = desc.limit_scales
    a, b, q, r = desc.problem_for(lim, desc.effort_weight_value)
    k = lqr_gain(a, b, dare(a, b, q, r), r)[0]
    s_lim, _ = modal_scaling(desc.model, desc.energy_scale, lim[0], lim[1])
    x0 = pluck_state(desc.model, desc.deflection_scale_value, desc.q_r0)
    s = s_lim @ (x0 - desc.x_eq)
    n = desc.n
    omega1 = float(desc.model.locked_modes[0][0])
    ts = desc.settings.sample_time
    steps = min(20000, math.ceil(10.0 / (desc.settings.damping_target * omega1 * ts)))
    peak = np.zeros(3)
    for _ in range(steps):
        v = float(np.clip(-(k @ s), -1.0, 1.0))
        peak = np.maximum(peak, [abs(s[0]), abs(s[n + 1]), abs(v)])
        s = a @ s + b[:, 0] * v
    return tuple(float(lm * np.clip(pk, SCALE_FLOOR, 1.0)) for lm, pk in zip(lim, peak, strict=True))


def scaled_state_names(n: int) -> tuple[str, ...]:
    """Names of the scaled state ``s``: ``s_q_r``, ``s_eta1..n``, ``s_dq_r``, ``s_deta1..n``.

    The beam entries are modal energy coordinates (``η`` of the locked modes), not ``q_f``.
    """
    return tuple("s_" + nm.replace("q_f", "eta") for nm in state_names(n))


def scaled_linear_model(desc: MpcDescription, a: Array, b: Array) -> LinearModel:
    """The scaled, ZOH-discretised design model ``s⁺ = A_d s + B_d v`` as a labelled :class:`LinearModel`.

    Outputs are the scaled states (``C = I``, ``D = 0``); every signal is dimensionless
    (``s`` and ``v = ddq_r/σ_u`` are O(1) by construction); ``sample_time`` is the MPC's ``Ts``.
    """
    nx = desc.nx
    names = scaled_state_names(desc.n)
    ones = ("1",) * nx
    return LinearModel(
        kind="design", q_r0=desc.q_r0, n=desc.n, A=a, B=b, C=np.eye(nx), D=np.zeros((nx, 1)),
        states=names, inputs=("v",), outputs=names, state_units=ones, input_units=("1",), output_units=ones,
        sample_time=desc.settings.sample_time,
    )
