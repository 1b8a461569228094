"""``fsms-design simulate``: the nonlinear closed loop with motor, servo, sensors and estimator.

Besides the run's own status and metrics, ``--json`` reports the truth plant's order
(``plant_modes``, ``plant_order``), the exact linear prediction of the loop (``predicted``:
per plant mode ``ζ`` and ``ω``, least damped, stable; ``prediction_note`` says how the law
was linearised, or why there is no prediction), what was measured (``realised``: the decay
fit with its measurement status) and one ``verdict`` out of ok, target-missed,
spillover-unstable, unstable, saturated, no-decay, fit-poor, diverged, singular_M_rf and
failed: the most severe of the run's end status, the measurement and the prediction (the
rule is :mod:`fsms_design.sim.verdict`'s).  The files of ``--out`` (CSV, NPZ, summary) are
written together or not at all; the work is bounded before anything runs
(:func:`fsms_design.sim.run.check_work`).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis import closed_loop_metrics, linear_first_mode
from ..checks import (
    DURATION,
    FINITE,
    MAX_SAMPLES,
    SAMPLE_TIME,
    SEED,
    check_sample_count,
    check_setting,
    check_value,
    check_zeta,
)
from ..cli import add_common, add_modes, check_flag, rig_from_args
from ..config import JOINT_LIMIT, Disturbance, Mpc
from ..controller import VibrationLaw, law_from_design, zero_law
from ..errors import ConfigError, FsmsError, InputError, one_line
from ..estimator import ESTIMATORS
from ..io import OutputSet, check_target, dumps, finite_jsonable
from ..model import FsmsModel
from ..plant import DISTURBANCES, DisturbanceSpec
from ..progress import progress_enabled
from ..sim import BACKENDS, IDEAL_INTEGRATORS, SimulationResult, SimulationSpec, build_loop, simulate
from ..sim.run import check_work
from ..sim.verdict import loop_prediction, prediction_json, run_verdict
from ..status import Verdict
from .tune import design_from_flags

CONTROLLERS: tuple[str, ...] = ("none", "imsc", "place", "lqr", "lmi", "eq28", "eq28-joint", "mpc", "mpc-ltv",
                                "nmpc")
MPC_CONTROLLERS: tuple[str, ...] = ("mpc", "mpc-ltv", "nmpc")
#: The ``[disturbance]`` key whose range ``--amplitude`` has, per disturbance.
AMPLITUDE_KEYS: dict[str, str] = {"pluck": "pluck_deflection", "doublet": "doublet_amplitude",
                                  "tip-doublet": "tip_force"}
#: The files of ``--out``, written together (:class:`~fsms_design.io.OutputSet`).
OUTPUT_NAMES: tuple[str, ...] = ("simulation.csv", "simulation.npz", "summary.json")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="nonlinear closed-loop simulation (motor, servo, sensors, ADC, estimator)",
        description="Simulate the rig's nonlinear sampled-data closed loop (or the ideal continuous one) "
                    "after a disturbance and measure the damping it achieves.")
    add_common(p)
    add_modes(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="none",
                   help="vibration law: none, a design method (tune), eq28 (the literal Eq. 28 with the IMSC "
                        "G_P, G_D, no joint regulation) or eq28-joint (Eq. 28 plus the IMSC joint regulation)")
    p.add_argument("--gains", default=None, metavar="FILE", help="gains written by `tune --out` instead of designing")
    p.add_argument("--zeta", type=float, default=0.05, help="target damping ratio for the design (default 0.05)")
    p.add_argument("--estimator", choices=ESTIMATORS, default="kalman", help="state estimator (default kalman)")
    p.add_argument("--disturbance", choices=DISTURBANCES, default="pluck", help="excitation (default pluck)")
    p.add_argument("--amplitude", type=float, default=None,
                   help="disturbance size: m of tip deflection (pluck), rad (doublet), N (tip-doublet)")
    p.add_argument("--duration", type=float, default=20.0, metavar="T",
                   help=f"simulated time [s] (default 20; at most {DURATION.high:g} s and {MAX_SAMPLES:g} samples)")
    p.add_argument("--sample-time", type=float, default=None, metavar="TS",
                   help=f"controller sample time [s], in [{SAMPLE_TIME.low:g}, {SAMPLE_TIME.high:g}] (default the "
                        "rig's control.sample_time)")
    p.add_argument("--ideal", action="store_true",
                   help="ideal sensors and a perfect acceleration servo (continuous-time closed loop)")
    p.add_argument("--ideal-integrator", choices=IDEAL_INTEGRATORS, default="rk4",
                   help="continuous ideal loop: compiled fixed-step rk4 (default) or adaptive cvodes")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--backend", choices=BACKENDS, default="auto", help="simulation engine (default auto)")
    p.add_argument("--joint-limit", type=float, default=None, metavar="RAD",
                   help="MPC joint stops |q_r| <= RAD (default pi/4)")
    p.add_argument("--horizon", type=int, default=None, metavar="N", help="MPC horizon [samples] (default 50)")
    p.add_argument("--out", default=None, metavar="DIR", help="write simulation.csv, simulation.npz, summary.json")
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    """Check the flags with the checks of the quantities they set (ranges stated once, in config)."""
    args.zeta = check_zeta(args.zeta, "--zeta")
    check_flag(args, "duration", DURATION, "s")
    check_flag(args, "sample_time", SAMPLE_TIME, "s")
    if args.amplitude is not None:
        amplitude = AMPLITUDE_KEYS.get(args.disturbance)
        args.amplitude = (check_value("--amplitude", args.amplitude, FINITE, error=InputError) if amplitude is None
                          else check_setting(Disturbance, amplitude, args.amplitude, "--amplitude"))
    check_flag(args, "seed", SEED)
    if args.joint_limit is not None:
        args.joint_limit = check_setting(Mpc, "joint_limit", args.joint_limit, "--joint-limit")
    if args.horizon is not None:
        args.horizon = check_setting(Mpc, "horizon", args.horizon, "--horizon")
    if args.joint_limit is not None and args.controller not in MPC_CONTROLLERS:
        raise InputError("--joint-limit needs --controller mpc|mpc-ltv|nmpc")
    if args.horizon is not None and args.controller not in MPC_CONTROLLERS:
        raise InputError("--horizon needs --controller mpc|mpc-ltv|nmpc")
    if args.gains is not None and args.controller in MPC_CONTROLLERS:
        raise InputError("--gains does not apply to --controller mpc|mpc-ltv|nmpc")
    if args.gains is not None and args.controller == "none":
        raise InputError("--gains needs --controller imsc|place|lqr|lmi (K) or eq28|eq28-joint (G_P, G_D)")
    if args.out is not None:
        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise InputError("--out", args.out, "a directory")
        for name in OUTPUT_NAMES:  # a directory or a device in the way: refused before the run
            check_target(Path(args.out) / name)


def check_samples(model: FsmsModel, args: argparse.Namespace) -> None:
    """Refuse a run beyond :data:`~fsms_design.checks.MAX_SAMPLES` samples before the law is built.

    The substeps (per sample and in all) are checked on the loop itself once the spec is
    built (:func:`~fsms_design.sim.run.check_work`), naming ``--sample-time`` or ``--duration``.
    """
    ts = args.sample_time or model.rig.control.sample_time
    check_sample_count(args.duration, ts, "--duration", InputError)


def _design(model: FsmsModel, args: argparse.Namespace) -> Any:
    method = "imsc" if args.controller.startswith("eq28") else args.controller
    return design_from_flags(model, args.gains, method, args.zeta)


def _mpc_law(model: FsmsModel, args: argparse.Namespace) -> VibrationLaw:
    """An MPC controller from the rig's ``[mpc]`` section and the flags.

    Its sample time is ``mpc.sample_time`` rounded up to a multiple of the loop's.
    """
    from ..mpc import build_controller

    ts_loop = args.sample_time or model.rig.control.sample_time
    ts_mpc = model.rig.mpc.sample_time
    kw: dict[str, Any] = {"sample_time": ts_loop * max(1, math.ceil(ts_mpc / ts_loop - 1e-9))}
    if args.joint_limit is not None:
        kw["joint_limit"] = args.joint_limit
    if args.horizon is not None:
        kw["horizon"] = args.horizon
    try:
        desc = _mpc_description(model, kw)
    except ConfigError as exc:
        if args.joint_limit is None or exc.key != "mpc.damping_target":
            raise
        raise _joint_limit_error(model, kw, exc) from None
    return build_controller(args.controller, desc)


def _mpc_description(model: FsmsModel, kw: dict[str, Any]) -> Any:
    """``MpcDescription.from_rig``; its effort scan takes the log of closed-loop eigenvalues, of which
    narrow joint stops make some exactly zero (a deadbeat pole, skipped by the scan): no warning lines."""
    from ..mpc import MpcDescription

    with np.errstate(divide="ignore", invalid="ignore"):
        return MpcDescription.from_rig(model, **kw)


def _joint_limit_error(model: FsmsModel, kw: dict[str, Any], exc: ConfigError) -> FsmsError:
    """Blame ``--joint-limit`` when it is what keeps the effort-weight LQR below ``mpc.damping_target``.

    The MPC weights the joint by ``((q_r - q_r0) / joint_limit)^2``, so narrow stops hold the
    joint still and the LQR that sets the effort weight cannot damp the beam enough.  The
    narrowest limit that works is found by bisection (in log scale, to 2 %).
    """
    def works(limit: float) -> bool:
        try:
            _mpc_description(model, {**kw, "joint_limit": limit})
        except ConfigError:
            return False
        return True

    bad, good = kw["joint_limit"], model.rig.mpc.joint_limit
    if good <= bad or not works(good):
        return exc  # even the rig's own stops do not reach the target: the target is the problem
    while good / bad > 1.02:
        mid = math.sqrt(bad * good)
        bad, good = (bad, mid) if works(mid) else (mid, good)
    return InputError("--joint-limit", kw["joint_limit"],
                      f"a finite number in [{good:.3g}, {JOINT_LIMIT.high:g}) [rad] on this rig: narrower stops weight "
                      "the joint so much that the LQR setting the MPC effort weight cannot reach mpc.damping_target = "
                      f"{exc.value:g}")


def build_law(model: FsmsModel, args: argparse.Namespace) -> tuple[VibrationLaw, Any]:
    """The vibration law the options ask for, and the design it came from (``None`` for none)."""
    if args.controller == "none":
        return zero_law(model.n), None
    if args.controller in MPC_CONTROLLERS:
        return _mpc_law(model, args), None
    res = _design(model, args)
    if args.controller == "eq28":
        return law_from_design(res, "eq28", model=model), res
    if args.controller == "eq28-joint":
        return law_from_design(res, "eq28", model=model, joint_regulation=True), res
    return law_from_design(res, "linear", model=model), res


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    rig = rig_from_args(args)
    model = FsmsModel(rig)
    check_samples(model, args)
    law, res = build_law(model, args)
    from ..design.optimized import loop_servo

    spec = SimulationSpec(
        model, law, estimator=args.estimator,
        disturbance=DisturbanceSpec(args.disturbance, args.amplitude), duration=args.duration,
        sample_time=args.sample_time, ideal=args.ideal, ideal_integrator=args.ideal_integrator, seed=args.seed,
        backend=args.backend, servo=None if res is None else loop_servo(res, model, args.sample_time, args.ideal),
    )
    # bad estimator/servo choices and too much work fail here, before anything runs
    check_work(spec, build_loop(spec), duration_key="--duration", sample_time_key="--sample-time", error=InputError)
    result = simulate(spec, progress=progress_enabled())
    _note_fallback(result, args)
    zeta_lin, _ = linear_first_mode(model, law.linear_gain() if hasattr(law, "linear_gain") else [0.0])
    summary = summarize(result, args, rig.name, model.n, zeta_lin, res, law=law, spec=spec)
    if args.out:
        files = OutputSet(args.out)
        summary["series"] = {**result.add_to(files), "summary": str(Path(args.out) / "summary.json")}
        files.add_json("summary.json", finite_jsonable(summary))
        files.commit()
    if args.json:
        print(dumps(finite_jsonable(summary)))
    else:
        print_summary(summary)
    return 0


def _note_fallback(result: SimulationResult, args: argparse.Namespace) -> None:
    """One stderr line when the compiled backend was asked for (or chosen) but the run went to the VM."""
    if result.backend == "casadi" and args.backend in ("auto", "compiled"):
        note = str(result.info.get("compile_note", "")) or "compilation unavailable"
        print(one_line(f"fsms-design simulate: note: {note}"), file=sys.stderr)


def _target(model: FsmsModel, args: argparse.Namespace, design: Any) -> float | None:
    """The damping target the verdict checks: the design's, the MPC's ``damping_target``, none without a law."""
    if design is not None:
        return float(design.zeta_target)
    if args.controller in MPC_CONTROLLERS and model.rig.mpc.effort_weight is None:
        return float(model.rig.mpc.damping_target)
    return None


def _verdicts(result: SimulationResult, metrics: dict[str, Any], spec: SimulationSpec | None,
              target: float | None) -> dict[str, Any]:
    """``plant_modes``, ``plant_order``, ``predicted``, ``prediction_note``, ``realised`` and ``verdict``."""
    prediction, note = loop_prediction(spec) if spec is not None else (None, "no prediction: no spec")
    dec = metrics["decay"]
    meas = metrics["measurement"]
    measurement = Verdict(meas["status"], meas["reason"], meas["numbers"])
    zeta = dec["zeta"]
    verdict = run_verdict(result.status, result.message, measurement, zeta, prediction, target,
                          passive=result.law == "none")
    order = result.info.get("plant_order", {})
    omega = math.hypot(dec["sigma_1_s"], dec["omega_d_rad_s"]) if zeta is not None else None
    return {
        "plant_modes": result.info.get("plant_modes"),
        "plant_order": dict(order),
        "plant_order_line": spec.plant_order.describe() if spec is not None else "",
        "target_zeta": target,
        "predicted": prediction_json(prediction, target, passive=result.law == "none"),
        "prediction_note": note,
        "realised": {"zeta": zeta, "frequency_rad_s": omega, "sigma_1_s": dec["sigma_1_s"] if zeta is not None
                     else None, "status": dec["status"], "reason": dec["reason"], "measurement": meas},
        "verdict": verdict.to_json(),
    }


def summarize(result: SimulationResult, args: argparse.Namespace, config: str, n: int, zeta_lin: float,
              design: Any, *, law: VibrationLaw | None = None, spec: SimulationSpec | None = None) -> dict[str, Any]:
    """The ``simulate --json`` object."""
    metrics = closed_loop_metrics(result, design_damping=zeta_lin if math.isfinite(zeta_lin) else None,
                                  passive=args.controller == "none")
    d = result.disturbance
    model = spec.model if spec is not None else None
    target = _target(model, args, design) if model is not None else None
    out: dict[str, Any] = {
        "status": result.status.value,
        "message": result.message,
        **{k: v for k, v in metrics.items() if k != "decay"},
        "saturation": dict(result.saturation),
        "config": config,
        "modes": n,
        "controller": args.controller,
        "law": result.law,
        "design_min_damping": None if design is None else float(design.achieved_min_damping),
        "estimator": result.estimator,
        "ideal": result.ideal,
        "backend": result.backend,
        "disturbance": {"kind": d.kind, "amplitude": d.amplitude, "width_s": d.width, "start_s": d.start},
        "sample_time_s": result.sample_time,
        "simulated_s": float(result.t[-1]) if result.n_time else 0.0,
        "seed": result.seed,
        "decay": metrics["decay"],
        "run": {k: dict(v) if isinstance(v, Mapping) else v for k, v in result.info.items()
                if isinstance(v, int | float | str | Mapping)},
        "series": None,
        **_verdicts(result, metrics, spec, target),
    }
    if args.controller in MPC_CONTROLLERS and law is not None:
        st = law.stats()  # type: ignore[attr-defined]
        out["joint_limit_rad"] = law.description.settings.joint_limit  # type: ignore[attr-defined]
        out["mpc"] = {k: st[k] for k in ("solve_ms_median", "solve_ms_p99", "solve_ms_max", "period_ms",
                                          "infeasible_steps", "fallbacks", "fallbacks_total", "rejected", "steps",
                                          "verdict")}
        out["mpc"]["description"] = law.description.describe()  # type: ignore[attr-defined]
    return out


def _g(v: Any, fmt: str = ".4g") -> str:
    return "n/a" if v is None else format(v, fmt)


def print_summary(s: dict[str, Any]) -> None:
    """The readable summary of a simulation."""
    loop = "ideal (perfect servo, ideal sensors)" if s["ideal"] else f"realistic, estimator {s['estimator']}"
    print(f"simulate {s['config']}: {s['modes']} mode(s), controller {s['controller']} ({s['law']}), {loop}, "
          f"{s['disturbance']['kind']} {s['disturbance']['amplitude']:g}")
    print(f"status: {s['status']} - {s['message']}  [{s['backend']}]")
    if s.get("plant_order_line"):
        print(s["plant_order_line"])
    print(f"damping: estimated {_g(s['estimated_damping_ratio'])} (log decrement "
          f"{_g(s['damping_log_decrement'])}, fit {_g(s['damping_fit'])}), linear design "
          f"{_g(s['linear_damping_ratio'])}, difference {_g(s['damping_difference_rel'], '+.2%')}")
    print(f"settling time (2 %): {_g(s['settling_time_s'])} s; peak tip deflection "
          f"{_g(s['peak_tip_deflection_m'])} m")
    print(f"joint: peak {_g(s['peak_joint_rad'])} rad, peak rate {_g(s['peak_joint_rate_rad_s'])} rad/s, "
          f"final rate {_g(s['final_joint_rate_rad_s'])} rad/s")
    if not s["ideal"]:
        print(f"motor: peak {_g(s['peak_voltage_v'])} V, rms {_g(s['rms_voltage_v'])} V, peak current "
              f"{_g(s['peak_current_a'])} A")
        sat = {k: v for k, v in s["saturation"].items() if v}
        print("saturation: " + (", ".join(f"{k} {v}" for k, v in sat.items()) if sat else "none"))
    if s.get("mpc"):
        mpc, verdict = s["mpc"], s["mpc"]["verdict"]
        print(f"mpc: {verdict['status']} - {verdict['reason']}; slowest step {_g(mpc['solve_ms_max'])} ms "
              f"(period {_g(mpc['period_ms'])} ms)")
    _print_prediction(s)
    if s["series"]:
        print(f"series written to {s['series']['csv']} and {s['series']['npz']}")
    v = s.get("verdict")
    if v:
        print(f"verdict: {v['status']}" + (f" - {v['reason']}" if v["reason"] else ""))


def _print_prediction(s: dict[str, Any]) -> None:
    """The measurement's status and the prediction beside the realised damping."""
    real = s.get("realised")
    meas = s.get("measurement")
    if meas and meas["status"] != "ok":
        print(f"measurement: {meas['status']} - {meas['reason']}")
    pred = s.get("predicted")
    if pred is None:
        if s.get("prediction_note"):
            print(s["prediction_note"])
        return
    modes = ", ".join(f"{m['mode']}{'' if m['designed'] else '*'} {m['damping_ratio']:.4g}" for m in pred["modes"])
    stability = "stable" if pred["stable"] else (
        "UNSTABLE" if pred["verdict"]["status"] in ("unstable", "spillover-unstable") else
        "marginal (|z| = 1: the reference integrators of a zero demand)")
    print(f"predicted zeta per plant mode (* unmodelled): {modes}; least damped {pred['least_damped_zeta']:.4g}, "
          f"{stability}; realised {_g(real['zeta'] if real else None)}")
