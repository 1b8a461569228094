"""The controller interface, the fallback chain and the statistics shared by every MPC.

A simulator calls a controller through the :class:`~fsms_design.controller.VibrationLaw`
protocol (the one every vibration law satisfies): ``reset()``, then ``command(x_hat, t)``
once per loop sample, which returns the joint acceleration demand ``ddq_r`` [rad/s²].
:class:`MpcController` implements it on top of a subclass's ``_solve`` and guarantees a
finite command within the acceleration limit at every call:

1. a non-finite ``x_hat`` is not solved (counted as ``invalid_state``);
2. a solve is accepted only if the solver reports success **and** the subclass's own
   checks pass (primal/dual residuals computed from the returned iterate, finite values);
3. otherwise the command comes from the *shifted previous plan* (the move the last
   accepted plan scheduled for this sample), else from the *saturated LQR* of the same
   weights (:meth:`MpcDescription.lqr_command`), else (no usable state) *zero*.

Worst case: every step after the first has a time budget (default: the MPC sample time); the
solver gets what is left of it as its time limit and an iteration cap, and a solve it stops is
rejected (``time_limit``), so a step falls back to the shifted plan instead of blocking past
its sample.  The budget is counted in the thread's CPU time: what the step takes on a core of
its own, as on the controller's target.  Time the operating system gives to other processes
(a loaded, shared machine) does not count, so a simulated closed loop does not depend on the
machine's load; a solver that its wall-clock limit stopped while the step still had CPU time
left is resumed from where it stopped.  :meth:`MpcController.stats` states each step's iterations and whether it met its
tolerance, and the slowest step against the period.

Every fallback is counted by kind and every rejected solve by reason, and the run gets a
:class:`~fsms_design.status.Verdict` (:meth:`MpcController.verdict`): ``ok`` when every step
was solved within tolerance, ``warning`` with the counts when steps fell back or could not
meet the soft limits but the loop went on, ``failed`` when no step was solved.

Multi-rate use: the MPC re-plans every ``Ts`` of its description.  A loop that samples
faster gets the planned move held between MPC samples (the prediction assumes exactly
that zero-order hold); a loop that samples slower re-plans at every call (set the MPC
``Ts`` to the loop's sample time then).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..frozen import readonly
from ..status import Status, Verdict
from .description import MpcDescription

Array = NDArray[np.float64]

FALLBACK_KINDS: tuple[str, ...] = ("shifted_plan", "lqr", "zero")
FAILURE_REASONS: tuple[str, ...] = ("invalid_state", "solver_status", "residual", "time_limit", "exception")


@dataclass(frozen=True)
class Plan:
    """An accepted MPC solution in physical units.

    Attributes
    ----------
    t0
        Time of the state it was computed from [s].
    u
        Planned joint accelerations ``(N,)`` [rad/s²].
    states
        The predicted states ``(N+1, nx)``, or a function that computes them: a controller
        that does not need them itself (the linear dense MPC) leaves them to the reader of
        :attr:`x`, as most steps' plans are only used for their first move.
    slack_max
        Largest soft-constraint slack (scaled units; > 0 means a state limit could not be met).
    iterations
        Solver iterations.
    """

    t0: float
    u: Array
    states: Array | Callable[[], Array] = field(repr=False)
    slack_max: float
    iterations: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "u", readonly(self.u))

    @cached_property
    def x(self) -> Array:
        """Predicted states ``(N+1, nx)`` (``x[0]`` is the measured state), read-only."""
        return readonly(self.states() if callable(self.states) else self.states)


class SolveRejectedError(Exception):
    """Raised by ``_solve`` when a solution is not acceptable; ``reason`` is one of FAILURE_REASONS.

    ``iterations`` is what the solver spent before it stopped (0 if it did not run).
    """

    def __init__(self, reason: str, detail: str = "", iterations: int = 0) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
        self.iterations = int(iterations)


class MpcController(ABC):
    """Base of the MPC controllers: sampling, fallback chain and statistics.

    Parameters
    ----------
    description
        The problem.
    slack_tol
        A plan whose largest slack exceeds this (scaled units) counts as an infeasible step.
    time_budget
        CPU time a step may take [s] (default: the MPC sample time; module docstring).  The
        solver gets what is left of it (:meth:`solve_time_limit`, :meth:`remaining_time`) as its time limit; a solve it
        stops is rejected (``time_limit``) and the step falls back to the shifted previous plan.  ``math.inf``
        removes the limit (for tight-tolerance checks).  The first step after :meth:`reset` is
        not limited: it is the cold start (no warm start, no previous plan to fall back to),
        which a real loop makes before it starts.

    Notes
    -----
    Subclasses implement ``_solve(x_hat, t, previous) -> Plan`` (raising :class:`SolveRejectedError`)
    and may override ``_reset_solver()``.
    """

    kind = "mpc"
    #: The QP solver of the controller (``"dense"``, ``"osqp"``; ``"ipopt"``/``"sqp"`` for the NMPC).
    solver_name = ""

    def __init__(self, description: MpcDescription, *, slack_tol: float = 1e-3,
                 time_budget: float | None = None) -> None:
        self.description = description
        self.n_states = description.nx
        self.slack_tol = float(slack_tol)
        budget = description.settings.sample_time if time_budget is None else float(time_budget)
        if not budget > 0.0:
            raise ValueError(f"time_budget = {time_budget!r}: expected a positive time [s]")
        self.time_budget = budget
        self._deadline = math.inf  # thread CPU time at which the current step's budget runs out
        self._wall_deadline = math.inf  # the same budget counted from the step's start in wall time
        self._a_max = description.accel_limit_value
        self.reset()

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget plans, warm starts and statistics."""
        self._plan: Plan | None = None
        self._held = 0.0
        self._next_t = -math.inf
        self._last_t = -math.inf
        self._times_ms: list[float] = []
        self._cpu_ms: list[float] = []
        self._iterations: list[int] = []
        self._step_iterations: list[int] = []
        self._step_converged: list[bool] = []
        self._fallbacks: Counter[str] = Counter()
        self._failures: Counter[str] = Counter()
        self._infeasible = 0
        self._steps = 0
        self.last_failure: str = ""
        self._reset_solver()

    def command(self, x_hat: np.ndarray, t: float) -> float:
        """Joint acceleration demand [rad/s²]; re-plans at the MPC sample instants (module docstring)."""
        t = float(t)
        ts = self.description.settings.sample_time
        if t >= self._next_t - 1e-6 * ts or t < self._last_t:
            self._held = self._step(np.asarray(x_hat, dtype=float).ravel(), t)
            self._next_t = t + ts
        self._last_t = t
        return self._held

    # ------------------------------------------------------------------ statistics
    def stats(self) -> dict[str, Any]:
        """Solve-time statistics [ms], iteration counts, infeasible steps and fallbacks by kind.

        ``solve_ms_*`` are wall times of each MPC step (model update, solve, checks);
        ``solve_cpu_ms_*`` the same steps in this thread's CPU time, which excludes time the
        operating system gave to other processes (the spread of wall times on a shared machine).
        ``infeasible_steps`` counts accepted plans whose slacks exceed ``slack_tol`` (the state
        limits could not all be met from that state); ``rejected`` counts refused solves by reason.
        ``period_ms`` is the MPC sample time (a step slower than it would miss its sample) and
        ``verdict`` the run's :meth:`verdict` as JSON.  The worst case: ``slowest_step_ms``
        against ``period_ms`` (``slowest_step_period_fraction``), ``steps_over_period`` and
        ``time_budget_ms``.  Per step (every call that planned, in order):
        ``iterations_per_step`` (solver iterations, also of rejected solves) and
        ``tolerance_met_per_step`` (the solve was accepted: the solver converged and the own
        checks passed), with ``tolerance_met_steps`` their count.
        """
        times = np.asarray(self._times_ms)
        cpu = np.asarray(self._cpu_ms)
        its = np.asarray(self._iterations)
        period = 1e3 * self.description.settings.sample_time
        slowest = float(times.max()) if times.size else None

        def pct(a: Array, p: float) -> float | None:
            return float(np.percentile(a, p)) if a.size else None

        return {
            "controller": self.kind,
            "steps": self._steps,
            "solve_ms_median": pct(times, 50),
            "solve_ms_p99": pct(times, 99),
            "solve_ms_max": float(times.max()) if times.size else None,
            "solve_cpu_ms_median": pct(cpu, 50),
            "solve_cpu_ms_p99": pct(cpu, 99),
            "solve_cpu_ms_max": float(cpu.max()) if cpu.size else None,
            "iterations_median": pct(its, 50),
            "iterations_max": int(its.max()) if its.size else None,
            "infeasible_steps": self._infeasible,
            "fallbacks": {k: self._fallbacks.get(k, 0) for k in FALLBACK_KINDS},
            "fallbacks_total": int(sum(self._fallbacks.values())),
            "rejected": {k: self._failures.get(k, 0) for k in FAILURE_REASONS},
            "period_ms": period,
            "time_budget_ms": 1e3 * self.time_budget,
            "slowest_step_ms": slowest,
            "slowest_step_period_fraction": None if slowest is None else slowest / period,
            "steps_over_period": int(np.sum(times > period)),
            "solver": self.solver_name,
            "iterations_per_step": list(self._step_iterations),
            "tolerance_met_per_step": list(self._step_converged),
            "tolerance_met_steps": int(sum(self._step_converged)),
            "verdict": self.verdict().to_json(),
        }

    def remaining_time(self) -> float:
        """What is left of the current step's CPU-time budget [s] (the time limit of a resumed solve)."""
        return self._deadline - time.thread_time()

    def solve_time_limit(self) -> float:
        """The time limit of the step's first solve [s]: the budget less the wall time the step has taken.

        Never more than :meth:`remaining_time` (a thread's CPU time cannot advance faster than
        the wall clock), and it needs no system call while wall time is left: the CPU clock is
        read only to resume a solve the wall clock stopped, or where the wall clock says the
        budget is spent (the thread descheduled on a busy machine): the budget is CPU time, so
        :meth:`remaining_time` then decides whether the step still solves.
        """
        left = self._wall_deadline - time.perf_counter()
        return left if left > 0.0 else self.remaining_time()

    def verdict(self) -> Verdict:
        """How the run went: ``ok``, ``warning`` (fallbacks or infeasible steps) or ``failed`` (none solved).

        The reason gives the counts; ``numbers`` holds them with the worst step time and the period.
        """
        steps, solved, infeasible = self._steps, len(self._iterations), self._infeasible
        fallbacks = int(sum(self._fallbacks.values()))
        period = 1e3 * self.description.settings.sample_time
        numbers = {"steps": steps, "solved": solved, "fallbacks": fallbacks, "infeasible_steps": infeasible,
                   "solve_ms_max": max(self._times_ms, default=None), "period_ms": period,
                   "steps_over_period": sum(ms > period for ms in self._times_ms),
                   "time_limit_steps": self._failures.get("time_limit", 0)}
        if steps == 0:
            return Verdict(Status.WARNING, "no MPC step has run", numbers)
        fell_back = (f"{fallbacks} of {steps} MPC steps fell back ({_counts(self._fallbacks)}; "
                     f"rejected: {_counts(self._failures)})")
        if solved == 0:
            last = " ".join(self.last_failure.split())  # one line, whatever the solver wrote
            return Verdict(Status.FAILED, f"no MPC step was solved: {fell_back}; last: {last}", numbers)
        parts = [fell_back] if fallbacks else []
        if infeasible:
            parts.append(f"{infeasible} of {solved} solved steps could not meet the soft limits "
                         f"(slack > {self.slack_tol:g})")
        if parts:
            return Verdict(Status.WARNING, "; ".join(parts), numbers)
        slowest = max(self._times_ms, default=math.nan)
        return Verdict(Status.OK, f"all {steps} MPC steps solved within tolerance (slowest {slowest:.3g} ms "
                       f"of the {period:g} ms period)", numbers)

    def linear_gain(self, q_r0: float = 0.0) -> Array:
        """The law's linearisation where no limit is active: the unconstrained LQR ``K`` (physical units).

        With a DARE terminal weight and inactive constraints the MPC's first move *is* the
        LQR's, so this is what a linear analysis of the closed loop should use.
        """
        return self.description.lqr_gain_physical.copy()

    @property
    def plan(self) -> Plan | None:
        """The last accepted plan (``None`` before the first one)."""
        return self._plan

    @property
    def solve_times_ms(self) -> Array:
        """Wall time of every MPC step (model update, solve and checks) [ms]."""
        return np.asarray(self._times_ms, dtype=float)

    # ------------------------------------------------------------------ internals
    def _reset_solver(self) -> None:  # noqa: B027 - an optional hook, deliberately not abstract
        """Reset warm starts of the solver (subclasses that keep any)."""

    @abstractmethod
    def _solve(self, x_hat: Array, t: float, previous: Plan | None) -> Plan:
        """One MPC solve from ``x_hat`` at ``t`` [s]; raises :class:`SolveRejectedError` if not acceptable."""

    def _step(self, x_hat: Array, t: float) -> float:
        self._steps += 1
        # a finite xᵀx means every entry is finite; only a non-finite one (or an overflow) is looked at closely
        if x_hat.shape != (self.n_states,) or not (math.isfinite(x_hat @ x_hat) or np.isfinite(x_hat).all()):
            self._failures["invalid_state"] += 1
            self.last_failure = "invalid_state: non-finite or mis-shaped state estimate"
            self._record_step(0, False)
            return self._fallback(None, t)
        start, start_cpu = time.perf_counter(), time.thread_time()
        first = not self._times_ms  # the first solve after reset(): a cold start, not limited (module docstring)
        self._deadline = math.inf if first else start_cpu + self.time_budget
        self._wall_deadline = math.inf if first else start + self.time_budget
        try:
            plan = self._solve(x_hat, t, self._plan)
        except SolveRejectedError as exc:
            self._record_time(start, start_cpu, exc.iterations, False)
            self._failures[exc.reason] += 1
            self.last_failure = str(exc)
            return self._fallback(x_hat, t)
        except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._record_time(start, start_cpu, 0, False)
            self._failures["exception"] += 1
            self.last_failure = f"exception: {exc}"
            return self._fallback(x_hat, t)
        self._record_time(start, start_cpu, plan.iterations, True)
        self._iterations.append(plan.iterations)
        if plan.slack_max > self.slack_tol:
            self._infeasible += 1
        self._plan = plan
        a_max = self._a_max
        return min(max(float(plan.u[0]), -a_max), a_max)

    def _record_time(self, start: float, start_cpu: float, iterations: int, met: bool) -> None:
        """A step that planned: its wall and CPU time since ``start``/``start_cpu`` [s], iterations and tolerance."""
        self._times_ms.append(1e3 * (time.perf_counter() - start))
        self._cpu_ms.append(1e3 * (time.thread_time() - start_cpu))
        self._record_step(iterations, met)

    def _record_step(self, iterations: int, met: bool) -> None:
        self._step_iterations.append(int(iterations))
        self._step_converged.append(bool(met))

    def _fallback(self, x_hat: Array | None, t: float) -> float:
        a_max = self.description.accel_limit_value
        plan = self._plan
        if plan is not None:
            age = round((t - plan.t0) / self.description.settings.sample_time)
            if 0 <= age < plan.u.size and math.isfinite(plan.u[age]):
                self._fallbacks["shifted_plan"] += 1
                return float(np.clip(plan.u[age], -a_max, a_max))
        if x_hat is not None:
            u = self.description.lqr_command(x_hat)
            if math.isfinite(u):
                self._fallbacks["lqr"] += 1
                return u
        self._fallbacks["zero"] += 1
        return 0.0


