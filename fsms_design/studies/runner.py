"""The study runner: cases in parallel through a ``concurrent.futures`` executor, cached.

Executors (:class:`Executors`):

- ``jobs == 1``: in this process, one case after the other (no pickling; for debugging);
- ``jobs > 1``: a local ``ProcessPoolExecutor`` (forkserver start method where available,
  one BLAS thread per worker);
- ``scheduler="tcp://host:8786"``: a Dask distributed cluster through
  ``Client(address).get_executor()``, so a large Monte Carlo moves to a cluster with no
  code change.

A case that raises is caught *in the worker* and comes back as a failed
:class:`~fsms_design.studies.core.CaseOutcome` with its error and traceback; a worker
that dies, or a case that cannot be pickled, fails that case the same way.  Nothing is
dropped and the other cases go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as _dt
import multiprocessing
import os
import pickle
import select
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..progress import progress_bar, progress_enabled
from .cache import CaseCache, case_key, case_seed, digest, package_digest
from .core import Case, CaseOutcome, Outcomes, Plan, StudyResult, kind_of
from .spec import Study

#: Thread-count variables pinned to 1 in worker processes (cases are small; the cores go to cases).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


@dataclass(frozen=True)
class Task:
    """What is sent to a worker: the case and its seed."""

    case: Case
    seed: int


def execute(task: Task) -> CaseOutcome:
    """Run one case (in a worker); any exception becomes a failed outcome."""
    t0 = time.perf_counter()
    try:
        value = task.case.func(task.case.params, np.random.default_rng(task.seed))
    except Exception as exc:  # a failed case is reported, never raised
        return CaseOutcome(task.case.key, False, None, _error_line(exc), traceback.format_exc(),
                           time.perf_counter() - t0, task.seed)
    try:  # the same rule in every executor: a value must travel between processes and into the cache
        pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        return CaseOutcome(task.case.key, False, None,
                           f"the case's value cannot be pickled (return plain data: numbers, strings, lists, "
                           f"dicts, numpy arrays): {_error_line(exc)}", traceback.format_exc(),
                           time.perf_counter() - t0, task.seed)
    return CaseOutcome(task.case.key, True, value, "", "", time.perf_counter() - t0, task.seed)


def _error_line(exc: BaseException) -> str:
    msg = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {msg[0] if msg else ''}".rstrip(": ")


def _end_with_runner(runner_pid: int) -> None:
    """Make this worker end with the study runner, and keep it out of the terminal's signals.

    Its own process group: a Ctrl-C at the terminal reaches the runner only, which then shuts
    the pool down in order.  A watchdog thread waits on the runner (a ``pidfd`` where the
    platform has one, else a poll every 0.5 s): when the runner is gone — killed outright by
    SIGKILL, which no handler sees — the worker kills its own process group (itself and, say,
    a compiler it started) at once instead of finishing its case for minutes.  (The
    forkserver cannot do it: its children hold its liveness pipe open.)
    """
    try:
        os.setpgid(0, 0)
    except OSError:  # pragma: no cover - not permitted (e.g. a session leader)
        pass

    def end() -> None:
        try:
            os.killpg(0, signal.SIGKILL)
        finally:  # pragma: no cover - killpg does not return
            os._exit(1)

    def watch() -> None:
        try:
            fd = os.pidfd_open(runner_pid)
        except (AttributeError, OSError):
            fd = None
        if fd is not None:
            select.select([fd], [], [])
            end()
        while True:  # pragma: no cover - platforms without pidfd
            try:
                os.kill(runner_pid, 0)
            except ProcessLookupError:
                end()
            time.sleep(0.5)

    threading.Thread(target=watch, name="fsms-runner-watchdog", daemon=True).start()


def _init_worker(runner_pid: int) -> None:
    _end_with_runner(runner_pid)
    try:
        from threadpoolctl import threadpool_limits

        globals()["_LIMITS"] = threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover - threadpoolctl is optional
        pass


# --------------------------------------------------------------------------- executors
class Executors:
    """The executor of a run, rebuilt if a local pool breaks (a worker died).

    Parameters
    ----------
    jobs
        Local worker processes (1: run in this process).
    scheduler
        Address of a Dask distributed scheduler; overrides ``jobs``.
    """

    def __init__(self, jobs: int = 1, scheduler: str | None = None) -> None:
        self.jobs = max(1, int(jobs))
        self.scheduler = scheduler
        self._pool: cf.Executor | None = None
        self._client: Any = None

    @property
    def description(self) -> str:
        """Where cases run, in words (for the report)."""
        if self.scheduler:
            return f"Dask distributed scheduler {self.scheduler}"
        return "this process (serial)" if self.jobs == 1 else f"{self.jobs} local worker processes"

    def get(self) -> cf.Executor | None:
        """The executor (``None`` for serial execution in this process)."""
        if self.scheduler:
            if self._client is None:
                from distributed import Client

                self._client = Client(self.scheduler)
                self._pool = self._client.get_executor(pure=False)
            return self._pool
        if self.jobs == 1:
            return None
        if self._pool is None:
            for var in THREAD_VARS:  # inherited by the worker processes
                os.environ.setdefault(var, "1")
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
            if ctx.get_start_method() == "forkserver":
                ctx.set_forkserver_preload(["fsms_design.studies.kinds", "fsms_design.report"])
            self._pool = cf.ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx,
                                                initializer=_init_worker, initargs=(os.getpid(),))
        return self._pool

    def discard(self) -> None:
        """Drop a broken local pool (the next :meth:`get` starts a new one)."""
        if self._pool is not None and self._client is None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        """Shut everything down."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        if self._client is not None:
            self._client.close()
        self._pool = self._client = None

    def __enter__(self) -> Executors:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- running
