"""The verdict of a simulation: how the run ended, what was measured, what the linear prediction says.

:func:`loop_prediction` gives the exact linear prediction of the simulated loop
(:func:`fsms_design.prediction.predict`): per beam mode of the truth plant its damping ratio
and frequency, the least-damped ratio, stability.  A law that is linear (a gain row, Eq. 28
linearised at rest) is predicted exactly; an MPC controller through its ``linear_gain``, the
unconstrained LQR of its weights — its first move while no limit is active — and the
prediction says so; a law without a linearisation has none (``None`` and the reason).

:func:`run_verdict` gives one status out of :class:`~fsms_design.status.Status`, the first
of these that applies (its reason says why, with the numbers):

1. the run did not complete: its end status, ``failed``, ``diverged`` or ``singular_M_rf``;
2. the loop is unstable: ``unstable`` (or ``spillover-unstable`` when only unmodelled modes
   are) by the prediction (:meth:`~fsms_design.prediction.LoopPrediction.verdict`), or
   ``unstable`` when the measured decay grows (a good fit with ``ζ < 0``);
3. ``saturated``: an actuator limit held on more than 5 % of the run
   (:func:`~fsms_design.analysis.saturation_verdict`) — the loop is then not the linear one
   the design and the prediction describe, so their damping claims do not apply;
4. ``target-missed``: the prediction's design modes stay below 0.99 of the target, or the
   measured ratio is below ``(1 -`` :data:`REALISED_TOLERANCE` ``)`` times it;
5. the decay could not be measured: ``no-decay`` or ``fit-poor``
   (:func:`~fsms_design.decay.decay_damping`);
6. ``ok``: a completed run, a stable prediction meeting the target, a decay measured well
   that meets it too.

Without a target (no vibration law) only steps 1-3 and 5 count.  A loop without a vibration
law has the reference generator's integrators on the unit circle (``|z| = 1``: a zero demand
never moves them); with every beam mode damped that is not an instability.
"""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from ..status import Status, Verdict, worst

#: Relative shortfall of the realised damping ratio below the target that still counts as met:
#: the decay fit of the realistic loop agrees with the exact prediction within 5 %
#: (tests/test_truth_plant.py), so a larger gap is the loop's, not the measurement's.
REALISED_TOLERANCE = 0.05


def loop_prediction(spec: Any) -> tuple[Any, str]:
    """The loop prediction of a spec and a note on how the law was linearised; ``(None, reason)`` if none."""
    from ..mpc import MpcController
    from ..prediction import predict

    law = spec.law
    if not callable(getattr(law, "linear_gain", None)):
        return None, f"no prediction: the law {getattr(law, 'name', type(law).__name__)!r} has no linearisation"
    note = "exact linearisation of the law at rest"
    if isinstance(law, MpcController):
        ts_mpc = float(law.description.settings.sample_time)
        note = ("the MPC's linear_gain: the unconstrained LQR of its weights, which is the MPC's first move while "
                "no limit is active")
        if abs(ts_mpc - float(spec.sample_time)) > 1e-9 * ts_mpc:
            note += f" (applied every {float(spec.sample_time):g} s sample; the MPC itself moves every {ts_mpc:g} s)"
    try:
        return predict(spec), note
    except (InputError, ValueError, ArithmeticError) as exc:  # LinAlgError is a ValueError
        return None, f"no prediction: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def prediction_json(prediction: Any, target: float | None, *, passive: bool = False) -> dict[str, Any] | None:
    """The ``predicted`` block: per plant mode ``ζ`` and ``ω``, least-damped, stable, verdict (``None`` if none).

    ``stable`` is the prediction's (every eigenvalue inside the unit circle); the verdict
    accepts the reference integrators of a loop without a law (``passive``, module docstring).
    """
    if prediction is None:
        return None
    return {"modes": [{"mode": m.index, "designed": m.designed, "damping_ratio": m.damping_ratio,
                       "frequency_rad_s": m.frequency_rad_s, "open_loop_rad_s": m.open_loop_rad_s,
                       "aliased": m.aliased} for m in prediction.modes],
            "least_damped_zeta": prediction.least_damped_zeta, "design_zeta": prediction.design_zeta,
            "stable": prediction.stable, "spectral_radius": prediction.spectral_radius,
            "verdict": _prediction_verdict(prediction, target, passive).to_json()}


def realised_verdict(zeta: float | None, target: float | None) -> Verdict:
    """What a measured damping ratio says: ``unstable`` if negative, ``target-missed`` below the tolerance."""
    if zeta is None:
        return Verdict(Status.OK)
    if zeta < 0.0:
        return Verdict(Status.UNSTABLE, f"the decay grows: realised zeta {zeta:.3g}", {"realised_zeta": zeta})
    if target is not None and zeta < (1.0 - REALISED_TOLERANCE) * target:
        return Verdict(Status.TARGET_MISSED, f"realised zeta {zeta:.3g} < target {target:g} (by more than "
                                             f"{100 * REALISED_TOLERANCE:g} %)", {"realised_zeta": zeta})
    return Verdict(Status.OK)


def _prediction_verdict(prediction: Any, target: float | None, passive: bool) -> Verdict:
    """The prediction's verdict, with the marginal reference integrators of a loop without a law accepted."""
    pv = prediction.verdict(target)
    marginal = (passive and pv.status is Status.UNSTABLE and prediction.spectral_radius <= 1.0 + 1e-9
                and all(m.damping_ratio > 0.0 for m in prediction.modes))
    if marginal:
        return Verdict(Status.OK, "", pv.numbers)
    return Verdict(pv.status, f"predicted: {pv.reason}" if pv.reason else "", pv.numbers)


#: The order of :func:`run_verdict` (module docstring): the first status present wins.
PRECEDENCE: tuple[tuple[Status, ...], ...] = (
    (Status.FAILED, Status.DIVERGED, Status.SINGULAR),
    (Status.UNSTABLE, Status.SPILLOVER_UNSTABLE),
    (Status.SATURATED,),
    (Status.TARGET_MISSED,),
    (Status.FIT_POOR, Status.NO_DECAY),
)


def run_verdict(status: Status, message: str, measurement: Verdict, zeta: float | None, prediction: Any,
                target: float | None, *, passive: bool = False) -> Verdict:
    """The one verdict of a run (module docstring): end status, then stability, saturation, target, measurement.

    Parameters
    ----------
    status, message
        How the run ended.
    measurement
        The measurement verdict of :func:`~fsms_design.analysis.closed_loop_metrics`.
    zeta
        The measured damping ratio (``None`` where not measured well).
    prediction
        The :class:`~fsms_design.prediction.LoopPrediction`, or ``None``.
    target
        The damping target, or ``None``.
    passive
        The loop has no vibration law.
    """
    parts = [Verdict(status, message if status is not Status.OK else ""), measurement,
             realised_verdict(zeta, target)]
    if prediction is not None:
        parts.append(_prediction_verdict(prediction, target, passive))
    for group in PRECEDENCE:
        hits = [v for v in parts if v.status in group]
        if hits:
            return worst(hits)
    return worst(v for v in parts if v.status is Status.OK)
