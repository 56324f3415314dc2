"""A sweep's cells on Ray: one actor per worker slot, each running its cells on its own embedded
emulator (a fresh one per cell, on the actor's machine's loopback ports).

Ray starts locally by default (a Ray of its own, even where RAY_ADDRESS or a cluster started on
this machine would make Ray's own default join that), or joins an existing cluster (``address``:
"auto", or HEAD:6379). Every node needs neucf-hw installed (``pip install "neucf-hw[sweep]"``),
the same version.

Workers are made without waiting for all to run: on a cluster short of free CPUs those that start
take cells, and the rest join when they can. Failures are never dropped: a cell whose code raised
is reported and tried once more, then kept in the results as failed; a worker that vanished
(killed, its node lost) is reported, replaced, and its cell run again from the start (its partial
runs, if any, never reached the driver).
"""
from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
import warnings
from collections import Counter, deque
from typing import Callable, Iterator, Optional

from .parallel import SINGLE_THREAD_ENV, CellTask, PlanOrder, deferred_interrupt, run_task
from .records import TrialResult

log = logging.getLogger(__name__)

TASK_ATTEMPTS = 2  # a cell that raised is tried this many times
LOST_ATTEMPTS = 3  # a cell whose worker vanished is run at most this many times
START_TIMEOUT_S = 300.0  # how long a sweep waits with no worker running before it gives up
SHORT_WARN_S = 15.0  # after this long, workers still waiting for a CPU are reported (once)
HEAD_CHECK_S = 5.0  # how long the cluster's head may take to accept a connection after a worker was lost


class EmulatorWorker:
    """The actor: runs cells (``run``) and says where it runs (``identity``)."""

    def __init__(self) -> None:
        logging.basicConfig(level=logging.WARNING)

    def identity(self) -> tuple[int, str]:
        return os.getpid(), socket.gethostname()

    def run(self, task: CellTask) -> list[TrialResult]:
        runs: list[TrialResult] = []
        run_task(task, runs.append)
        return runs


REACH_TIMEOUT_S = 5.0  # how long an explicit cluster address may take to accept a connection


def check_address(address: str) -> Optional[tuple[str, int]]:
    """(host, port) of a cluster address (HEAD:PORT or ray://HEAD:PORT), None for "auto"; a
    malformed one is refused (ValueError) before anything starts."""
    if address == "auto":
        return None
    scheme, sep, hostport = address.rpartition("://")
    host, colon, port = hostport.rpartition(":")
    if (sep and scheme != "ray") or not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"Ray address {address!r}: expected 'auto', HEAD:6379 or ray://HEAD:10001")
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout_s: float = REACH_TIMEOUT_S) -> None:
    """Fail at once, with a hint, where nothing answers at a cluster address (HEAD:PORT or
    ray://HEAD:PORT): Ray itself retries for minutes, printing its own log lines meanwhile."""
    where = check_address(address)
    if where is None:
        return  # Ray reads the address of this machine's cluster and says at once when there is none
    try:
        socket.create_connection(where, timeout=timeout_s).close()
    except OSError as exc:
        raise ConnectionError(f"nothing answers at the Ray address {address} ({exc.strerror or exc}): "
                              f"start the cluster's head there (ray start --head) or check the address "
                              f"and that its port is open from here") from None


def _init_ray(address: Optional[str], workers: Optional[int]) -> None:
    import ray

    if address:
        check_reachable(address)
    local = {} if address else {"num_cpus": workers or os.cpu_count() or 1}
    with warnings.catch_warnings(record=True) as caught:  # Ray's own warnings go to the log, not stderr
        warnings.simplefilter("always")
        try:
            ray.init(address=address or "local", include_dashboard=False, log_to_driver=False, configure_logging=False,
                     **local)
        except ConnectionError as exc:
            where = f"the Ray cluster at {address}" if address else "a local Ray"
            raise ConnectionError(f"could not join {where}: {exc}") from None
        finally:
            for w in caught:
                log.info("ray: %s", w.message)