@dataclass(frozen=True)
class StudyRun:
    """A study after its run: the result (or the error that stopped assembling it) and how it went.

    Attributes
    ----------
    study
        The study.
    result
        What the kind assembled; ``None`` when planning or assembling failed.
    outcomes
        Every case's outcome (failed ones included).
    error, traceback
        Why the study itself failed (planning or assembling), else ``""``.
    study_key
        Hash of the study table, its rigs, the whole package (:func:`~.cache.package_digest`:
        a template edit re-renders the report) and every case key.
    wall_s
        Wall time of planning, the cases and assembling [s].
    started
        UTC start time (ISO 8601).
    executor
        Where the cases ran.
    """

    study: Study
    result: StudyResult | None
    outcomes: Outcomes
    error: str
    traceback: str
    study_key: str
    wall_s: float
    started: str
    executor: str

    @property
    def ok(self) -> bool:
        """No case failed and the study assembled."""
        return self.result is not None and not self.outcomes.failed

    @property
    def status(self) -> str:
        """``ok``, ``failed cases`` or ``failed``."""
        if self.result is None:
            return "failed"
        return "failed cases" if self.outcomes.failed else "ok"


def study_key(study: Study, case_keys: Sequence[str]) -> str:
    """Hash of everything a study's report depends on (table, rigs, code, cases)."""
    return digest({"table": study.table, "rigs": [list(r) for r in study.rigs], "code": package_digest(),
                   "figures": study.figures, "tables": study.tables, "cases": list(case_keys)})


def run_cases(tasks: Sequence[Task], executors: Executors, cache: CaseCache, *, force: bool = False,
              label: str = "", show_progress: bool | None = None) -> Outcomes:
    """Run tasks (cache first), in parallel; return every outcome in task order."""
    enabled = progress_enabled() if show_progress is None else show_progress
    keys = {t.case.key: case_key(t.case, t.seed) for t in tasks}
    done: dict[str, CaseOutcome] = {}
    with progress_bar(len(tasks), label, "case", enabled, leave=True) as bar:
        todo = []
        for t in tasks:
            hit = None if force else cache.get(keys[t.case.key])
            if hit is not None:
                done[t.case.key] = hit
                bar.update(1)
            else:
                todo.append(t)
        for out in _compute(todo, executors, bar):
            done[out.key] = out
            cache.put(keys[out.key], out)
    return Outcomes([done[t.case.key] for t in tasks])


