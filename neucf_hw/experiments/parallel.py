"""Experiment cells in parallel: worker processes, each with its own embedded lockstep emulator.

The unit of work is a cell (scenario, setup, repeat) with every controller of the plan: the first
controller sets the pace of the others (``runner.run_cell``), so a cell never splits. Every cell
runs on a fresh emulator (its own free loopback ports) in a worker process, so its numbers depend
on the cell alone, not on which worker ran it or what ran before: the tables are the same byte for
byte for any number of workers, and the output keeps the plan's order.

Ctrl-C (or any failure) stops every worker and its emulator; the runs of completed cells are kept
and the tables written from them. A worker that dies (killed, out of memory) is reported, its
cell's partial runs are dropped and the cell is run again on a new worker.
"""
from __future__ import annotations

import contextlib
import itertools
import logging
import logging.handlers
import multiprocessing as mp
import os
import pickle
import queue
import signal
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Optional

from ..kortex import interrupts
from ..neucf import NeuCFParams
from .records import ResultsStore, TrialResult
from .runner import ExperimentPlan, run_cell
from .scenarios import Scenario, Setup

log = logging.getLogger(__name__)

MAX_RERUNS = 2  # a cell whose worker died this many times fails the set
POLL_S = 0.2
STOP_GRACE_S = 10.0
# one BLAS and one OpenCV thread per worker: N workers share the cores, and results must not depend
# on N (OpenCV's pool costs a worker more CPU than it saves on the camera's small images)
SINGLE_THREAD_ENV = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                            "OPENCV_FOR_THREADS_NUM")}


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (empty where the platform cannot say or pin)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return []


def default_jobs() -> int:
    """The cores this process may run on."""
    return len(usable_cpus()) or os.cpu_count() or 1


def worker_cpus(jobs: int) -> list[Optional[int]]:
    """The CPU each of ``jobs`` workers keeps to, or None (free) for all of them where there are fewer
    CPUs than workers. A worker's runner and emulator threads take turns (lockstep): kept on one CPU,
    they hand over on it with their caches warm, instead of waking each other across CPUs. Measured
    (README, Benchmarks): 13-16 % less time with one worker on two CPUs; with every CPU busy, as
    with --jobs 2 on two, no change beyond the host's noise."""
    cpus = usable_cpus()
    if not cpus or jobs > len(cpus):
        return [None] * jobs
    return cpus[:jobs]


def _keep_to(cpu: Optional[int]) -> None:
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})  # this thread; the threads it starts inherit it
        except OSError as exc:  # e.g. the CPU was taken away meanwhile: run free
            log.debug("could not keep to CPU %d: %s", cpu, exc)


@dataclass(frozen=True)
class CellTask:
    index: int  # position in the plan: the output order
    scenario: Scenario
    setup: str
    repeat: int
    controllers: tuple[str, ...]
    params: Optional[NeuCFParams] = None
    param_set: int = 0  # a sweep's parameter set (1, 2, ...); 0: the plan's own parameters

    @property
    def setup_spec(self) -> Setup:
        """The scenario's setup this cell runs (``setup`` is its name)."""
        return next(su for su in self.scenario.setups if su.name == self.setup)

    @property
    def plan(self) -> ExperimentPlan:
        """The one-cell plan this cell runs."""
        return ExperimentPlan([self.scenario], controllers=self.controllers)

    @property
    def label(self) -> str:
        where = f"{self.scenario.name}/{self.setup} r{self.repeat}"
        return f"set {self.param_set} {where}" if self.param_set else where


def cell_tasks(plan: ExperimentPlan, params: Optional[NeuCFParams] = None, start: int = 0,
               param_set: int = 0) -> list[CellTask]:
    return [CellTask(start + i, sc, su.name, r, tuple(plan.controllers), params, param_set)
            for i, (sc, su, r) in enumerate(plan.cells())]


def run_task(task: CellTask, on_result: Callable[[TrialResult], None]) -> None:
    """One cell on a fresh embedded emulator."""
    from .embedded import embedded_world

    with embedded_world() as world:
        run_cell(world, task.plan, task.scenario, task.setup_spec, task.repeat, on_result, task.params)