@contextlib.contextmanager
def ray_session(address: Optional[str], workers: Optional[int]) -> Iterator[int]:
    """Ray for the sweep (a session already open in this process is used as it is); yields the
    number of worker slots: ``workers``, or the cluster's CPUs."""
    import ray

    started = not ray.is_initialized()
    if started:
        _init_ray(address, workers)
    try:
        yield workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    finally:
        if started:
            ray.shutdown()


class _Actors:
    """The actors. They are made without waiting for them to run: a cluster short of free CPUs
    starts some later (an autoscaler adds nodes for them), and each takes cells once it is up."""

    def __init__(self) -> None:
        import ray

        self._ray = ray
        self._cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(EmulatorWorker)
        self.all: list = []
        self.starting: dict = {}  # identity ref -> an actor not yet seen running

    def spawn(self, n: int) -> None:
        for _ in range(n):
            actor = self._cls.options(runtime_env={"env_vars": dict(SINGLE_THREAD_ENV)}).remote()
            self.all.append(actor)
            self.starting[actor.identity.remote()] = actor

    def started(self, ref) -> tuple[object, tuple[int, str]]:
        """The actor whose identity ``ref`` is ready, with where it runs (pid, host)."""
        actor = self.starting.pop(ref)
        try:
            return actor, self._ray.get(ref)
        except self._ray.exceptions.RayError as exc:
            _check_head(self._ray)
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise RuntimeError(start_failure(reason)) from None

    def kill_all(self) -> None:
        for actor in self.all:
            with contextlib.suppress(Exception):
                self._ray.kill(actor)
        self.all.clear()
        self.starting.clear()


def start_failure(reason: str) -> str:
    """What to say when a worker could not start, with a hint where neucf-hw is missing there."""
    hint = ""
    if "No module named" in reason:
        hint = ' (every node needs neucf-hw installed: pip install "neucf-hw[sweep]", the same version as here)'
    return f"a Ray worker could not start: {reason}{hint}"


class _Starved:
    """Watches for workers that wait for a CPU: says so once while others run, and gives up
    when none has run for START_TIMEOUT_S."""

    def __init__(self, cpus: Callable[[], float]) -> None:
        self._cpus, self._told = cpus, False
        self._start = self._last_running = time.monotonic()

    def check(self, running: int, waiting: int) -> None:
        now = time.monotonic()
        if running:
            self._last_running = now
            if waiting and not self._told and now - self._start >= SHORT_WARN_S:
                self._told = True
                log.warning("%d worker(s) still wait for a free CPU on the Ray cluster (%g CPUs in all); the "
                            "sweep goes on with the %d running", waiting, self._cpus(), running)
        elif waiting and now - self._last_running > START_TIMEOUT_S:
            raise RuntimeError(f"no Ray worker could start within {START_TIMEOUT_S:.0f} s: the cluster has no free "
                               f"CPU ({self._cpus():g} CPUs in all); free some or add nodes")


def run_on_ray(tasks: list[CellTask], workers: int, order: PlanOrder, store,
               progress: Optional[Callable[[str], None]] = None,
               on_dispatch: Optional[Callable[[CellTask, tuple[int, str]], None]] = None) -> None:
    """Every cell on ``workers`` actors; runs go to ``order`` (plan order), failures and lost
    workers to ``store`` (``fail``, ``lose``). ``on_dispatch(task, (pid, host))`` as a cell starts."""
    with deferred_interrupt() as check:
        _run_on_ray(tasks, workers, order, store, progress, on_dispatch, check)


