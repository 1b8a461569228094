"""Options shared by the gain-synthesis methods (one frozen description, checked when built)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from ..errors import InputError

#: Methods of :func:`fsms_design.design.tune`, in the order of the documentation.
METHODS: tuple[str, ...] = ("imsc", "place", "lqr", "lmi")

#: ``|cos q_r0|`` below which a design is refused (see :attr:`DesignOptions.min_cos_angle`).
DEFAULT_MIN_COS = 0.1


def _bad(name: str, value: object, expected: str) -> InputError:
    return InputError(f"options.{name} = {value!r}: expected {expected}")


def _check_number(name: str, v: object, *, low: float | None = None, high: float | None = None,
                  low_open: bool = True, high_open: bool = True, optional: bool = False) -> None:
    if v is None and optional:
        return
    lo = "" if low is None else (f"> {low:g}" if low_open else f">= {low:g}")
    hi = "" if high is None else (f"< {high:g}" if high_open else f"<= {high:g}")
    expected = "a finite number " + " and ".join(p for p in (lo, hi) if p)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _bad(name, v, expected.strip())
    if low is not None and (v <= low if low_open else v < low):
        raise _bad(name, v, expected.strip())
    if high is not None and (v >= high if high_open else v > high):
        raise _bad(name, v, expected.strip())


def _check_range(name: str, v: object, *, positive: bool) -> None:
    if v is None:
        return
    ok = (isinstance(v, tuple | list) and len(v) == 2
          and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v)
          and v[0] <= v[1] and (not positive or v[0] > 0))
    if not ok:
        what = "positive " if positive else ""
        raise _bad(name, v, f"a pair (low, high) of finite {what}numbers with low <= high")


@dataclass(frozen=True)
class DesignOptions:
    """Options of the design methods (all SI; defaults are relative to the rig).

    Attributes
    ----------
    joint_bandwidth
        Natural frequency of the slow joint regulation [rad/s]; ``None`` means
        ``joint_bandwidth_ratio * omega_1`` (first locked beam mode).  Every method regulates
        the joint so it does not drift (DESIGN.md item 4).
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
        of joint motion.  At 0.1 (|q_r0| within 84.3 deg of the axis) the gains are ten times
        those at ``q_r0 = 0`` and a joint excursion of 0.1 rad changes the authority by 100 %:
        beyond that a linear design is meaningless.
    """

    joint_bandwidth: float | None = None
    joint_bandwidth_ratio: float = 0.1
    joint_damping: float = 0.7
    joint_compensation: bool = True
    target_frequencies: tuple[float, ...] | None = None
    frequency_scale: float = 1.0
    lqr_modes: str = "least"
    lqr_kinetic_weight: float = 10.0
    mass_range: tuple[float, float] | None = None
    mass_tolerance: float = 0.1
    angle_range: tuple[float, float] | None = None
    angle_tolerance: float = 0.2
    decay_rate: float | None = None
    max_radius: float | None = None
    radius_factor: float = 2.0
    grid_points: int = 21
    lmi_margin: float = 1.0e-3
    lmi_refinements: int = 3
    lmi_solver: str = "CLARABEL"
    min_cos_angle: float = DEFAULT_MIN_COS

    def __post_init__(self) -> None:
        _check_number("joint_bandwidth", self.joint_bandwidth, low=0.0, optional=True)
        _check_number("joint_bandwidth_ratio", self.joint_bandwidth_ratio, low=0.0, high=1.0)
        _check_number("joint_damping", self.joint_damping, low=0.0, high=1.0)
        if not isinstance(self.joint_compensation, bool):
            raise _bad("joint_compensation", self.joint_compensation, "true or false")
        if self.target_frequencies is not None:
            tf = self.target_frequencies
            if not isinstance(tf, tuple | list) or not tf:
                raise _bad("target_frequencies", tf, "a list of positive frequencies [rad/s], one per mode")
            for x in tf:
                _check_number("target_frequencies", x, low=0.0)
            object.__setattr__(self, "target_frequencies", tuple(float(x) for x in tf))
        _check_number("frequency_scale", self.frequency_scale, low=0.0)
        if self.lqr_modes not in ("least", "all"):
            raise _bad("lqr_modes", self.lqr_modes, "'least' or 'all'")
        _check_number("lqr_kinetic_weight", self.lqr_kinetic_weight, low=0.0)
        _check_range("mass_range", self.mass_range, positive=True)
        _check_number("mass_tolerance", self.mass_tolerance, low=0.0, high=1.0, low_open=False)
        _check_range("angle_range", self.angle_range, positive=False)
        _check_number("angle_tolerance", self.angle_tolerance, low=0.0, high=math.pi / 2, low_open=False)
        _check_number("decay_rate", self.decay_rate, low=0.0, optional=True)
        _check_number("max_radius", self.max_radius, low=0.0, optional=True)
        _check_number("radius_factor", self.radius_factor, low=1.0)
        gp = self.grid_points
        if isinstance(gp, bool) or not isinstance(gp, int) or not 2 <= gp <= 201:
            raise _bad("grid_points", self.grid_points, "an integer in [2, 201]")
        _check_number("lmi_margin", self.lmi_margin, low=0.0, high=0.1, low_open=False)
        if isinstance(self.lmi_refinements, bool) or not isinstance(self.lmi_refinements, int) \
                or not 0 <= self.lmi_refinements <= 10:
            raise _bad("lmi_refinements", self.lmi_refinements, "an integer in [0, 10]")
        if self.lmi_solver not in ("CLARABEL", "SCS"):
            raise _bad("lmi_solver", self.lmi_solver, "'CLARABEL' or 'SCS'")
        _check_number("min_cos_angle", self.min_cos_angle, low=0.0, high=1.0)

    def to_json(self) -> dict[str, Any]:
        """Plain dict of every option (recorded in a result's ``info``)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}