class _Stopped(BaseException):
    """SIGTERM from the parent: leave the cell, stopping the arm and the emulator on the way out."""


def _on_sigterm(signum, frame) -> None:
    raise _Stopped()


def _raise_sigterm() -> None:
    signal.raise_signal(signal.SIGTERM)


def _stop_on_sigterm() -> None:
    """A worker leaves its cell on SIGTERM (the parent's stop), never on SIGINT (the parent decides)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    # a stop that lands where Python cannot raise (a weakref callback) is delivered again, not lost
    sys.unraisablehook = interrupts.redelivering(_Stopped, _raise_sigterm, sys.unraisablehook)


def _portable(exc: BaseException) -> BaseException:
    """The exception itself if it survives pickling, else a RuntimeError with its text."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _ignore_sigint() -> None:
    """A worker ignores Ctrl-C (its parent stops it); it was born with SIGINT blocked (``_spawning``),
    so one pressed while it started is dropped here, not raised in it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _worker_main(worker_id: int, inbox, outbox, log_level: int, cpu: Optional[int] = None) -> None:
    """A worker process: cells from ``inbox`` until None; runs, logs and errors to ``outbox``."""
    _ignore_sigint()
    _stop_on_sigterm()
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(outbox)]
    root.setLevel(log_level)
    _keep_to(cpu)  # before any thread starts (the queue's feeder starts with the first message)
    parent = os.getppid()
    try:
        while os.getppid() == parent:
            try:
                task = inbox.get(timeout=1.0)
            except queue.Empty:
                continue
            if task is None:
                return
            try:
                run_task(task, lambda r: outbox.put(("run", worker_id, task.index, r)))
            except Exception as exc:
                outbox.put(("error", worker_id, task.index, _portable(exc)))
                continue
            outbox.put(("done", worker_id, task.index, None))
    except _Stopped:
        outbox.cancel_join_thread()  # the parent no longer reads: exit without flushing


@contextlib.contextmanager
def _spawning() -> Iterator[None]:
    """While workers start: one BLAS and OpenCV thread each, and SIGINT blocked. A worker is born
    with it blocked (the signal mask outlives exec), so a Ctrl-C during its start-up prints no
    traceback there (``_ignore_sigint`` then ignores it for good; the parent stops the workers);
    in the parent it waits, pending, and is handled once the workers are started: ignoring it
    here instead, as before, lost a Ctrl-C pressed while workers were being started."""
    saved_env = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[Callable[[], None]]:
    """Ctrl-C only sets a flag; the returned ``check`` raises KeyboardInterrupt at a loop's safe
    points, so an interruption never lands half way through keeping a cell's runs."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT) if main else None
    if not main or previous in (signal.SIG_IGN, None):
        yield lambda: None
        return
    requested: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: requested.append(signum))

    def check() -> None:
        if requested:
            raise KeyboardInterrupt

    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, previous)


def _pending(q) -> list:
    """What a queue holds now, without waiting."""
    items = []
    while True:
        try:
            items.append(q.get_nowait())
        except queue.Empty:
            return items
        except Exception as exc:  # a message half written by a worker that was killed
            log.debug("dropped an unreadable message from a worker: %s", exc)
            return items


class _Worker:
    """One worker process with its own queues: a worker killed while it writes can leave its queue's
    lock taken, so no other worker may share it (a shared outbox then blocks everyone)."""

    def __init__(self, ctx, worker_id: int, log_level: int, cpu: Optional[int] = None) -> None:
        self.id = worker_id
        self.cpu = cpu
        self.inbox = ctx.Queue()
        self.outbox = ctx.Queue()
        self.task: Optional[CellTask] = None
        self.process = ctx.Process(target=_worker_main, args=(worker_id, self.inbox, self.outbox, log_level, cpu),
                                   name=f"neucf-worker-{worker_id}", daemon=True)
        self.process.start()


@dataclass(frozen=True)
class Event:
    kind: str  # "run" (value: TrialResult), "done", "error" (value: the exception), "lost" (value: exit code)
    task: CellTask
    value: object = None


