"""The soak benchmark's load, standard library only, so our client and the official one (which
runs under its own Python with protobuf 3.20) drive the emulator with the same loops and count
the same way.

- ``run_cyclic``: one request per slot of a fixed-rate schedule (1 kHz by default), each with its
  own timeout; a slot's deadline is ``late_s`` after its due time. A slot is *answered* when its
  reply came back, *late* when that was after its deadline, a *timeout* when it was sent and not
  answered within the timeout, *skipped* when its deadline had passed before the loop could send it
  (after a slow reply or a stall; slots still within their deadline are sent at once, one after
  the other). Late and skipped slots are the deadline misses.
- ``CirclePattern`` + ``run_twist``: a 40 Hz planar velocity stream that keeps the tool on a slow
  circle around the table centre, steered by the latest measured position.
"""
from __future__ import annotations

import gc
import math
import resource
import threading
from array import array
import time
from dataclasses import dataclass, field
from typing import Callable, Optional


class GcPauses:
    """This process's garbage-collection pauses while installed (``gc.callbacks``), so a client's
    own collections are not mistaken for the emulator's stalls; ``freeze`` first moves every object
    alive now out of the collector's reach (``gc.freeze``), as a cyclic application would after
    start-up."""

    def __init__(self, freeze: bool) -> None:
        self.count, self.total_s, self.worst_s = 0, 0.0, 0.0
        self._t0 = 0.0
        if freeze:
            gc.collect()
            gc.freeze()
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        dt = time.perf_counter() - self._t0
        self.count += 1
        self.total_s += dt
        self.worst_s = max(self.worst_s, dt)

    def finish(self) -> dict[str, float]:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        return {"collections": self.count, "total_ms": self.total_s * 1e3, "worst_ms": self.worst_s * 1e3}


def percentile(sorted_values: list[float], q: float) -> float:
    """The ``q`` quantile (0..1) of an already sorted list (nearest rank); nan when empty."""
    if not sorted_values:
        return math.nan
    return sorted_values[min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))]


@dataclass
class CyclicStats:
    """What a cyclic run saw. Times in seconds."""

    slots: int = 0
    answered: int = 0
    timeouts: int = 0
    skipped: int = 0
    skipped_woke_late: int = 0  # of those: the previous reply was in time, this client's loop woke late
    late: int = 0
    errors: int = 0
    rtts: array = field(default_factory=lambda: array("d"))  # round trips of answered slots
    worst_gap: float = 0.0  # longest time without an answer, between consecutive answers
    wall: float = 0.0
    cpu: float = 0.0  # CPU seconds of the whole client process (all its threads) during the run

    def summary(self) -> dict[str, float]:
        rtts = sorted(self.rtts)
        n = max(self.slots, 1)
        return {
            "slots": self.slots, "answered": self.answered, "answered_pct": 100.0 * self.answered / n,
            "timeouts": self.timeouts, "skipped": self.skipped, "skipped_woke_late": self.skipped_woke_late,
            "late": self.late, "errors": self.errors,
            "late_or_skipped": self.late + self.skipped,
            "late_or_skipped_pct": 100.0 * (self.late + self.skipped) / n,
            "rtt_p50_ms": percentile(rtts, 0.5) * 1e3, "rtt_p99_ms": percentile(rtts, 0.99) * 1e3,
            "rtt_p999_ms": percentile(rtts, 0.999) * 1e3, "rtt_worst_ms": (rtts[-1] if rtts else math.nan) * 1e3,
            "worst_gap_ms": self.worst_gap * 1e3, "achieved_hz": self.answered / self.wall if self.wall else 0.0,
            "client_cpu_pct": 100.0 * self.cpu / self.wall if self.wall else 0.0,
        }


def _wait_until(due: float) -> None:
    delay = due - time.perf_counter()
    if delay > 0:
        time.sleep(delay)


