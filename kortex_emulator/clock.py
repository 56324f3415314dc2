"""Emulator time: the physics runs in real time (a thread) or in lockstep (only on ``advance``).

Both modes step the same ``ArmSim`` at the same fixed physics step, so a client sees the same
trajectories; lockstep only decides *when* the steps happen. Observers registered with
``on_advance`` (scene camera, arm-state notifications) run after each batch of steps. In real
time the steps due are run by the clock thread, or by a reader of cyclic feedback just before it
reads (``catch_up``), which spares the clock thread a timer wake-up per step.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Callable

log = logging.getLogger(__name__)

MAX_CATCH_UP_S = 0.1  # a real-time loop that fell further behind drops the lag instead of racing
MAX_BATCH_STEPS = 10  # real time: steps per hold of the robot lock when catching up
READER_WAKE_S = 0.005  # real time: the clock thread's period while readers keep the physics current


class PhysicsClock:
    def __init__(self, arm, lock: threading.RLock, lockstep: bool, dt: float = 0.001) -> None:
        self.arm = arm
        self.lock = lock
        self.lockstep = lockstep
        self.dt = dt
        self.steps = 0
        self._observers: list[Callable[[], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.advanced = threading.Condition()
        self.lag_drops = 0
        #: seconds of each batch of steps with the lock held, and its step count (the stall log's seam)
        self.on_batch: Callable[[float, int], None] | None = None
        #: the arm's state after the last batch of steps (``ArmSnapshot``), for readers that must not wait
        self.latest = arm.snapshot()
        self._t0 = 0.0  # real time: monotonic time of step 0, and the steps run since
        self._done = 0
        self._reader_t = -1e9  # when a reader last caught the physics up

    @property
    def time(self) -> float:
        return self.arm.time

    def on_advance(self, fn: Callable[[], None]) -> None:
        self._observers.append(fn)

    def start(self) -> None:
        if not self.lockstep:
            self._t0, self._done = time.monotonic(), 0  # real time: steps are due from now
            self._thread = threading.Thread(target=self._run, name="emulator-physics", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def advance(self, seconds: float) -> int:
        """Lockstep: run ``seconds`` of emulator time now. Returns the number of physics steps."""
        if not self.lockstep:
            raise RuntimeError("advance() is only available in lockstep mode (start the emulator with --lockstep)")
        if not 0 <= seconds <= 3600:
            raise ValueError(f"advance of {seconds} s is out of range [0, 3600]")
        n = int(round(seconds / self.dt))
        chunk = 20  # observers (camera, notifications) see at least 50 Hz of emulator time
        done = 0
        while done < n:
            k = min(chunk, n - done)
            self._step(k)
            done += k
        return n

    def _step(self, n: int) -> None:
        with self.lock:
            held = self._step_locked(n)
        self._after_batch(held, n)

    def _step_locked(self, n: int) -> float:
        t0 = time.perf_counter()
        self.arm.step(n)
        self.steps += n
        self.latest = self.arm.snapshot()
        return time.perf_counter() - t0

    def _after_batch(self, held: float, n: int) -> None:
        if self.on_batch is not None:
            self.on_batch(held, n)
        for fn in self._observers:
            try:
                fn()
            except Exception:
                log.exception("clock observer failed")
        with self.advanced:
            self.advanced.notify_all()

    # ------------------------------------------------------------- real time
    def catch_up(self, reader: bool = False) -> bool:
        """Real time: run the physics steps due by now, in batches of at most MAX_BATCH_STEPS
        with the lock free in between. A ``reader`` (cyclic feedback) calls it before reading the
        state: it never waits for the lock (False: taken, read the last published state) and runs
        at most one batch; while readers keep the physics current, the clock thread wakes only
        every READER_WAKE_S instead of every step. Lockstep, or before ``start``: nothing to do."""
        if self._thread is None or self._stop.is_set():
            return True
        while True:
            if not self.lock.acquire(blocking=not reader):
                return False
            try:
                due = self._steps_due()
                k = min(due, MAX_BATCH_STEPS)
                held = self._step_locked(k) if k > 0 else 0.0
                self._done += max(k, 0)
            finally:
                self.lock.release()
            if k > 0:
                self._after_batch(held, k)
            if reader:
                self._reader_t = time.monotonic()
                return True
            if due <= k:
                return True

    def _steps_due(self) -> int:
        """Steps due by now (the lock held); a lag over MAX_CATCH_UP_S is dropped, not raced."""
        due = int((time.monotonic() - self._t0) / self.dt) - self._done
        if due * self.dt > MAX_CATCH_UP_S:
            self.lag_drops += 1
            log.warning("physics fell %.0f ms behind real time; dropping the lag", due * self.dt * 1e3)
            self._t0 += (due - 1) * self.dt
            due = 1
        return due

    def _run(self) -> None:
        while not self._stop.is_set():
            self.catch_up()
            now = time.monotonic()
            if now - self._reader_t < READER_WAKE_S:
                wait = READER_WAKE_S
            else:
                wait = self._t0 + (self._done + 1) * self.dt - now  # until the next step is due
            if wait > 0:
                time.sleep(wait)