def _run_on_ray(tasks, workers: int, order: PlanOrder, store, progress, on_dispatch, check) -> None:
    import ray

    actors, pending = _Actors(), deque(tasks)
    starved = _Starved(lambda: ray.cluster_resources().get("CPU", 0))
    attempts: Counter = Counter()
    inflight: dict = {}
    idle: list = []
    try:
        actors.spawn(min(workers, len(tasks)))
        while pending or inflight:
            check()
            while idle and pending:
                actor, where = idle.pop()
                task = pending.popleft()
                inflight[actor.run.remote(task)] = (actor, where, task)
                if on_dispatch:
                    on_dispatch(task, where)
            ready, _ = ray.wait([*inflight, *actors.starting], num_returns=1, timeout=1.0)
            check()  # before taking a worker that the same Ctrl-C stopped for lost
            for ref in ready:
                if ref in actors.starting:
                    idle.append(actors.started(ref))
                    continue
                actor, where, task = inflight.pop(ref)
                outcome = _collect(ray, ref, task, where, order, store, attempts, progress)
                if outcome.startswith("lost"):  # that actor is gone: a new one takes its place
                    _check_head(ray)
                    with contextlib.suppress(Exception):
                        ray.kill(actor)
                    actors.spawn(1)
                else:
                    idle.append((actor, where))
                if outcome in ("lost", "retry"):
                    pending.appendleft(task)
            starved.check(len(inflight) + len(idle), len(actors.starting))
    finally:
        actors.kill_all()


class ClusterLost(ConnectionError):
    """The cluster's head went away during the sweep."""


def _check_head(ray) -> None:
    """After a lost worker: is the cluster's head still there? Without it no cell can run again,
    and Ray would end this process itself a minute later, before the results are written."""
    try:
        host, _, port = ray.get_runtime_context().gcs_address.rpartition(":")
        where = (host, int(port))
    except Exception:  # Ray's client mode, say: it cannot tell, and Ray says what it finds
        return
    try:
        socket.create_connection(where, timeout=HEAD_CHECK_S).close()
    except OSError as exc:
        raise ClusterLost(f"the Ray cluster's head at {where[0]}:{where[1]} is gone ({exc.strerror or exc}): "
                          "no cell can run again; the completed runs are kept") from None


def _collect(ray, ref, task: CellTask, where: tuple[int, str], order: PlanOrder, store, attempts: Counter,
             progress) -> str:
    """One finished cell: "ok"; "retry" (it raised) or "failed" (it raised too often); "lost" (its
    worker vanished: run it again) or "lost-failed" (that happened too often)."""
    worker = f"pid {where[0]} on {where[1]}"
    try:
        runs = ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        attempts[task.index] += 1
        error = str(exc.cause) if getattr(exc, "cause", None) is not None else str(exc).splitlines()[0]
        log.warning("cell %s failed on worker %s: %s", task.label, worker, error)
        return _give_up(task, f"failed {attempts[task.index]} times: {error}", order, store) \
            if attempts[task.index] >= TASK_ATTEMPTS else "retry"
    except ray.exceptions.RayError as exc:
        attempts[task.index] += 1
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        log.warning("worker %s was lost while running %s (%s): its cell runs again", worker, task.label, reason)
        store.lose(task, worker, reason)
        if attempts[task.index] >= LOST_ATTEMPTS:
            _give_up(task, f"its worker was lost {attempts[task.index]} times", order, store)
            return "lost-failed"
        return "lost"
    for result in runs:
        order.run(task, result)
        if progress:
            progress(f"{task.label} {result.controller}")
    order.done(task)
    return "ok"


def _give_up(task: CellTask, why: str, order: PlanOrder, store) -> str:
    log.error("cell %s %s: kept as failed", task.label, why)
    store.fail(task, why)
    order.lost(task)
    order.done(task)
    return "failed"


def run_sweep(spec, out_dir, grid_file: str, address: Optional[str] = None, workers: Optional[int] = None,
              progress: Optional[Callable[[str], None]] = None,
              on_dispatch: Optional[Callable[[CellTask, tuple[int, str]], None]] = None):
    """The whole sweep into ``out_dir`` (sweep.SweepStore); also after Ctrl-C, from what was kept."""
    from .sweep import SweepStore, sweep_tasks

    tasks = sweep_tasks(spec)
    with ray_session(address, workers) as slots:  # a cluster that cannot be joined leaves no results file
        store = SweepStore(out_dir, spec, grid_file)
        order = PlanOrder(tasks, lambda task, result: store.add(result, task))
        try:
            run_on_ray(tasks, slots, order, store, progress, on_dispatch)
        except BaseException:
            order.flush()
            if store.records or store.failures or store.lost:
                store.finish()  # what ran is kept; a sweep that kept nothing leaves no empty results
            raise
        order.flush()
        store.finish()
    return store
