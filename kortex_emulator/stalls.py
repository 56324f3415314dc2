"""The emulator's stall log: what holds up its cyclic (UDP) path, timed where it happens.

Kinds timed (when a ``StallLog`` is attached, ``kortex-emulator --stall-ms N``):
- ``udp queue``: a datagram's kernel arrival to the UDP thread's receive (the thread was busy,
  waiting for the GIL, or not scheduled);
- ``udp serve``: receive to reply sent (decode, handler, encode, send);
- ``physics``: one batch of physics steps with the robot lock held (the real-time clock thread);
- ``gc``: one garbage collection (every thread waits for it).

Each event above the threshold is logged as a warning (logger ``kortex_emulator.stalls``, at most
``MAX_LINES`` lines); ``summary()`` gives count, events over the threshold and worst per kind.
"""
from __future__ import annotations

import gc
import logging
import threading
import time
from dataclasses import dataclass

log = logging.getLogger(__name__)

MAX_LINES = 2000  # warnings logged before the log only counts


@dataclass
class KindStats:
    count: int = 0
    over: int = 0
    over_s: float = 0.0  # summed length of the events over the threshold
    total_s: float = 0.0
    worst_s: float = 0.0


class StallLog:
    def __init__(self, threshold_s: float) -> None:
        if not threshold_s > 0:
            raise ValueError(f"stall threshold {threshold_s} s must be positive")
        self.threshold_s = threshold_s
        self.kinds: dict[str, KindStats] = {}
        self._lines = 0
        self._lock = threading.Lock()
        self._gc_t0 = 0.0

    def record(self, kind: str, seconds: float, detail: str = "") -> None:
        with self._lock:
            stats = self.kinds.get(kind)
            if stats is None:
                stats = self.kinds[kind] = KindStats()
            stats.count += 1
            stats.total_s += seconds
            stats.worst_s = max(stats.worst_s, seconds)
            if seconds <= self.threshold_s:
                return
            stats.over += 1
            stats.over_s += seconds
            self._lines += 1
            emit = self._lines <= MAX_LINES
        if emit:
            log.warning("stall: %s %.1f ms%s", kind, seconds * 1e3, f" ({detail})" if detail else "")

    # ------------------------------------------------------------------- GC pauses
    def install_gc_timing(self) -> None:
        gc.callbacks.append(self._on_gc)

    def remove_gc_timing(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            self.record("gc", time.perf_counter() - self._gc_t0,
                        f"generation {info.get('generation')}, {info.get('collected', 0)} collected")

    def log_summary(self) -> None:
        log.info("stall summary: %s", self.summary())

    def summary(self) -> str:
        with self._lock:
            parts = [f"{kind}: {s.count} timed, {s.over} over {self.threshold_s * 1e3:g} ms (together "
                     f"{s.over_s * 1e3:.0f} ms), worst {s.worst_s * 1e3:.1f} ms, mean "
                     f"{s.total_s / max(s.count, 1) * 1e3:.3f} ms"
                     for kind, s in sorted(self.kinds.items())]
        return "; ".join(parts) or "nothing timed"
