"""Emulator time: the physics runs in real time (a thread) or in lockstep (only on ``advance``).

Both modes step the same ``ArmSim`` at the same fixed physics step, so a client sees the same
trajectories; lockstep only decides *when* the steps happen. Observers registered with
``on_advance`` (scene camera, arm-state notifications) run after each batch of steps.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Callable

log = logging.getLogger(__name__)

MAX_CATCH_UP_S = 0.1  # a real-time loop that fell further behind drops the lag instead of racing
MAX_BATCH_STEPS = 10  # real time: steps per hold of the robot lock when catching up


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

    @property
    def time(self) -> float:
        return self.arm.time

    def on_advance(self, fn: Callable[[], None]) -> None:
        self._observers.append(fn)

    def start(self) -> None:
        if not self.lockstep:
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
            t0 = time.perf_counter()
            self.arm.step(n)
            self.steps += n
            self.latest = self.arm.snapshot()
            held = time.perf_counter() - t0
        if self.on_batch is not None:
            self.on_batch(held, n)
        for fn in self._observers:
            try:
                fn()
            except Exception:
                log.exception("clock observer failed")
        with self.advanced:
            self.advanced.notify_all()

    def _run(self) -> None:
        t0 = time.monotonic()
        done = 0
        while not self._stop.is_set():
            due = int((time.monotonic() - t0) / self.dt) - done
            if due * self.dt > MAX_CATCH_UP_S:
                self.lag_drops += 1
                log.warning("physics fell %.0f ms behind real time; dropping the lag", due * self.dt * 1e3)
                t0 += (due - 1) * self.dt
                due = 1
            while due > 0:  # a catch-up runs in short batches: the lock is free in between
                k = min(due, MAX_BATCH_STEPS)
                self._step(k)
                done += k
                due -= k
            wait = t0 + (done + 1) * self.dt - time.monotonic()  # until the next step is due
            if wait > 0:
                time.sleep(wait)
