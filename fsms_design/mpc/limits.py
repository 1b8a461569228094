"""Joint-side actuator limits of the MPC, derived from the DC motor, the amplifier and the joint friction.

At joint rate ``ω`` the armature sees ``V = R_a i + K_e n_m ω`` (quasi-static: the electrical
time constant ``L_a/R_a`` is far below the MPC sample time), with ``V`` at most the drive
voltage ``V_lim = min(V_supply, k_amp · dac_range)`` the realistic loop can apply
(:func:`~fsms_design.plant.drive_voltage`) and ``i`` at most the current limit.  The joint row
of Eq. 14 reads ``M_rr ddq_r + M_rf ddq_f + B_r dq_r + τ_c sign(dq_r) = τ``.  From these:

- :func:`usable_joint_rate`: the rate at which the torque less a reserve only balances the friction;
- :func:`motor_limits`: the rate limit in use and the acceleration limit ``a_max`` it leaves;
- :func:`amplifier_headroom`: what is left of the voltage and current limits for the motion
  after the Coulomb-friction reserve (the denominators of the soft amplifier limits, :mod:`.soft`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import Mpc
from ..errors import ConfigError
from ..model import FsmsModel
from ..plant import drive_voltage


@dataclass(frozen=True)
class MotorLimits:
    """Joint-side actuator limits derived from the DC motor and the amplifier.

    Attributes
    ----------
    rate_limit
        Joint rate limit used [rad/s].
    no_load_rate
        ``V / (K_e n_m)``: the joint rate at which the back-emf uses the whole supply [rad/s].
    current
        Current available at the rate limit, ``min((V − K_e n_m ω_max)/R_a, I_max)`` [A].
    torque
        Peak joint torque at the rate limit, ``n_m K_t · current`` [N m].
    accel_limit
        ``((1 − margin) · torque − B_r ω_max − τ_c) / M_rr`` [rad/s²].
    """

    rate_limit: float
    no_load_rate: float
    current: float
    torque: float
    accel_limit: float


def usable_joint_rate(model: FsmsModel, torque_margin: float = 0.0) -> float:
    """Joint rate at which the motor's torque, less the reserve, only balances the friction [rad/s].

    The available torque ``(1 − m) n_m K_t i(ω) − B_r ω − τ_c`` with
    ``i(ω) = min((V_lim − K_e n_m ω)/R_a, I_lim)`` falls linearly on each piece; its root is
    the smaller of the two pieces' roots.  Without friction and current limit it is the
    no-load rate ``V_lim/(K_e n_m)``; viscous friction lowers it (a direct drive with
    ``B_r`` comparable to ``n_m² K_t K_e/R_a`` loses half of it).

    Raises
    ------
    ConfigError
        If even at rest the torque less the reserve does not exceed the Coulomb friction.
    """
    mot, link = model.rig.motor, model.rig.link
    v_max = drive_voltage(model.rig)
    keep = 1.0 - torque_margin
    k_drive = mot.gear_ratio * mot.torque_constant
    stall = keep * k_drive * v_max / mot.resistance
    if mot.current_limit is not None:
        stall = min(stall, keep * k_drive * mot.current_limit)
    if stall <= link.coulomb_friction:
        raise ConfigError("link.coulomb_friction", link.coulomb_friction,
                          f"a friction torque below the motor's stall torque less the reserve ({stall:.4g} N m)")
    slope = keep * k_drive * mot.back_emf_constant * mot.gear_ratio / mot.resistance + link.viscous_friction
    rate = (keep * k_drive * v_max / mot.resistance - link.coulomb_friction) / slope
    if mot.current_limit is not None and link.viscous_friction > 0.0:
        rate = min(rate, (keep * k_drive * mot.current_limit - link.coulomb_friction) / link.viscous_friction)
    return float(rate)


def motor_limits(model: FsmsModel, settings: Mpc) -> MotorLimits:
    """The joint rate and acceleration limits the motor and amplifier allow.

    The current available at the rate limit is ``i_max = min((V_lim − K_e n_m ω_max)/R_a, I_lim)``
    and the peak joint torque ``τ_max = n_m K_t i_max``.  Reserving the fraction
    ``torque_margin`` of ``τ_max`` for the beam reaction ``M_rf ddq_f`` gives
    ``a_max = ((1 − margin) τ_max − B_r ω_max − τ_c) / M_rr`` (Eq. 15 for ``M_rr``).  Any
    ``|u| ≤ a_max`` at any ``|dq_r| ≤ ω_max`` is then within the voltage and current limits
    as long as the beam's reaction stays within the reserve; the soft amplifier limits
    (:func:`~fsms_design.mpc.soft.soft_function`) cover the rest.

    The default ``ω_max`` (``settings.rate_limit`` absent) is half the usable rate
    :func:`usable_joint_rate` (``V/(K_e n_m)`` for a frictionless joint), so ``a_max`` is at
    least half its value at rest.

    Raises
    ------
    ConfigError
        ``mpc.rate_limit`` when no acceleration is left at the rate limit (and no
        ``accel_limit`` is given).
    """
    mot, link = model.rig.motor, model.rig.link
    v_max = drive_voltage(model.rig)
    no_load = v_max / (mot.back_emf_constant * mot.gear_ratio)
    usable = usable_joint_rate(model, settings.torque_margin)
    rate = 0.5 * usable if settings.rate_limit is None else settings.rate_limit
    current = (v_max - mot.back_emf_constant * mot.gear_ratio * rate) / mot.resistance
    if mot.current_limit is not None:
        current = min(current, mot.current_limit)
    torque = mot.gear_ratio * mot.torque_constant * current
    avail = (1.0 - settings.torque_margin) * torque - link.viscous_friction * rate - link.coulomb_friction
    accel = avail / model.M_rr
    if settings.accel_limit is None and accel <= 0.0:
        raise ConfigError("mpc.rate_limit", rate,
                          f"a joint rate below the motor's usable range (< {usable:g} rad/s, where the "
                          "torque less the reserve still exceeds the joint friction)")
    return MotorLimits(rate_limit=rate, no_load_rate=no_load, current=current, torque=torque, accel_limit=accel)


def amplifier_headroom(model: FsmsModel) -> tuple[float, float | None]:
    """Voltage [V] and current [A] left for the motion after the Coulomb-friction reserve.

    The Coulomb torque ``τ_c`` flips with the sign of ``dq_r``; it is kept out of the soft
    limits as a reserve: ``V_lim − R_a i_c`` and ``I_lim − i_c`` with ``i_c = τ_c/(n_m K_t)``
    (``None`` for the current when the amplifier has no current limit).
    """
    rig = model.rig
    mot = rig.motor
    i_c = rig.link.coulomb_friction / (mot.gear_ratio * mot.torque_constant)
    current = None if mot.current_limit is None else mot.current_limit - i_c
    return drive_voltage(rig) - mot.resistance * i_c, current