def _compute(tasks: Sequence[Task], executors: Executors, bar: Any) -> Iterator[CaseOutcome]:
    pool = executors.get() if tasks else None
    if pool is None:
        for t in tasks:
            bar.update(1)
            yield execute(t)
        return
    futures: dict[cf.Future, Task] = {}
    for t in tasks:
        try:
            futures[pool.submit(execute, t)] = t
        except Exception as exc:  # e.g. an unpicklable case: fail that case only
            bar.update(1)
            yield CaseOutcome(t.case.key, False, None, f"could not submit: {_error_line(exc)}",
                              traceback.format_exc(), 0.0, t.seed)
    broken = False
    for fut in cf.as_completed(futures):
        t = futures[fut]
        bar.update(1)
        try:
            yield fut.result()
        except Exception as exc:  # a worker died or the result could not come back
            broken |= isinstance(exc, cf.process.BrokenProcessPool)
            yield CaseOutcome(t.case.key, False, None, f"worker failure: {_error_line(exc)}",
                              "".join(traceback.format_exception(exc)), 0.0, t.seed)
    if broken:
        executors.discard()


def planned_key(study: Study, plan: Plan) -> str:
    """The study key of ``study`` run with ``plan`` (known before anything runs)."""
    return study_key(study, [case_key(c, case_seed(study.seed, c.key)) for c in plan.cases])


def plan_study(study: Study) -> Plan:
    """The kind's plan for ``study``; a bad study value raises :class:`~fsms_design.errors.FsmsError`."""
    return kind_of(study.kind).plan(study)


@dataclass(frozen=True)
class Computed:
    """A study whose cases have run (picklable: it can be assembled and reported in another process)."""

    study: Study
    outcomes: Outcomes
    study_key: str
    compute_s: float
    started: str
    executor: str
    error: str = ""
    traceback: str = ""


def compute_study(study: Study, executors: Executors | None = None, cache: CaseCache | None = None, *,
                  plan: Plan | None = None, force: bool = False, show_progress: bool | None = None) -> Computed:
    """Plan (unless ``plan`` is given) and run every case of ``study`` (cache first).

    Bad study values raise :class:`~fsms_design.errors.FsmsError` from planning, before
    anything runs; a failure of the machinery itself is recorded in the result.
    """
    executors = executors or Executors(1)
    cache = cache or CaseCache(None)
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    plan = plan or plan_study(study)
    skey = planned_key(study, plan)
    tasks = [Task(c, case_seed(study.seed, c.key)) for c in plan.cases]
    try:
        outcomes = run_cases(tasks, executors, cache, force=force, label=study.name, show_progress=show_progress)
        err = tb = ""
    except Exception as exc:  # reported in the study's report and the index
        outcomes, err, tb = Outcomes([]), _error_line(exc), traceback.format_exc()
    return Computed(study, outcomes, skey, time.perf_counter() - t0, started, executors.description, err, tb)


def assemble_study(computed: Computed, plan_fn: Callable[[Study], Plan] | None = None) -> StudyRun:
    """Assemble the result of a computed study; a failure (a bug in the kind) is recorded, not raised.

    ``plan_fn`` (default: the registered kind's) rebuilds the plan, whose ``assemble`` is
    called; passing it lets another process assemble a kind it has not imported.
    """
    study = computed.study
    t0 = time.perf_counter()
    result, err, tb = None, computed.error, computed.traceback
    if not err:
        try:
            plan = (plan_fn or kind_of(study.kind).plan)(study)
            result = plan.assemble(study, computed.outcomes)
        except Exception as exc:  # reported in the study's report and the index
            err, tb = _error_line(exc), traceback.format_exc()
    return StudyRun(study, result, computed.outcomes, err, tb, computed.study_key,
                    computed.compute_s + time.perf_counter() - t0, computed.started, computed.executor)


def run_study(study: Study, executors: Executors | None = None, cache: CaseCache | None = None, *,
              plan: Plan | None = None, force: bool = False, show_progress: bool | None = None) -> StudyRun:
    """Plan, compute and assemble one study (:func:`compute_study` then :func:`assemble_study`)."""
    computed = compute_study(study, executors, cache, plan=plan, force=force, show_progress=show_progress)
    return assemble_study(computed)
