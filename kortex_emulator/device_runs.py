"""Actions that do not move the arm (gripper commands, delays) as runs with their own ids.

A run behaves like an arm motion for the rest of the emulator: it gets a motion id from a range
of its own, its start, end and abort go through the core's motion-event queue (so they reach the
action topic and the motion watchers, e.g. a playing sequence), and it can be aborted. Each run has
a ``poll`` function, evaluated after every batch of physics steps: it returns None while the run
goes on, "end" when it is done, or a Kortex sub-error name to abort it.
"""
from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass
from typing import Callable, Optional

from .robot import MotionEvent

#: Run ids start here, far above the arm's motion ids (which count from 1).
FIRST_RUN_ID = 1 << 30


@dataclass
class DeviceRun:
    run_id: int
    device: str  # "gripper" | "delay"
    poll: Callable[[], Optional[str]]
    on_abort: Callable[[], None]


class DeviceRuns:
    def __init__(self, emit: Callable[[MotionEvent], None]) -> None:
        self._emit = emit
        self._ids = itertools.count(FIRST_RUN_ID)
        self._runs: dict[int, DeviceRun] = {}
        self._lock = threading.Lock()

    def start(self, device: str, poll: Callable[[], Optional[str]],
              on_abort: Callable[[], None] = lambda: None) -> int:
        """A new run on ``device``; a run already going on the same device is aborted (replaced)."""
        run_id = next(self._ids)
        with self._lock:
            replaced = [r for r in self._runs.values() if r.device == device]
            for r in replaced:
                del self._runs[r.run_id]
            self._runs[run_id] = DeviceRun(run_id, device, poll, on_abort)
        for r in replaced:
            self._emit(MotionEvent("abort", r.run_id, "SUB_ERROR_NONE", f"replaced by run {run_id}"))
        self._emit(MotionEvent("start", run_id))
        return run_id

    def abort(self, device: Optional[str] = None, sub_code: str = "CONTROL_MANUAL_STOP",
              run_id: Optional[int] = None) -> int:
        """Abort the runs on ``device`` (all devices when None), or just ``run_id``; returns how many."""
        with self._lock:
            gone = [r for r in self._runs.values()
                    if (device is None or r.device == device) and (run_id is None or r.run_id == run_id)]
            for r in gone:
                del self._runs[r.run_id]
        for r in gone:
            r.on_abort()
            self._emit(MotionEvent("abort", r.run_id, sub_code, f"{r.device} run aborted"))
        return len(gone)

    def poll(self) -> None:
        """Finish the runs whose poll says so (called after every batch of physics steps)."""
        with self._lock:
            runs = list(self._runs.values())
        for r in runs:
            outcome = r.poll()
            if outcome is None:
                continue
            with self._lock:
                if self._runs.pop(r.run_id, None) is None:
                    continue
            if outcome == "end":
                self._emit(MotionEvent("end", r.run_id))
            else:
                self._emit(MotionEvent("abort", r.run_id, outcome, f"{r.device} run aborted"))

    def active(self, device: str) -> Optional[int]:
        with self._lock:
            return next((r.run_id for r in self._runs.values() if r.device == device), None)