class CellPool:
    """``jobs`` worker processes; ``assign`` a cell to an idle one, ``events`` for what came back."""

    def __init__(self, jobs: int) -> None:
        self._ctx = mp.get_context("spawn")  # a clean interpreter: no inherited threads or sockets
        self._log_level = logging.getLogger().getEffectiveLevel()
        self._ids = itertools.count(1)
        self._idle_deaths = 0
        self.workers: list[_Worker] = []
        with _spawning():
            self.workers = [_Worker(self._ctx, next(self._ids), self._log_level, cpu) for cpu in worker_cpus(jobs)]

    def idle(self) -> list[_Worker]:
        return [w for w in self.workers if w.task is None and w.process.is_alive()]

    def assign(self, worker: _Worker, task: CellTask) -> None:
        worker.task = task
        worker.inbox.put(task)

    def events(self, timeout: float) -> list[Event]:
        """What the workers sent (waiting up to ``timeout`` for the first), then the lost cells."""
        out = self._drain(timeout)
        dead = [w for w in self.workers if not w.process.is_alive()]
        if dead:
            out += self._drain(0.0)  # what a dying worker sent just before
        for w in dead:
            self.workers.remove(w)
            if w.task is not None:
                out.append(Event("lost", w.task, w.process.exitcode))
            else:
                self._idle_deaths += 1
                if self._idle_deaths > MAX_RERUNS * max(1, len(self.workers) + 1):
                    raise RuntimeError(f"experiment workers keep dying without a cell (last exit code "
                                       f"{w.process.exitcode}); run with --jobs 1 --log-level DEBUG to see why")
            with _spawning():  # the new worker keeps to the CPU of the one it replaces
                self.workers.append(_Worker(self._ctx, next(self._ids), self._log_level, w.cpu))
        return out

    def _drain(self, timeout: float) -> list[Event]:
        """Everything the live workers sent, waiting up to ``timeout`` for the first item."""
        out: list[Event] = []
        deadline = time.monotonic() + timeout
        while True:
            got = False
            for worker in list(self.workers):
                for item in _pending(worker.outbox):
                    got = True
                    event = self._event(worker, item)
                    if event is not None:
                        out.append(event)
            if out or (not got and time.monotonic() >= deadline):
                return out
            if not got:
                time.sleep(0.005)

    @staticmethod
    def _event(worker: "_Worker", item) -> Optional[Event]:
        if isinstance(item, logging.LogRecord):
            logging.getLogger(item.name).handle(item)
            return None
        kind, _worker_id, _index, value = item
        if worker.task is None:
            return None  # from a cell already written off
        event = Event(kind, worker.task, value)
        if kind in ("done", "error"):
            worker.task = None
        return event

    def stop(self, now: bool) -> None:
        """End every worker: after its cell (``now`` False) or at once (SIGTERM: the arm is stopped
        and the emulator shut down on the way out); a worker that does not end in time is killed."""
        for w in self.workers:
            if not w.process.is_alive():
                continue
            if now:
                w.process.terminate()
            else:
                w.inbox.put(None)
        deadline = time.monotonic() + STOP_GRACE_S
        for w in self.workers:
            while w.process.is_alive() and time.monotonic() < deadline:
                self._discard(0.05)
                w.process.join(0.05)
            if w.process.is_alive():
                log.warning("worker %d did not stop in %.0f s: killed", w.id, STOP_GRACE_S)
                w.process.kill()
                w.process.join(1.0)
        for w in self.workers:
            w.outbox.close()

    def _discard(self, timeout: float) -> None:
        time.sleep(timeout)
        for w in self.workers:
            for item in _pending(w.outbox):
                if isinstance(item, logging.LogRecord):
                    logging.getLogger(item.name).handle(item)


