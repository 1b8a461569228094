"""What to simulate: :class:`SimulationSpec`, a frozen description checked when built."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import Check, check_fields, setting
from ..controller import VibrationLaw, zero_law
from ..errors import ConfigError
from ..estimator import ESTIMATORS
from ..frozen import readonly
from ..model import FsmsModel
from ..plant import DisturbanceSpec, initial_mechanical_state

Array = NDArray[np.float64]
BACKENDS: tuple[str, ...] = ("auto", "compiled", "casadi", "python")
IDEAL_INTEGRATORS: tuple[str, ...] = ("rk4", "cvodes")
#: Longest simulated time [s].
MAX_DURATION = 3600.0


@dataclass(frozen=True, eq=False)
class SimulationSpec:
    """What to simulate.

    Parameters
    ----------
    model
        The FSMS model (rig and mode count).
    law
        The vibration law; ``None`` means none (the servo holds the joint).
    estimator
        One of :data:`~fsms_design.estimator.ESTIMATORS` (realistic loop only).
    disturbance
        The excitation (resolved against the rig's ``[disturbance]`` values).
    duration
        Simulated time [s]; the samples are ``t_k = k Ts`` for ``t_k <= duration``.
    sample_time
        ``Ts`` [s]; default ``rig.control.sample_time``.
    ideal
        Ideal sensors and a perfect acceleration servo.
    continuous
        With ``ideal`` and a law with a CasADi form: continuous-time closed loop (else sampled).
    ideal_integrator
        Continuous ideal loop: ``"rk4"`` (compiled fixed step) or ``"cvodes"`` (adaptive).
    seed
        Seed of the sensor noise.
    q_r0
        Joint angle of the reference, of the estimator's linearisation and (without
        ``initial_state``) of the start [rad].
    backend
        ``auto`` (compiled if possible), ``compiled``, ``casadi`` (CasADi virtual machine) or
        ``python`` (the plain sample loop; the ideal loop is then sampled with a zero-order hold).
    initial_state
        The mechanical state at ``t = 0``, ``x = [q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn]``
        (``2n + 2`` finite numbers); it replaces the disturbance's (rest at ``q_r0``, deflected
        if a pluck).  ``None``: the disturbance's.
    """

    model: FsmsModel
    law: VibrationLaw | None = None
    estimator: str = "kalman"
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    duration: float = setting("s", Check(low=0.0, high=MAX_DURATION, low_open=True),
                              "simulated time (at least one sample time)", default=10.0)
    sample_time: float | None = setting("s", Check(low=0.0, high=1.0, low_open=True),
                                        "controller sample time Ts (default control.sample_time)", optional=True)
    ideal: bool = False
    continuous: bool = True
    ideal_integrator: str = "rk4"
    seed: int = setting("1", Check(low=0, integer=True), "seed of the sensor noise", default=0)
    q_r0: float = setting("rad", Check(), "joint angle of the reference and the start", default=0.0)
    backend: str = "auto"
    initial_state: ArrayLike | None = None

    def __post_init__(self) -> None:
        if self.law is None:
            object.__setattr__(self, "law", zero_law(self.model.n))
        self._check_choices()
        if self.sample_time is None:
            object.__setattr__(self, "sample_time", self.model.rig.control.sample_time)
        for f in fields(self):  # numpy scalars are numbers too (check_fields wants Python ones)
            v = getattr(self, f.name)
            if "check" in f.metadata and isinstance(v, np.generic):
                object.__setattr__(self, f.name, v.item())
        check_fields(self)
        if self.duration < self.sample_time:
            raise ConfigError("duration", self.duration,
                              f"a number in [{self.sample_time:g}, {MAX_DURATION:g}] [s] (at least one sample time)")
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
        for key, value, choices in (("estimator", self.estimator, ESTIMATORS), ("backend", self.backend, BACKENDS),
                                    ("ideal_integrator", self.ideal_integrator, IDEAL_INTEGRATORS)):
            if value not in choices:
                raise ConfigError(key, value, f"one of {list(choices)}")

    def _checked_initial_state(self) -> Array | None:
        """``initial_state`` as a read-only array of ``2n + 2`` finite numbers (or ``None``)."""
        x = self.initial_state
        if x is None:
            return None
        n = self.model.n
        try:
            arr = np.array(x, dtype=float)
        except (TypeError, ValueError):
            arr = np.full(0, math.nan)
        if arr.shape != (2 * n + 2,) or not np.all(np.isfinite(arr)):
            shown = arr.tolist() if arr.size else x  # a list prints on one line, an array may not
            raise ConfigError("initial_state", shown, f"{2 * n + 2} finite numbers [q_r, q_f1..q_f{n}, dq_r, "
                                                      f"dq_f1..dq_f{n}] [rad, m, rad/s, m/s]")
        return readonly(arr)

    @property
    def n_samples(self) -> int:
        """Number of samples ``floor(duration / Ts) + 1``."""
        return math.floor(self.duration / self.sample_time + 1e-9) + 1

    @property
    def x0(self) -> Array:
        """The mechanical state at ``t = 0``: :attr:`initial_state`, else the disturbance's (a new array)."""
        if self.initial_state is not None:
            return np.array(self.initial_state, dtype=float)
        return initial_mechanical_state(self.model, self.disturbance, self.q_r0)
