"""Benchmark 5: the realistic loop on the default truth plant, and the exact loop prediction.

Problem: ``n = 3`` design modes on the default truth plant (every beam mode below the
Nyquist frequency, at least ``n + 3``: 6 modes on ``unitau`` at 1 ms), the DC motor, PID
servo, six sensors with their conditioning and anti-alias filters, 12-bit converters,
the Kalman filter and the Eq. 28 law with the IMSC gains and joint regulation, a pluck,
``duration`` seconds at 1 ms.

- *loop*: the compiled realistic loop (after a first, compiling run) against the per-sample
  ``solve_ivp`` loop of benchmark 2 on the *same* truth plant (numpy controller, scipy RK45
  at its default tolerances), paired rounds; the target is the real-time factor of the
  ``duration`` run, one more runner of the same rounds (its repetitions spread over the benchmark).
- *prediction*: the exact linear prediction of that loop (:mod:`fsms_design.prediction`):
  the one-period map of a design, its eigenvalues and the named beam modes, with the
  estimator and servo built once (what an optimiser or a Monte Carlo over gains does), and
  the whole :func:`~fsms_design.prediction.predict` (estimator design included); the peer is
  the same loop built block by block in python-control (:func:`python_control_poles`), whose
  poles must agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..controller import law_from_design
from ..design import tune
from ..model import FsmsModel
from ..plant import DisturbanceSpec
from ..prediction import LoopParts, plant_chain_model, predict, predict_parts
from ..sensors import SensorSuite
from ..sim import RealisticLoop, SimulationSpec, build_loop, simulate
from .common import resolve_rig
from .numpy_models import per_sample_solve_ivp_loop
from .timing import Target, alternate, summary, timed

#: Name of the long (``duration``) run among the alternating runners.
LONG_RUN = "workbench-long"


@dataclass(frozen=True)
class TruthConfig:
    """Size of benchmark 5."""

    config: Any = None
    n: int = 3
    zeta: float = 0.05
    duration: float = 40.0
    peer_duration: float = 2.0
    rounds: int = 5
    predictions: int = 50


def _spec(model: FsmsModel, law: Any, duration: float) -> SimulationSpec:
    return SimulationSpec(model, law, estimator="kalman", disturbance=DisturbanceSpec("pluck"), duration=duration,
                          seed=0, backend="compiled")


def python_control_poles(parts: LoopParts) -> np.ndarray:
    """The same sampled loop built block by block in python-control, and its poles (the peer).

    What a python-control user would write: the plant chain sampled with a zero-order hold
    (``sample_system``), the estimator (its state and the previous demand), the law (a static
    gain), the servo with the reference generator and the PID integrator, all discrete
    ``StateSpace`` blocks with named signals, closed with ``interconnect``.  Single-rate loops
    only (the servo at the controller's rate).
    """
    import control as ct

    pc, est, sv, h = parts.plant_chain, parts.estimator, parts.servo, parts.sample_time
    k = np.asarray(parts.gain, float)
    if parts.servo_steps != 1:
        raise ValueError("the python-control peer builds single-rate loops only")
    chans = ["pot", "tach", "strain_1", "strain_2", "strain_3", "accel"]
    plant = ct.sample_system(ct.ss(pc.A, pc.B, pc.C, pc.D, inputs=["V"], outputs=chans, name="plant"), h, "zoh")
    ns, nx = est.n_states, k.size
    g_u = est.G_u.reshape(-1, 1)
    xh = [f"x_hat{i}" for i in range(nx)]
    estimator = ct.ss(np.block([[est.F, g_u], [np.zeros((1, ns + 1))]]),
                      np.block([[est.G_y, np.zeros((ns, 1))], [np.zeros((1, 6)), np.ones((1, 1))]]),
                      np.hstack([est.H @ est.F, est.H @ g_u]), np.hstack([est.H @ est.G_y + est.J, np.zeros((nx, 1))]),
                      h, inputs=[*chans, "a"], outputs=xh, name="estimator")
    law = ct.ss(np.zeros((0, 0)), np.zeros((0, nx)), np.zeros((1, 0)), -k.reshape(1, -1), h, inputs=xh,
                outputs=["a"], name="law")
    servo = ct.ss(np.array([[1.0, h, 0.0], [0.0, 1.0, 0.0], [h * sv.ki, 0.0, 1.0]]),  # q_ref, w_ref, z
                  np.array([[0.5 * h * h, 0.0, 0.0], [h, 0.0, 0.0], [0.0, -h * sv.ki, 0.0]]),  # a, pot, tach
                  np.array([[sv.kp, sv.kd + sv.kv, 1.0]]), np.array([[0.5 * h * sv.kv + sv.ka, -sv.kp, -sv.kd]]),
                  h, inputs=["a", "pot", "tach"], outputs=["V"], name="servo")
    loop = ct.interconnect([plant, estimator, law, servo], inplist=["servo.pot"], outlist=["V"],
                           check_unused=False)
    return np.asarray(ct.poles(loop), complex)


def eigen_agreement(pred: Any, peer_eigs: np.ndarray) -> float:
    """Largest relative difference between the prediction's slow eigenvalues and the peer's (cluster means)."""
    mine = np.linalg.eigvals(pred.matrix.A)
    mine, other = mine[np.abs(mine) > 1e-3], peer_eigs[np.abs(peer_eigs) > 1e-3]
    if mine.size != other.size:
        return math.inf
    worst = 0.0
    for z in mine:
        near = mine[np.abs(mine - z) < 1e-4]
        match = np.array([other[np.argmin(np.abs(other - c))] for c in near])
        worst = max(worst, abs(match.mean() - near.mean()) / abs(near.mean()))
    return float(worst)


def run(cfg: TruthConfig, progress: Callable[[str], None] | None = None) -> tuple[dict[str, Any], list[Target]]:
    """Run benchmark 5; returns its JSON section and targets."""
    say = progress or (lambda _m: None)
    model = FsmsModel(resolve_rig(cfg.config), cfg.n)
    design = tune(model, "imsc", cfg.zeta)
    law = law_from_design(design, "eq28", model=model, joint_regulation=True)
    spec = _spec(model, law, cfg.duration)
    say(f"truth: first run on the {spec.plant_order.modes}-mode truth plant (may compile)")
    first = timed(lambda: simulate(spec))
    # the long run is one runner of the rounds: its repetitions are spread over the whole benchmark,
    # so a slow spell of a shared machine (measured: 282x-357x for the same code within minutes)
    # weighs on one of them, not on all
    loop_rounds = alternate({"workbench-compiled": lambda: simulate(_spec(model, law, cfg.peer_duration)),
                             "per-sample-solve_ivp": lambda: per_sample_solve_ivp_loop(
                                 build_loop(_spec(model, law, cfg.peer_duration)), law, rtol=1e-3, atol=1e-6),
                             LONG_RUN: lambda: simulate(spec)},
                            cfg.rounds, lambda m: say(f"truth, {cfg.peer_duration:g} s: {m}"))
    long_wall, long_cpu = loop_rounds.wall[LONG_RUN], loop_rounds.cpu[LONG_RUN]
    rtf = cfg.duration / summary(list(long_wall))["median"]
    rtf_cpu = cfg.duration / summary(list(long_cpu))["median"]  # the run on a core of its own
    if not math.isfinite(rtf):
        raise RuntimeError("truth: no finite run time")
    pred, ms = _prediction_timing(cfg, model, law, spec, say)
    section = {
        "name": "truth",
        "title": "Realistic loop on the default truth plant, and the exact loop prediction",
        "problem": {"rig": model.rig.name, "design_modes": model.n, "plant": spec.plant_order.to_json(),
                    "sample_time_s": float(spec.sample_time), "duration_s": cfg.duration, "estimator": "kalman",
                    "law": law.name, "loop_states": pred["loop_states"]},
        "accuracy": {"prediction_vs_python_control": pred["agreement"],
                     "check": "eigenvalues of the one-period map with |z| > 1e-3 (slower than 7/Ts), clusters "
                              "(a defective pole pair is perturbed by sqrt(eps)) compared by their mean",
                     "loop_peer": "same truth plant, sensors, noise and controller; scipy RK45 at its default "
                                  "tolerances (benchmark 2 measures the accuracy of this pairing)"},
        "repetitions": cfg.rounds,
        "first_run_s": first.wall_s, "backend": first.value.backend,
        "loop": {"times_s": {k: loop_rounds.stats(k) for k in loop_rounds.order},
                 "ratio": loop_rounds.ratio_stats("per-sample-solve_ivp", "workbench-compiled"),
                 "long_run_wall_s": summary(list(long_wall)), "real_time_factor": rtf,
                 "long_run_cpu_s": summary(list(long_cpu)), "real_time_factor_cpu": rtf_cpu,
                 "substeps": first.value.info.get("substeps")},
        "prediction_ms": ms, "python_control_vs_prediction": pred["ratio"],
        "prediction": pred["result"],
    }
    ratio, agreement = pred["ratio"], pred["agreement"]
    targets = [
        Target("truth: real-time factor, n = 3 on the default truth plant (1 ms, Kalman)", 300.0, "at_least", rtf,
               "x real time", f"{cfg.duration:g} s simulated, median of {cfg.rounds} runs, "
               f"{spec.plant_order.modes}-mode plant, {first.value.info.get('substeps')} substeps per sample; in "
               f"process CPU time {rtf_cpu:.0f}x (the wall time adds what other processes took)"),
        Target("truth: one loop prediction (one-period map, eigenvalues, beam modes)", 5.0, "at_most",
               ms["prediction_per_design"]["median"], "ms",
               f"median of {cfg.predictions}; with the estimator designed too: "
               f"{ms['predict_whole']['median']:.3g} ms; the same loop in python-control: "
               f"{ms['python_control']['median']:.4g} ms ({ratio:.3g}x), poles agreeing to {agreement:.2g}"),
    ]
    return section, targets


def _prediction_timing(cfg: TruthConfig, model: FsmsModel, law: Any, spec: SimulationSpec,
                       say: Callable[[str], None]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Time the loop prediction per design (parts built once), whole, and the python-control peer [ms]."""
    plant, ts = spec.plant_model, float(spec.sample_time)
    pred0 = predict(spec)  # warm: estimator and servo designed, matrices cached
    loop = RealisticLoop(spec)
    parts = LoopParts(plant_chain_model(plant, SensorSuite(plant, ts, loop.ts_servo)), loop.estimator, loop.servo,
                      law.linear_gain(), ts, loop.ts_servo)
    per_k = [timed(lambda: predict_parts(parts, plant, model.n)) for _ in range(cfg.predictions)]
    whole = [timed(lambda: predict(spec)) for _ in range(max(5, cfg.predictions // 5))]
    say("truth: the same loop in python-control (peer)")
    peer = [timed(lambda: python_control_poles(parts)) for _ in range(max(3, cfg.predictions // 5))]
    agreement = eigen_agreement(per_k[0].value, peer[0].value)
    ms = {k: summary([1e3 * t.wall_s for t in v]) for k, v in
          (("prediction_per_design", per_k), ("predict_whole", whole), ("python_control", peer))}
    ratio = ms["python_control"]["median"] / ms["prediction_per_design"]["median"]
    result = {"stable": pred0.stable, "least_damped_zeta": pred0.least_damped_zeta, "design_zeta": pred0.design_zeta}
    loop_states = int(parts.plant_chain.A.shape[0] + parts.estimator.n_states + 4)
    return {"agreement": agreement, "ratio": ratio, "result": result, "loop_states": loop_states}, ms
