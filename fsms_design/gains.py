"""Gains files: what ``tune --out`` records, and how ``regress`` re-derives and compares a recorded design.

A gains file is the ``tune --json`` object of a design (:meth:`DesignResult.to_json
<fsms_design.design.DesignResult.to_json>`: the method, the target ``zeta_target``, the modes
``n``, the angle ``q_r0``, ``K``, ``G_P``, ``G_D`` of Eqs. 26–27 and the realised closed-loop
poles) with three more blocks:

- ``loop_prediction``: the gains on the rig's sampled loop (:func:`rig_prediction`);
- ``rig``: the whole rig the design was made for (every value, :meth:`Rig.to_dict
  <fsms_design.config.Rig.to_dict>`, its name and the assumptions still in force), so the
  design can be derived again from the file alone;
- ``code_version``: the package version and the source tree's commit.

:func:`rederive` designs again what a file records (same method, target, modes, angle and
options; the recorded rig or another) and :func:`compare` lists what moved: every gain,
every realised pole and every mode of the loop prediction, each with the recorded and the
derived value and the relative change.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from . import __version__
from .config import Rig, build_rig
from .design import OPTIMIZE, DesignOptions, DesignResult, load_gains, tune
from .errors import FsmsError, InputError, one_line
from .io import finite_jsonable
from .model import FsmsModel, state_names
from .prediction import LoopPrediction, predict_loop

#: Default relative tolerance of :func:`compare`.  A design re-derived by the same code on the
#: same rig agrees to round-off (measured: 1e-13 for imsc, place and lqr; the LMI solver's own
#: tolerance is 1e-8), while a 1 % change of the link mass moves the gains by about 1e-3.
DEFAULT_RTOL = 1e-6
#: Share of a group's largest magnitude below which an entry counts as zero in :func:`compare`
#: (a gain of 1e-17 re-derived as -3e-17 has not moved).
ZERO_SHARE = 1e-9


def _loop_settings(res: DesignResult, sample_time: float | None, estimator: str | None) -> tuple[float | None, str]:
    """Sample time and estimator of a design's loop: as given, else those an optimised design was made for."""
    if res.method == OPTIMIZE:  # the loop the gains were optimised for (recorded in info)
        sample_time = sample_time if sample_time is not None else res.info.get("sample_time_s")
        estimator = estimator if estimator is not None else res.info.get("estimator")
    return sample_time, str(estimator or "kalman")


def rig_prediction(model: FsmsModel, res: DesignResult, sample_time: float | None = None,
                   estimator: str | None = None) -> tuple[LoopPrediction | None, dict[str, Any]]:
    """The design's gains on the rig: the loop prediction on the default truth plant, sensors and estimator.

    :func:`~fsms_design.prediction.predict_loop` with the rig's sample time and the Kalman
    filter (an ``optimize`` design: the sample time and estimator it was optimised for), so a
    designer sees at design time whether the gains survive the rig.

    Parameters
    ----------
    model
        The design model (the rig and ``n`` modes).
    res
        The design.
    sample_time, estimator
        The loop's controller sample time [s] and estimator, if not the defaults above.

    Returns
    -------
    prediction : LoopPrediction or None
        ``None`` where the loop cannot be set up.
    obj : dict
        ``loop --json``'s object (per plant mode ``ζ``, ``ω``; stable; the verdict for the
        design's target) with ``"available": true``, or ``{"available": false, "reason": ...}``.
    """
    from .design.optimized import recorded_servo

    ts, est = _loop_settings(res, sample_time, estimator)
    try:
        pred = predict_loop(model, res.K, q_r0=res.q_r0, sample_time=ts, estimator=est, servo=recorded_servo(res))
    except (InputError, ValueError, ArithmeticError) as exc:  # a rig whose loop cannot be set up
        return None, {"available": False, "reason": one_line(f"{type(exc).__name__}: {exc}")}
    return pred, {"available": True, **finite_jsonable(pred.to_json(res.zeta_target))}  # ln 0 of a deadbeat pole


def code_version() -> dict[str, str]:
    """The code a design was made with.

    Returns
    -------
    dict
        ``{"fsms_design": version, "commit": git describe or "unknown"}``.
    """
    from .provenance import git_commit

    return {"fsms_design": __version__, "commit": git_commit()}


