"""What the loop-aware optimisation takes and returns: :class:`RobustSpec` and :class:`OptimizedDesign`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controller import ServoGains
from ..errors import InputError
from ..prediction import LoopPrediction
from .result import DesignResult

Array = NDArray[np.float64]

#: Most scenarios of a robust design and validation samples (work caps; SLSQP iterations: optimize).
MAX_SCENARIOS = 200
MAX_VALIDATION = 2000


def recorded_servo(design: DesignResult) -> ServoGains | None:
    """The servo gains a design was optimised with (``info["servo"]["gains"]``), else ``None``.

    A design of ``optimize(..., servo=True)`` (or its gains file, read by
    :func:`~fsms_design.design.load_gains`) carries the PID gains its loop needs: the realistic
    loop and its prediction must use them instead of :func:`~fsms_design.controller.design_servo`.

    Raises
    ------
    InputError
        A ``servo`` block that is not the one ``tune --out`` writes (one line naming the field).
    """
    block = design.info.get("servo")
    if block is None:
        return None
    if not isinstance(block, Mapping):
        raise InputError("gains: info.servo", type(block).__name__, "an object (as `tune --method optimize --servo` "
                                                                   "writes)")
    return ServoGains.from_record(block.get("gains"), "gains: info.servo.gains")


def loop_servo(design: DesignResult, model: Any, sample_time: float | None, ideal: bool = False) -> ServoGains | None:
    """:func:`recorded_servo` for the loop of ``model`` at ``sample_time``, refused at another servo rate.

    The PID gains are discrete-time gains (:func:`~fsms_design.controller.design_servo` places
    them for one servo sample time): a servo optimised at one rate is not that servo at
    another, so a loop at a different servo sample time than ``info["servo"]["sample_time_s"]``
    is refused rather than run with gains of another rate.  The ideal loop has a perfect servo
    (``None``, nothing to check).

    Parameters
    ----------
    design
        The design (a gains file's, or ``optimize(..., servo=True)``'s).
    model
        The loop's model (its rig fixes the servo's rate, :func:`~fsms_design.sim.servo_rate`).
    sample_time
        The loop's controller sample time [s] (``None``: the rig's ``control.sample_time``).
    ideal
        The ideal loop (no servo to set).

    Raises
    ------
    InputError
        A malformed servo block (:func:`recorded_servo`), or a servo optimised at another servo
        sample time (one line naming both and the ``--sample-time`` that runs it).
    """
    servo = recorded_servo(design)
    if servo is None or ideal:
        return None
    from ..sim import servo_rate

    ts = model.rig.control.sample_time if sample_time is None else sample_time
    if isinstance(ts, bool) or not isinstance(ts, int | float) or not 0.0 < ts < math.inf:
        return servo  # a bad sample time: the loop's own check names it (SimulationSpec)
    ts_servo = servo_rate(model, float(ts))[0]
    rec = design.info["servo"].get("sample_time_s")
    if isinstance(rec, bool) or not isinstance(rec, int | float) or not rec > 0.0:
        raise InputError("gains: info.servo.sample_time_s", rec, "the servo's sample time [s] > 0 (as `tune --out` "
                                                                 "writes)")
    if abs(float(rec) / ts_servo - 1.0) > 1e-9:
        designed_ts = design.info.get("sample_time_s")
        hint = f" (--sample-time {designed_ts:g})" if isinstance(designed_ts, int | float) else ""
        raise InputError("gains: info.servo.sample_time_s", rec,
                         f"the loop's servo sample time {ts_servo:g} s: the servo's PID gains were optimised at "
                         f"{float(rec):g} s; run the loop at the design's sample time{hint}")
    return servo


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class RobustSpec:
    """What a robust optimisation samples (module docstring).

    Attributes
    ----------
    scenarios
        Training scenario plants (1..:data:`MAX_SCENARIOS`).
    validation
        Fresh validation samples (200..:data:`MAX_VALIDATION`).
    seed
        Seed of the generator that draws both (training first).
    spreads
        Rig key -> relative half-width (default :data:`fsms_design.robustness.DEFAULT_SPREADS`).
    """

    scenarios: int = 20
    validation: int = 200
    seed: int = 0
    spreads: Mapping[str, float] | None = None

    def __post_init__(self) -> None:
        for key, lo, hi in (("scenarios", 1, MAX_SCENARIOS), ("validation", 200, MAX_VALIDATION)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= int(v) <= hi:
                raise InputError(f"robust.{key}", v, f"an integer in [{lo}, {hi}]")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise InputError("robust.seed", self.seed, "an integer >= 0")


@dataclass(frozen=True)
class OptimizedDesign:
    """An optimised design, its classical start and what each does on the loop.

    Attributes
    ----------
    design
        The optimised gains as a :class:`~fsms_design.design.DesignResult` (method ``optimize``;
        its poles, margins and pluck peaks are those of the design model, as for every method).
    start
        The classical design the optimisation started from.
    predicted, start_predicted
        Their loop predictions (:func:`~fsms_design.prediction.predict_loop`).
    reachable
        ``(low, high)`` least design-mode damping the loop can reach (``high`` only when computed).
    history
        One entry per SLSQP iterate: stage, objective, least design damping, violation, effort.
    realised, start_realised
        The realistic simulation's fitted damping (``realistic=True``), else ``None``.
    robust
        Scenario and validation results of a robust design, else ``None``.
    elapsed_s
        Wall time of the optimisation [s].
    servo
        With the servo optimised (``servo=True``): the optimised and the designed servo (gains,
        rigid-joint poles), the log-gain ratios, the law's effort and the K-only optimum's, the
        servo-alone facts; else ``None``.
    """

    design: DesignResult
    start: DesignResult
    predicted: LoopPrediction
    start_predicted: LoopPrediction
    reachable: tuple[float, float | None]
    history: tuple[Mapping[str, Any], ...]
    realised: Mapping[str, Any] | None = None
    start_realised: Mapping[str, Any] | None = None
    robust: Mapping[str, Any] | None = None
    elapsed_s: float = 0.0
    servo: Mapping[str, Any] | None = None

    @property
    def predicted_zeta(self) -> float:
        """The optimiser's predicted damping [1]: what the tip decay of the linear loop shows.

        The least damping over the design modes in the loop prediction, except where several
        pole pairs share the beam and the linear loop's tip-decay fit differs from it
        (``design.info["prediction_basis"] == "tip decay"``): that fit
        (:mod:`fsms_design.design.optimize`, the tip-decay prediction).
        """
        return float(self.design.info.get("predicted_zeta", self.predicted.design_zeta))

    def to_json(self) -> dict[str, Any]:
        """The ``tune --method optimize --json`` object: the gains contract plus the loop facts."""
        from ..io import finite_jsonable

        def zr(r: Mapping[str, Any] | None) -> float | None:
            return None if r is None else r.get("zeta")

        obj = self.design.to_json()
        obj.update(finite_jsonable({
            "predicted_zeta": self.predicted_zeta,
            "prediction_basis": self.design.info.get("prediction_basis", "design mode"),
            "predicted_design_mode_zeta": self.predicted.design_zeta,
            "predicted_least_zeta": self.predicted.least_damped_zeta,
            "realised_zeta": zr(self.realised),
            "realised": dict(self.realised) if self.realised is not None else None,
            "start": {"method": self.start.method, "K": self.start.K,
                      "predicted_zeta": self.start_predicted.design_zeta,
                      "realised_zeta": zr(self.start_realised),
                      "realised": dict(self.start_realised) if self.start_realised is not None else None,
                      "peak_accel_per_mm": self.start.peak_accel_per_mm,
                      "loop_peak_accel_per_mm": self.start.info.get("loop_peak_accel_per_mm")},
            "reachable_zeta": list(self.reachable),
            "robust": dict(self.robust) if self.robust is not None else None,
            "validation_min_zeta": None if self.robust is None else self.robust["validation"]["robust"]["min"],
            "history": [dict(h) for h in self.history],
            "servo": dict(self.servo) if self.servo is not None else None,
            "optimize_time_s": self.elapsed_s,
        }))
        return obj