def _counts(counter: Counter[str]) -> str:
    """``"kind n, kind n"`` of the non-zero entries of a counter."""
    return ", ".join(f"{k} {v}" for k, v in counter.items() if v)


def shift_plan_guess(plan: Plan, description: MpcDescription, steps: int = 1) -> tuple[Array, Array]:
    """Shift a plan by ``steps`` samples for warm starts; the tail is extended with the saturated LQR.

    Returns
    -------
    x, u
        Guessed states ``(N+1, nx)`` and inputs ``(N,)`` in physical units (new arrays).
    """
    d = description
    n = plan.u.size
    steps = int(min(max(steps, 0), n))
    x, u = np.empty(plan.x.shape), np.empty(n)  # new arrays: the caller may write into them
    x[: n + 1 - steps] = plan.x[steps:]
    u[: n - steps] = plan.u[steps:]
    if steps:
        lm = d.scaled_model
        a, b = lm.A, lm.B[:, 0]
        s = d.to_scaled(x[n - steps])
        for i in range(n - steps, n):
            v = d.lqr_v(s)
            s = a @ s + b * v
            u[i] = v * d.input_scale
            x[i + 1] = d.to_physical(s)
    return x, u


class SaturatedLqr:
    """The unconstrained discrete LQR of an MPC description, saturated at the acceleration limit.

    The same weights as the MPC (so, without active limits, the MPC and this law coincide);
    used as the last fallback and as the unconstrained reference in tests and studies.
    """

    kind = "lqr"

    def __init__(self, description: MpcDescription) -> None:
        self.description = description
        self.n_states = description.nx

    def reset(self) -> None:
        """Nothing to forget (static law)."""

    def linear_gain(self, q_r0: float = 0.0) -> Array:
        """``K`` in physical units (the law below saturation)."""
        return self.description.lqr_gain_physical.copy()

    def command(self, x_hat: np.ndarray, t: float) -> float:
        """``u = sat(−K S (x̂ − x_eq))`` [rad/s²]; zero for a non-finite estimate."""
        x = np.asarray(x_hat, float).ravel()
        if not np.all(np.isfinite(x)):
            return 0.0
        return self.description.lqr_command(x)