def gains_record(model: FsmsModel, res: DesignResult, *, sample_time: float | None = None,
                 estimator: str | None = None,
                 base: Mapping[str, Any] | None = None) -> tuple[LoopPrediction | None, dict[str, Any]]:
    """The object ``tune --out`` writes (and ``tune --json`` prints): the design, its loop prediction, rig and code.

    Parameters
    ----------
    model
        The design model the result was tuned on.
    res
        The design.
    sample_time, estimator
        The loop of the prediction (:func:`rig_prediction`).
    base
        The design's JSON to extend (default :meth:`DesignResult.to_json`; ``tune --method
        optimize`` passes :meth:`~fsms_design.design.optimized.OptimizedDesign.to_json`).

    Returns
    -------
    prediction : LoopPrediction or None
        The loop prediction (:func:`rig_prediction`).
    record : dict
        :meth:`DesignResult.to_json` plus ``loop_prediction``, ``rig`` (``name``, ``values``,
        ``assumptions``) and ``code_version`` (module docstring).
    """
    obj = dict(base) if base is not None else res.to_json()
    pred, obj["loop_prediction"] = rig_prediction(model, res, sample_time, estimator)
    rig = model.rig
    obj["rig"] = finite_jsonable({"name": rig.name, "values": rig.to_dict(), "assumptions": dict(rig.assumptions)})
    obj["code_version"] = code_version()
    return pred, obj


# --------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class Recorded:
    """A gains file as read by :func:`read_record`.

    Attributes
    ----------
    path
        The file.
    design
        The recorded design (validated by :func:`~fsms_design.design.load_gains`).
    rig
        The recorded rig, or ``None`` if the file does not record one (written before rigs were recorded).
    options
        The design options the file records (``info.options``; the defaults if none).
    loop_prediction
        The recorded ``loop_prediction`` block, or ``None``.
    code_version
        The recorded ``code_version`` block (empty if none).
    data
        The whole JSON object.
    """

    path: str
    design: DesignResult
    rig: Rig | None
    options: DesignOptions
    loop_prediction: Mapping[str, Any] | None
    code_version: Mapping[str, Any]
    data: Mapping[str, Any] = field(repr=False)


def read_record(path: str | Path) -> Recorded:
    """Read a ``tune --out`` file with its rig, options and loop prediction.

    Parameters
    ----------
    path
        The gains file.

    Returns
    -------
    Recorded
        The validated contents.

    Raises
    ------
    InputError
        Unreadable or malformed file, a recorded rig or option that is not valid (one line).
    """
    design = load_gains(path)  # validates the file (size, JSON, design keys) in one line
    data = json.loads(Path(path).read_text("utf-8"))
    where = f"gains = {str(path)!r}"
    rig = None
    if "rig" in data:
        block = data["rig"]
        if not isinstance(block, Mapping) or not isinstance(block.get("values"), Mapping):
            raise InputError(f"{where}: rig: expected an object with the rig's 'values' (as `tune --out` writes)")
        assumptions = block.get("assumptions") or {}
        if not isinstance(assumptions, Mapping):
            raise InputError(f"{where}: rig.assumptions: expected an object")
        try:
            rig = build_rig(block["values"], name=str(block.get("name", path)),
                            assumptions={str(k): str(v) for k, v in assumptions.items()})
        except FsmsError as exc:
            raise InputError(f"{where}: rig: {exc}") from None
    raw = design.info.get("options") or {}
    try:
        options = DesignOptions(**{k: tuple(v) if isinstance(v, list | tuple) else v for k, v in raw.items()})
    except (FsmsError, TypeError) as exc:
        raise InputError(f"{where}: info.options: {one_line(str(exc))}") from None
    pred = data.get("loop_prediction")
    if pred is not None and not isinstance(pred, Mapping):
        raise InputError(f"{where}: loop_prediction: expected an object")
    code = data.get("code_version") or {}
    if not isinstance(code, Mapping):
        raise InputError(f"{where}: code_version: expected an object")
    return Recorded(str(path), design, rig, options, pred, code, data)


