"""Per-step timing of the MPC controllers in a closed loop (for the benchmark script).

``python -m fsms_design.mpc.speed [--controller mpc] [--modes 2] [--horizon 50] [--sample-time 0.01]``
prints one JSON object: the controller's :meth:`~fsms_design.mpc.MpcController.stats`
(wall and thread-CPU times of every MPC step: model update, solve and checks) for a pluck
on the chosen rig with the joint limit active, plus the problem size.  No timing is asserted
anywhere; the benchmark compares it side by side with its peers.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..config import load_rig
from ..io import dumps
from ..model import FsmsModel
from ..numerics import pluck_state
from ..plant import DisturbanceSpec
from ..sim import SimulationSpec, simulate
from . import KINDS, DenseMpc, LinearMpc, MpcDescription, build_controller


def step_benchmark(config: str | None = None, *, kind: str = "mpc", modes: int = 2, horizon: int = 50,
                   sample_time: float = 0.01, joint_limit: float = 0.1, pluck: float = 0.05,
                   duration: float = 10.0, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the ideal closed loop once and return the step statistics and the closed-loop cost.

    The loop is the simulator's sampled ideal loop (perfect servo, ideal state feedback, the
    command held over each sample) from a pluck; one MPC step per sample ``t_k <= duration``.

    The defaults are the benchmark's case: n = 2 (6 states), N = 50, Ts = 10 ms, a 0.1 rad joint
    limit and a 50 mm pluck, which drives the unconstrained LQR of the same weights to 0.15 rad.
    """
    model = FsmsModel(load_rig(config, modes=modes))
    desc = MpcDescription.from_rig(model, horizon=horizon, sample_time=sample_time, joint_limit=joint_limit)
    ctrl = build_controller(kind, desc, **(options or {}))
    run = simulate(SimulationSpec(model, ctrl, disturbance=DisturbanceSpec("none"), ideal=True,
                                  initial_state=pluck_state(model, pluck), duration=duration, sample_time=sample_time,
                                  plant_modes=model.n))  # the controller timed on its own model
    out = ctrl.stats()
    out.update(
        status=run.status.value,
        closed_loop_cost=desc.closed_loop_cost(run.x, run.u),
        peak_joint_rad=float(abs(run.x[:, 0]).max()),
        n_states=desc.nx, horizon=horizon, sample_time_s=sample_time, joint_limit_rad=joint_limit,
        pluck_m=pluck, config=model.rig.name,
    )
    if isinstance(ctrl, LinearMpc):
        lay = ctrl.qp.layout
        out.update(qp_form="sparse", qp_variables=lay.n_var, qp_constraints=lay.n_con, qp_nnz_A=int(ctrl.qp.A.nnz),
                   qp_nnz_P=int(ctrl.qp.P.nnz))
    elif isinstance(ctrl, DenseMpc):
        out.update(qp_form="dense", qp_variables=horizon, qp_constraints=horizon + int(ctrl.cq.lb.size))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fsms_design.mpc.speed", description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None)
    p.add_argument("--controller", choices=KINDS, default="mpc")
    p.add_argument("--modes", type=int, default=2)
    p.add_argument("--horizon", type=int, default=50)
    p.add_argument("--sample-time", type=float, default=0.01)
    p.add_argument("--joint-limit", type=float, default=0.1)
    p.add_argument("--pluck", type=float, default=0.05)
    p.add_argument("--duration", type=float, default=10.0)
    a = p.parse_args(argv)
    print(dumps(step_benchmark(a.config, kind=a.controller, modes=a.modes, horizon=a.horizon,
                               sample_time=a.sample_time, joint_limit=a.joint_limit, pluck=a.pluck,
                               duration=a.duration)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
