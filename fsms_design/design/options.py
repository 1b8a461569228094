"""Options shared by the gain-synthesis methods (one frozen description, checked when built)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from ..checks import BOOL, FINITE, POSITIVE, ZETA, Check, Choice, Items, Pair, check_fields, setting
from ..errors import InputError

#: Methods of :func:`fsms_design.design.tune`, in the order of the documentation.
METHODS: tuple[str, ...] = ("imsc", "place", "lqr", "lmi")

#: ``|cos q_r0|`` below which a design is refused (see :attr:`DesignOptions.min_cos_angle`).
DEFAULT_MIN_COS = 0.1
#: An open fraction (0, 1).
_FRACTION = Check(low=0.0, high=1.0, low_open=True, high_open=True)


@dataclass(frozen=True)
class DesignOptions:
    """Options of the design methods (all SI; defaults are relative to the rig).

    Attributes
    ----------
    joint_bandwidth
        Natural frequency of the slow joint regulation [rad/s]; ``None`` means
        ``joint_bandwidth_ratio * omega_1`` (first locked beam mode).  Every method regulates
        the joint so it does not drift (docs/model.rst item 4).
    joint_bandwidth_ratio
        Default joint bandwidth as a fraction of ``omega_1`` [1], well below the beam.
    joint_damping
        Damping ratio of the joint pair [1] (IMSC, place; LQR reaches at least 1/sqrt 2).
    joint_compensation
        IMSC only: regulate the beam-corrected joint coordinate so that the joint loop leaves
        the IMSC flexible poles exactly where Eq. 28 puts them (``True``), or plain PD on
        ``q_r`` that perturbs them slightly (``False``, reported).
    target_frequencies
        Closed-loop natural frequency per flexible mode [rad/s] (IMSC, place); ``None`` keeps
        the open-loop locked-joint frequencies times ``frequency_scale``.
    frequency_scale
        Factor on the kept frequencies [1].
    lqr_modes
        ``"least"``: one scalar weight, searched so the least-damped flexible mode reaches
        the target; ``"all"``: one weight per mode, searched so every mode reaches it.
    lqr_kinetic_weight
        Relative weight of the modal kinetic energy against the potential energy in the LQR
        state weight [1].  With 1 (plain total energy) the reachable damping saturates early
        for n > 1 (about 0.44 for three modes on ``unitau``); weighting the kinetic energy
        (which the joint can dissipate directly) reaches higher targets.
    mass_range
        LMI: range of the link (payload) mass [kg]; ``None`` means nominal ``*(1 -+ mass_tolerance)``.
    mass_tolerance
        LMI: default relative payload uncertainty [1].
    angle_range
        LMI: range of the joint angle [rad]; ``None`` means ``q_r0 -+ angle_tolerance``.
    angle_tolerance
        LMI: default joint-angle half range [rad].
    decay_rate
        LMI: minimum decay rate ``-Re(lambda)`` of every pole [1/s]; ``None`` means
        ``0.5 * min(zeta * omega_1, joint_damping * joint_bandwidth)``.
    max_radius
        LMI: maximum pole modulus [rad/s]; ``None`` means ``radius_factor`` times the highest
        flexible frequency over the uncertain set.
    radius_factor
        LMI: default radius as a multiple of that frequency [1].
    grid_points
        LMI: grid points per uncertain axis for the a-posteriori eigenvalue check.
    lmi_margin
        LMI: the cone is imposed at ``zeta + lmi_margin`` so that solver tolerances cannot put
        a verified pole below the target [1].
    lmi_refinements
        LMI: how many times the worst grid point may be added as a vertex and the LMIs solved
        again when the grid check fails (the rig is not affine in the payload mass).
    lmi_solver
        ``"CLARABEL"`` or ``"SCS"``.
    min_cos_angle
        Smallest ``|cos q_r0|`` accepted [1].  The coupling row ``M_rf`` is proportional to
        ``cos q_r0`` (Eq. 16), so every gain and the joint acceleration per millimetre grow
        like ``1/|cos q_r0|``; and the control authority changes by ``|tan q_r0|`` per radian
        of joint motion.  At 0.1 (``|q_r0|`` within 84.3 deg of the axis) the gains are ten times
        those at ``q_r0 = 0`` and a joint excursion of 0.1 rad changes the authority by 100 %:
        beyond that a linear design is meaningless.
    """

    joint_bandwidth: float | None = setting("rad/s", POSITIVE, "joint regulation bandwidth (absent: ratio * omega_1)",
                                            optional=True)
    joint_bandwidth_ratio: float = setting("1", _FRACTION, "default joint bandwidth / omega_1", default=0.1)
    joint_damping: float = setting("1", ZETA, "damping ratio of the joint pair", default=0.7)
    joint_compensation: bool = setting("", BOOL, "IMSC: regulate the beam-corrected joint coordinate", default=True)
    target_frequencies: tuple[float, ...] | None = setting(
        "rad/s", Items(POSITIVE), "closed-loop frequency per flexible mode (absent: the open-loop ones)", optional=True)
    frequency_scale: float = setting("1", POSITIVE, "factor on the kept frequencies", default=1.0)
    lqr_modes: str = setting("", Choice(("least", "all")), "LQR: the least-damped mode or every mode", default="least")
    lqr_kinetic_weight: float = setting("1", POSITIVE, "LQR: kinetic against potential energy weight", default=10.0)
    mass_range: tuple[float, float] | None = setting(
        "kg", Pair(POSITIVE), "LMI: link mass range (absent: nominal -+ mass_tolerance)", optional=True)
    mass_tolerance: float = setting("1", Check(low=0.0, high=1.0, high_open=True),
                                    "LMI: default relative payload uncertainty", default=0.1)
    angle_range: tuple[float, float] | None = setting(
        "rad", Pair(FINITE), "LMI: joint angle range (absent: q_r0 -+ angle_tolerance)", optional=True)
    angle_tolerance: float = setting("rad", Check(low=0.0, high=math.pi / 2, high_open=True),
                                     "LMI: default joint-angle half range", default=0.2)
    decay_rate: float | None = setting("1/s", POSITIVE, "LMI: minimum decay rate of every pole", optional=True)
    max_radius: float | None = setting("rad/s", POSITIVE, "LMI: maximum pole modulus", optional=True)
    radius_factor: float = setting("1", Check(low=1.0, low_open=True), "LMI: default radius / highest frequency",
                                   default=2.0)
    grid_points: int = setting("1", Check(low=2, high=201, integer=True), "LMI: grid points per uncertain axis",
                               default=21)
    lmi_margin: float = setting("1", Check(low=0.0, high=0.1, high_open=True), "LMI: margin on the damping cone",
                                default=1.0e-3)
    lmi_refinements: int = setting("1", Check(low=0, high=10, integer=True), "LMI: worst-point refinements",
                                   default=3)
    lmi_solver: str = setting("", Choice(("CLARABEL", "SCS")), "LMI: conic solver", default="CLARABEL")
    min_cos_angle: float = setting("1", _FRACTION, "smallest |cos q_r0| accepted", default=DEFAULT_MIN_COS)

    def __post_init__(self) -> None:
        check_fields(self, "options.", InputError)

    def to_json(self) -> dict[str, Any]:
        """Plain dict of every option (recorded in a result's ``info``)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}