def rederive(recorded: Recorded, rig: Rig | None = None) -> tuple[FsmsModel, DesignResult]:
    """Design again what a file records: same method, target, modes, angle and options.

    Parameters
    ----------
    recorded
        The file (:func:`read_record`).
    rig
        The rig to design for; default the recorded one.

    Returns
    -------
    model : FsmsModel
        The rig's model with the recorded mode count.
    design : DesignResult
        The new design.

    Raises
    ------
    InputError
        No rig given and none recorded.
    DesignError
        The design cannot be made any more (an unreachable target on a changed rig).
    """
    rig = rig if rig is not None else recorded.rig
    if rig is None:
        raise InputError("gains", recorded.path, "a gains file that records its rig (written by `tune --out` of this "
                                                 "version), or a rig given with --config")
    d = recorded.design
    if rig.model.modes != d.n:  # the rig's per-mode values must cover the recorded modes
        rig = rig.with_values(model={"modes": d.n})
    model = FsmsModel(rig, d.n)
    if d.method == OPTIMIZE:
        return model, _reoptimize(model, recorded)
    return model, tune(model, d.method, d.zeta_target, d.q_r0, recorded.options)


def _reoptimize(model: FsmsModel, recorded: Recorded) -> DesignResult:
    """An ``optimize`` design again: the recorded loop (sample time, estimator, truth plant) and robust sampling."""
    from .design.optimize import optimize
    from .design.optimized import RobustSpec

    d, rb = recorded.design, recorded.data.get("robust")
    robust = None
    if isinstance(rb, Mapping):
        robust = RobustSpec(scenarios=int(rb["scenarios"]), validation=int(rb["validation_samples"]),
                            seed=int(rb["seed"]))
    return optimize(model, d.zeta_target, q_r0=d.q_r0, sample_time=d.info.get("sample_time_s"),
                    estimator=str(d.info.get("estimator", "kalman")), plant_modes=d.info.get("plant_modes"),
                    robust=robust, options=recorded.options, servo="servo" in d.info).design


# --------------------------------------------------------------------------- comparing
@dataclass(frozen=True)
class Change:
    """One compared quantity of a recorded and a re-derived design.

    Attributes
    ----------
    group
        ``gain``, ``pole`` or ``loop``.
    name
        What it is, e.g. ``K[dq_f1]``, ``G_P[1,1]``, ``mode 1 zeta``, ``eigenvalue 3``, ``loop mode 4 zeta``.
    recorded, derived
        The two values (for an eigenvalue: its modulus and the distance from the recorded one).
    change
        ``|derived - recorded|`` (for an eigenvalue ``|λ' - λ|``).
    relative
        ``change / max(|recorded|, |derived|, floor)`` with the group's zero floor (``ZERO_SHARE``).
    moved
        Whether ``relative`` exceeds the tolerance.
    """

    group: str
    name: str
    recorded: float | str
    derived: float | str
    change: float
    relative: float
    moved: bool

    def to_json(self) -> dict[str, Any]:
        """The change as plain values.

        Returns
        -------
        dict
            ``group``, ``name``, ``recorded``, ``derived``, ``change``, ``relative``, ``moved``
            (non-finite numbers as ``None``).
        """
        return finite_jsonable({"group": self.group, "name": self.name, "recorded": self.recorded,
                                "derived": self.derived, "change": self.change, "relative": self.relative,
                                "moved": self.moved})


def _rows(group: str, names: list[str], old: Any, new: Any, rtol: float) -> list[Change]:
    a = np.asarray(old, float).ravel()
    b = np.asarray(new, float).ravel()
    floor = ZERO_SHARE * max(float(np.max(np.abs(a), initial=0.0)), float(np.max(np.abs(b), initial=0.0)), 1e-300)
    out = []
    for name, x, y in zip(names, a, b, strict=True):
        d = abs(y - x)
        rel = d / max(abs(x), abs(y), floor)
        out.append(Change(group, name, float(x), float(y), d, rel, bool(rel > rtol)))
    return out


def _text_row(group: str, name: str, old: Any, new: Any) -> Change:
    same = old == new
    return Change(group, name, str(old), str(new), 0.0 if same else math.inf, 0.0 if same else math.inf, not same)


def _eigen_rows(old: np.ndarray, new: np.ndarray, rtol: float) -> list[Change]:
    """Closed-loop eigenvalues matched one to one by least total distance (their order is not part of the result)."""
    cost = np.abs(old[:, None] - new[None, :])
    i, j = linear_sum_assignment(cost)
    scale = max(float(np.max(np.abs(old), initial=0.0)), 1e-300)
    out = []
    for k, (a, b) in enumerate(zip(old[i], new[j], strict=True)):
        d = abs(complex(b) - complex(a))
        rel = d / max(abs(a), abs(b), ZERO_SHARE * scale)
        out.append(Change("pole", f"eigenvalue {k + 1} ({a.real:.4g}{a.imag:+.4g}j)", float(abs(a)), float(abs(b)),
                          d, rel, bool(rel > rtol)))
    return out