class PlanOrder:
    """Runs of completed cells handed on (to a store) in the plan's order; a lost cell's partial
    runs are dropped; ``flush`` hands on every completed cell (after an interruption)."""

    def __init__(self, tasks: list[CellTask], keep: Callable[[CellTask, TrialResult], object]) -> None:
        self._keep = keep
        self._tasks = {t.index: t for t in tasks}
        self._order = [t.index for t in tasks]
        self._runs: dict[int, list[TrialResult]] = {t.index: [] for t in tasks}
        self._done: set[int] = set()
        self._next = 0  # position in _order of the first cell not handed on

    def run(self, task: CellTask, result: TrialResult) -> int:
        """Returns how many runs of this cell have come (this attempt)."""
        self._runs[task.index].append(result)
        return len(self._runs[task.index])

    def lost(self, task: CellTask) -> None:
        self._runs[task.index] = []

    def done(self, task: CellTask) -> None:
        self._done.add(task.index)
        while self._next < len(self._order) and self._order[self._next] in self._done:
            self._hand_on(self._order[self._next])
            self._next += 1

    def flush(self) -> None:
        for index in self._order[self._next:]:
            if index in self._done:
                self._hand_on(index)
        self._next = len(self._order)

    def _hand_on(self, index: int) -> None:
        for result in self._runs.pop(index, []):
            self._keep(self._tasks[index], result)


def run_cells(tasks: list[CellTask], jobs: int, order: PlanOrder,
              progress: Optional[Callable[[str], None]] = None) -> None:
    """Every cell on ``jobs`` workers. The first cell error stops the set and is raised; a lost
    worker's cell runs again (at most MAX_RERUNS times); KeyboardInterrupt stops every worker."""
    with deferred_interrupt() as check:
        _run_cells(tasks, jobs, order, progress, check)


def longest_first(tasks: list[CellTask]) -> list[CellTask]:
    """The order cells are handed out in: the most trials first (longest-processing-time first),
    then the plan's order. Cells with cues run a third, unrecorded trial, and the built-in set
    lists them last: left there, one of them ran alone at the end while the other workers idled.
    The output keeps the plan's order (``PlanOrder``); a cell's numbers do not depend on when it ran."""
    return sorted(tasks, key=lambda t: (-t.plan.cell_trials(t.setup_spec), t.index))


def _run_cells(tasks: list[CellTask], jobs: int, order: PlanOrder, progress, check: Callable[[], None]) -> None:
    pending, reruns, reported = deque(longest_first(tasks)), Counter(), Counter()
    pool = CellPool(max(1, min(jobs, len(tasks))))
    finished = False
    try:
        remaining = len(tasks)
        while remaining:
            check()
            for worker in pool.idle():
                if pending:
                    pool.assign(worker, pending.popleft())
            for ev in pool.events(POLL_S):
                if ev.kind == "run":
                    n = order.run(ev.task, ev.value)
                    if progress and n > reported[ev.task.index]:  # a re-run cell is not counted twice
                        reported[ev.task.index] = n
                        progress(f"{ev.task.label} {ev.value.controller}")
                elif ev.kind == "done":
                    order.done(ev.task)
                    remaining -= 1
                elif ev.kind == "error":
                    raise ev.value
                else:
                    _requeue(ev, order, reruns, pending)
        finished = True
    finally:
        pool.stop(now=not finished)


def _requeue(ev: Event, order: PlanOrder, reruns: Counter, pending: deque) -> None:
    reruns[ev.task.index] += 1
    if reruns[ev.task.index] > MAX_RERUNS:
        raise RuntimeError(f"cell {ev.task.label}: its worker died {reruns[ev.task.index]} times "
                           f"(last exit code {ev.value}); giving up")
    log.warning("worker running %s died (exit code %s): its runs are dropped and the cell runs again",
                ev.task.label, ev.value)
    order.lost(ev.task)
    pending.appendleft(ev.task)


def run_parallel(plan: ExperimentPlan, out_dir: Path, jobs: int, progress: Optional[Callable[[str], None]] = None,
                 neucf_params: Optional[NeuCFParams] = None, plots: str = "examples") -> list[dict]:
    """``runner.run_experiments`` on embedded emulators in ``jobs`` worker processes: each finished
    cell's runs are kept at once (in the plan's order) in ``out_dir``; the tables and plots are
    written at the end, or from what was kept when interrupted."""
    store = ResultsStore(out_dir)
    tasks = cell_tasks(plan, neucf_params)
    order = PlanOrder(tasks, lambda _task, result: store.add(result))
    try:
        run_cells(tasks, jobs, order, progress)
    finally:
        order.flush()
        if store.records:
            store.finish(plots)
    return store.records
