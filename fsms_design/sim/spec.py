"""What to simulate: :class:`SimulationSpec`, a frozen description checked when built."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import DURATION, FINITE, MAX_DURATION, SAMPLE_TIME, SEED, check_fields, check_sample_count, setting
from ..config import Rig
from ..controller import ServoGains, VibrationLaw, zero_law
from ..errors import ConfigError
from ..estimator import ESTIMATORS
from ..frozen import readonly
from ..model import FsmsModel
from ..plant import DisturbanceSpec, PlantOrder, initial_mechanical_state, truth_plant_modes

Array = NDArray[np.float64]
BACKENDS: tuple[str, ...] = ("auto", "compiled", "casadi", "python")
IDEAL_INTEGRATORS: tuple[str, ...] = ("rk4", "cvodes")


@dataclass(frozen=True, eq=False)
class SimulationSpec:
    """What to simulate: the design model, the law and the loop around them (docs/model.rst item 8).

    Parameters
    ----------
    model : FsmsModel
        The FSMS model (rig and mode count).
    law : VibrationLaw, optional
        The vibration law; ``None`` means none (the servo holds the joint).
    estimator : str, optional
        One of :data:`~fsms_design.estimator.ESTIMATORS` (realistic loop only).
    disturbance : DisturbanceSpec, optional
        The excitation (resolved against the rig's ``[disturbance]`` values).
    duration : float, optional
        Simulated time [s]; the samples are ``t_k = k Ts`` for ``t_k <= duration``.
    sample_time : float, optional
        ``Ts`` [s]; default ``rig.control.sample_time``.
    ideal : bool, optional
        Ideal sensors and a perfect acceleration servo.
    continuous : bool, optional
        With ``ideal`` and a law with a CasADi form: continuous-time closed loop (else sampled).
    ideal_integrator : {'rk4', 'cvodes'}, optional
        Continuous ideal loop: ``"rk4"`` (compiled fixed step) or ``"cvodes"`` (adaptive).
    seed : int, optional
        Seed of the sensor noise.
    q_r0 : float, optional
        Joint angle of the reference, of the estimator's linearisation and (without
        ``initial_state``) of the start [rad].
    backend : {'auto', 'compiled', 'casadi', 'python'}, optional
        ``auto`` (compiled if possible), ``compiled``, ``casadi`` (CasADi virtual machine) or
        ``python`` (the plain sample loop; the ideal loop is then sampled with a zero-order hold).
    initial_state : array_like, optional
        The mechanical state at ``t = 0``, ``x = [q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn]``
        (``2n + 2`` finite numbers, or ``2P + 2`` for the truth plant); it replaces the
        disturbance's (rest at ``q_r0``, deflected if a pluck).  A design-sized state is put
        into the plant's first ``n`` modes (the assumed-mode functions are nested, so the
        deflection is the same).  ``None``: the disturbance's.
    plant_modes : int, optional
        ``P >= n``: the truth plant's number of assumed modes (docs/model.rst item 8).  The model
        ``model`` (``n`` modes) is what the estimator and the law know; the plant the loop
        integrates and the sensors read has ``P``.  ``None``: the default rule
        (:func:`~fsms_design.plant.truth_plant_modes`: every beam mode below the Nyquist
        frequency, at least ``n + 3``, at most 12).
    plant_rig : Rig, optional
        The rig of the truth plant (mechanics, motor, sensors) when it is not the design's
        ``model.rig``: a rig drawn around the nominal one in a robustness study.  The
        estimator, the servo, the law and ``P`` stay those of ``model``.  ``None``: the
        design's rig.
    servo : ServoGains, optional
        The PID gains of the realistic loop's joint servo when they are not
        :func:`~fsms_design.controller.design_servo`'s for the model and the servo's sample
        time (e.g. gains optimised with the vibration law, ``tune --method optimize
        --servo``).  ``None``: the designed servo.  The ideal loops have a perfect servo and
        do not read it.

    Raises
    ------
    ConfigError
        A law of the wrong size, an unknown choice, a duration or sample time out of range,
        too many samples, a malformed ``initial_state`` or ``plant_modes``.

    Examples
    --------
    The default truth plant of a one-mode design at 1 ms has more modes than the design:

    >>> from fsms_design.config import load_rig
    >>> from fsms_design.model import FsmsModel
    >>> spec = SimulationSpec(FsmsModel(load_rig("unitau"), 1), duration=2.0)
    >>> spec.n_samples, spec.sample_time, spec.plant_order.modes >= 4
    (2001, 0.001, True)
    """

    model: FsmsModel
    law: VibrationLaw | None = None
    estimator: str = "kalman"
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    duration: float = setting("s", DURATION,
                              "simulated time (at least one sample time)", default=10.0)
    sample_time: float | None = setting("s", SAMPLE_TIME,
                                        "controller sample time Ts (default control.sample_time)", optional=True)
    ideal: bool = False
    continuous: bool = True
    ideal_integrator: str = "rk4"
    seed: int = setting("1", SEED, "seed of the sensor noise", default=0)
    q_r0: float = setting("rad", FINITE, "joint angle of the reference and the start", default=0.0)
    backend: str = "auto"
    initial_state: ArrayLike | None = None
    plant_modes: int | None = None
    plant_rig: Rig | None = None
    servo: ServoGains | None = None
    plant_order: PlantOrder = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.law is None:
            object.__setattr__(self, "law", zero_law(self.model.n))
        self._check_choices()
        if self.sample_time is None:
            object.__setattr__(self, "sample_time", self.model.rig.control.sample_time)
        for f in fields(self):  # numpy scalars are numbers too (check_fields wants Python ones)
            if not f.init:
                continue
            v = getattr(self, f.name)
            if "check" in f.metadata and isinstance(v, np.generic):
                object.__setattr__(self, f.name, v.item())
        check_fields(self)
        if self.duration < self.sample_time:
            raise ConfigError("duration", self.duration,
                              f"a number in [{self.sample_time:g}, {MAX_DURATION:g}] [s] (at least one sample time)")
        check_sample_count(self.duration, self.sample_time)  # the work cap (checks.MAX_SAMPLES)
        order = truth_plant_modes(self.model.rig, self.model.n, self.sample_time, self.plant_modes)
        object.__setattr__(self, "plant_order", order)
        object.__setattr__(self, "initial_state", self._checked_initial_state())
        object.__setattr__(self, "disturbance", self.disturbance.resolved(self.model))

    def _check_choices(self) -> None:
        """The law's state size and the named choices (estimator, backend, ideal integrator)."""
        size = 2 * self.model.n + 2
        got = getattr(self.law, "n_states", None)
        try:
            fits = int(got) == size  # type: ignore[arg-type]
        except (TypeError, ValueError):
            fits = False
        if not fits:
            raise ConfigError("law.n_states", got, f"{size} (2n + 2 for the model's n = {self.model.n} modes)")
        if self.servo is not None and not isinstance(self.servo, ServoGains):
            raise ConfigError("servo", type(self.servo).__name__, "a ServoGains (or None: the designed servo)")
        for key, value, choices in (("estimator", self.estimator, ESTIMATORS), ("backend", self.backend, BACKENDS),
                                    ("ideal_integrator", self.ideal_integrator, IDEAL_INTEGRATORS)):
            if value not in choices:
                raise ConfigError(key, value, f"one of {list(choices)}")

    def _checked_initial_state(self) -> Array | None:
        """``initial_state`` as a read-only plant state (``2P + 2`` finite numbers), or ``None``."""
        x = self.initial_state
        if x is None:
            return None
        n, p = self.model.n, self.plant_order.modes
        try:
            arr = np.array(x, dtype=float)
        except (TypeError, ValueError):
            arr = np.full(0, math.nan)
        if arr.shape not in ((2 * n + 2,), (2 * p + 2,)) or not np.all(np.isfinite(arr)):
            shown = arr.tolist() if arr.size else x  # a list prints on one line, an array may not
            plant = "" if n == p else f" (or {2 * p + 2} for the {p}-mode truth plant)"
            raise ConfigError("initial_state", shown, f"{2 * n + 2} finite numbers [q_r, q_f1..q_f{n}, dq_r, "
                                                      f"dq_f1..dq_f{n}] [rad, m, rad/s, m/s]{plant}")
        return readonly(embed_state(arr, p))

    @property
    def n_samples(self) -> int:
        """Number of samples ``floor(duration / Ts) + 1``."""
        return math.floor(self.duration / self.sample_time + 1e-9) + 1

    @cached_property
    def plant_model(self) -> FsmsModel:
        """The truth plant: :attr:`plant_rig` (default the design's rig) with ``P`` modes (the design
        model itself when that is the same)."""
        p = self.plant_order.modes
        rig = self.model.rig if self.plant_rig is None else self.plant_rig
        return self.model if p == self.model.n and rig == self.model.rig else FsmsModel(rig, p)

    @property
    def x0(self) -> Array:
        """The plant's mechanical state at ``t = 0``: :attr:`initial_state`, else the disturbance's (a new array)."""
        if self.initial_state is not None:
            return np.array(self.initial_state, dtype=float)
        return initial_mechanical_state(self.plant_model, self.disturbance, self.q_r0)

    @cached_property
    def ideal_sensing(self) -> Array:
        """``Π``: the design state an ideal sensor gives, ``x̂ = Π x`` (``(2n+2, 2P+2)``).

        The identity when ``P = n``.  Otherwise the joint is read exactly and the beam's
        deflection field is projected on the design's ``n`` assumed modes in the kinetic-energy
        (mass) inner product, ``q̂_f = M_nn⁻¹ M_nP q_f`` (and the same for the rates) with
        ``M = M_ff`` of the plant (beam and tip mass): the best ``n``-mode description of
        the true deflection a perfect distributed sensor could give; the unmodelled modes
        leak into it where they are not mass-orthogonal to the design's.
        """
        n, p = self.model.n, self.plant_order.modes
        if p == n:
            return readonly(np.eye(2 * n + 2))
        m = self.plant_model.M_ff_locked
        proj = np.linalg.solve(m[:n, :n], m[:n, :])
        out = np.zeros((2 * n + 2, 2 * p + 2))
        out[0, 0] = out[n + 1, p + 1] = 1.0
        out[1 : n + 1, 1 : p + 1] = proj
        out[n + 2 :, p + 2 :] = proj
        return readonly(out)


def embed_state(x: Array, p: int) -> Array:
    """A mechanical state of ``n`` modes as one of ``p >= n`` modes (the unmodelled coordinates at 0).

    The assumed-mode functions of Eq. 2 do not depend on how many are taken, so the first
    ``n`` coordinates of a ``p``-mode model describe the same deflection.

    Parameters
    ----------
    x : ndarray, shape (2n+2,)
        The state ``[q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn]``.
    p : int
        The larger mode count.

    Returns
    -------
    ndarray, shape (2p+2,)
        The same state with ``q_f(n+1..p)`` and their rates at 0 (``x`` itself when ``p = n``).

    Examples
    --------
    >>> embed_state(np.array([0.1, 0.01, 0.0, 0.2]), 2).tolist()
    [0.1, 0.01, 0.0, 0.0, 0.2, 0.0]
    """
    n = (x.size - 2) // 2
    if n == p:
        return x
    out = np.zeros(2 * p + 2)
    out[: n + 1] = x[: n + 1]
    out[p + 1 : p + 2 + n] = x[n + 1 :]
    return out