def _loop_rows(old: Mapping[str, Any] | None, new: Mapping[str, Any], rtol: float) -> list[Change]:
    if old is None:
        return []
    if not old.get("available") or not new.get("available"):
        return [_text_row("loop", "loop prediction available", bool(old.get("available")),
                          bool(new.get("available")))]
    try:
        om = {int(m["mode"]): m for m in old["modes"]}
        nm = {int(m["mode"]): m for m in new["modes"]}
        rows = [_text_row("loop", "loop stable", bool(old["stable"]), bool(new["stable"])),
                _text_row("loop", "loop verdict", old["verdict"]["status"], new["verdict"]["status"]),
                _text_row("loop", "loop plant modes", sorted(om), sorted(nm))]
        common = sorted(set(om) & set(nm))
        for key, label in (("damping_ratio", "zeta"), ("frequency_rad_s", "omega")):
            rows += _rows("loop", [f"loop mode {k} {label}" for k in common], [om[k][key] for k in common],
                          [nm[k][key] for k in common], rtol)
        rows += _rows("loop", ["loop spectral radius"], [old["spectral_radius"]], [new["spectral_radius"]], rtol)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"gains: loop_prediction: expected the object `tune --out` writes ({exc!r} missing or "
                         "malformed)") from None
    return rows


def compare(recorded: Recorded, derived: DesignResult, derived_prediction: Mapping[str, Any],
            rtol: float = DEFAULT_RTOL) -> list[Change]:
    """Every compared quantity of a recorded design and its re-derivation (what moved has ``moved``).

    Parameters
    ----------
    recorded
        The gains file (:func:`read_record`).
    derived
        The re-derived design (:func:`rederive`).
    derived_prediction
        Its loop prediction as :func:`rig_prediction` gives it (the JSON object).
    rtol
        Relative tolerance per quantity.

    Returns
    -------
    list of Change
        Gains (``K`` per state, ``G_P``, ``G_D``, an optimised servo's ``K_p``, ``K_i``, ``K_d``),
        realised poles (per flexible mode ``ζ`` and ``ω``, every closed-loop eigenvalue, the
        verdict) and, when the file records it, the
        loop prediction (per plant mode ``ζ`` and ``ω``, stability, spectral radius, verdict).
    """
    old = recorded.design
    if old.n != derived.n:
        raise InputError("gains", recorded.path, f"{derived.n} mode(s) in the re-derived design, as recorded")
    n = old.n
    rows = _rows("gain", [f"K[{s}]" for s in state_names(n)], old.K, derived.K, rtol)
    pairs = [f"[{i + 1},{j + 1}]" for i in range(n) for j in range(n)]
    rows += _rows("gain", [f"G_P{p}" for p in pairs], old.G_P, derived.G_P, rtol)
    rows += _rows("gain", [f"G_D{p}" for p in pairs], old.G_D, derived.G_D, rtol)
    rows += _rows("pole", [f"mode {k + 1} zeta" for k in range(n)], old.damping_ratios, derived.damping_ratios, rtol)
    rows += _rows("pole", [f"mode {k + 1} omega" for k in range(n)], old.frequencies_rad_s,
                  derived.frequencies_rad_s, rtol)
    rows += _eigen_rows(np.asarray(old.eigenvalues), np.asarray(derived.eigenvalues), rtol)
    rows.append(_text_row("pole", "design verdict", old.verdict.status.value, derived.verdict.status.value))
    rows += _servo_rows(old, derived, rtol)
    rows += _loop_rows(recorded.loop_prediction, derived_prediction, rtol)
    return rows


def _servo_rows(old: DesignResult, new: DesignResult, rtol: float) -> list[Change]:
    """The optimised servo's PID gains (``tune --method optimize --servo``), when either design has them."""
    from .design.optimized import recorded_servo

    a, b = recorded_servo(old), recorded_servo(new)
    if a is None and b is None:
        return []
    if a is None or b is None:
        return [_text_row("gain", "servo optimised", a is not None, b is not None)]
    names = ["servo K_p", "servo K_i", "servo K_d"]
    return _rows("gain", names, [a.kp, a.ki, a.kd], [b.kp, b.ki, b.kd], rtol)