def run_cyclic(call: Callable[[float], object], is_timeout: Callable[[BaseException], bool], rate_hz: float,
               duration_s: float, timeout_s: float, late_s: float,
               stop: Optional[threading.Event] = None) -> CyclicStats:
    """``call(timeout_s)`` once per slot for ``duration_s``; an exception for which ``is_timeout``
    holds counts as a timeout, any other as an error (the run goes on)."""
    period = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    stats = CyclicStats()
    cpu0 = _process_cpu()
    start = time.perf_counter()
    last_answer = last_end = start
    k = 0
    while k < n and not (stop is not None and stop.is_set()):
        due = start + k * period
        _wait_until(due)
        over = time.perf_counter() - due - late_s
        if over > 0:  # this slot's deadline (and maybe later ones') went by unsent
            missed = min(int(over / period) + 1, n - k)
            stats.skipped += missed
            if last_end - due <= late_s:  # not held up by a reply: the loop itself was not scheduled
                stats.skipped_woke_late += missed
            k += missed
            continue
        t0 = time.perf_counter()
        try:
            call(timeout_s)
        except BaseException as exc:  # noqa: BLE001 - counted, the cyclic loop goes on
            last_end = time.perf_counter()
            if is_timeout(exc):
                stats.timeouts += 1
            elif isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            else:
                stats.errors += 1
            k += 1
            continue
        t1 = last_end = time.perf_counter()
        stats.answered += 1
        stats.rtts.append(t1 - t0)
        stats.worst_gap = max(stats.worst_gap, t1 - last_answer)
        last_answer = t1
        if t1 - due > late_s:
            stats.late += 1
        k += 1
    stats.slots = k
    stats.wall = time.perf_counter() - start
    stats.cpu = _process_cpu() - cpu0
    return stats


def _process_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


@dataclass
class CirclePattern:
    """Velocity (cm/s, table frame) that keeps the tool on a circle: the tangential speed plus a
    proportional pull toward the circle, so errors never accumulate."""

    centre_cm: tuple[float, float] = (26.0, 23.5)
    radius_cm: float = 5.0
    speed_cm_s: float = 3.0
    gain: float = 2.0  # 1/s, radial correction

    def start_cm(self) -> tuple[float, float]:
        return self.centre_cm[0] + self.radius_cm, self.centre_cm[1]

    def velocity(self, pos_cm: tuple[float, float]) -> tuple[float, float]:
        dx, dy = pos_cm[0] - self.centre_cm[0], pos_cm[1] - self.centre_cm[1]
        r = math.hypot(dx, dy)
        if not math.isfinite(r) or r < 1e-6:
            return self.speed_cm_s, 0.0
        ux, uy = dx / r, dy / r
        pull = self.gain * (self.radius_cm - r)
        return -uy * self.speed_cm_s + ux * pull, ux * self.speed_cm_s + uy * pull


@dataclass
class TwistStats:
    sent: int = 0
    errors: int = 0
    worst_call: float = 0.0
    max_radius_error_cm: float = 0.0
    last_error: str = ""


def run_twist(send: Callable[[float, float], object], position: Callable[[], tuple[float, float]],
              pattern: CirclePattern, rate_hz: float, stop: threading.Event) -> TwistStats:
    """Send ``pattern``'s velocity for the latest ``position()`` at ``rate_hz`` until ``stop``."""
    stats = TwistStats()
    period = 1.0 / rate_hz
    next_t = time.perf_counter()
    while not stop.is_set():
        pos = position()
        r = math.hypot(pos[0] - pattern.centre_cm[0], pos[1] - pattern.centre_cm[1])
        if math.isfinite(r):
            stats.max_radius_error_cm = max(stats.max_radius_error_cm, abs(r - pattern.radius_cm))
        t0 = time.perf_counter()
        try:
            send(*pattern.velocity(pos))
            stats.sent += 1
        except Exception as exc:  # noqa: BLE001 - counted and reported
            stats.errors += 1
            stats.last_error = str(exc)[:200]
        stats.worst_call = max(stats.worst_call, time.perf_counter() - t0)
        next_t += period
        delay = next_t - time.perf_counter()
        if delay > 0:
            stop.wait(delay)
        else:
            next_t = time.perf_counter()
    return stats
