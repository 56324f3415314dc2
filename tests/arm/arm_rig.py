"""Test rigs for the ArmDriver contract suite: one clock interface over the lockstep emulator and a real arm.

``advance(dt)`` moves time on: in lockstep it runs ``dt`` seconds of emulator physics at once; on a
real arm it sleeps until the next tick of a wall-clock schedule. ``now()`` is the matching clock
(emulator time, or time.monotonic()). Motions are started with ``wait=False`` and driven with
``run_motion`` so the same test body works on both.
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Optional

from neucf_hw.arm import ArmDriver, ArmTimeoutError, FeedbackSample, MotionResult, open_arm

HOME_DEG = (0.0, 343.96, 75.0, 0.0, 300.01, 0.0)


def angle_diff_deg(a: float, b: float) -> float:
    """Smallest absolute difference between two angles in degrees."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


class Rig:
    is_emulator = False
    url: str

    def open(self, **options: str) -> ArmDriver:
        url = self.url
        if options:
            url += ("&" if "?" in url else "?") + "&".join(f"{k}={v}" for k, v in options.items())
        return open_arm(url)

    def now(self) -> float:
        raise NotImplementedError

    def advance(self, dt: float) -> None:
        raise NotImplementedError

    def run_motion(self, arm: ArmDriver, max_s: float, dt: float = 0.02,
                   on_step: Optional[Callable[[FeedbackSample], None]] = None) -> MotionResult:
        """Advance time until the motion started last ends (or ``max_s`` of rig time passes)."""
        t_end = self.now() + max_s
        while self.now() < t_end:
            self.advance(dt)
            if on_step is not None:
                on_step(arm.feedback())
            try:
                return arm.wait_motion(timeout_s=0.002)
            except ArmTimeoutError:
                continue
        return arm.wait_motion(timeout_s=1.0)

    def run_blocking(self, fn: Callable[[], object], max_s: float, dt: float = 0.05) -> object:
        """Call a blocking driver method (e.g. home()) while time advances."""
        result: dict[str, object] = {}

        def call() -> None:
            try:
                result["value"] = fn()
            except BaseException as exc:  # re-raised in the test thread
                result["error"] = exc

        thread = threading.Thread(target=call, daemon=True)
        thread.start()
        t_end = self.now() + max_s
        while thread.is_alive() and self.now() < t_end:
            self.advance(dt)
            thread.join(0.001)
        thread.join(5.0)
        if "error" in result:
            raise result["error"]  # type: ignore[misc]
        return result.get("value")

    def settle(self, arm: ArmDriver, max_s: float = 3.0, speed_cm_s: float = 0.05) -> FeedbackSample:
        """Advance until the tool is at rest (planar speed below ``speed_cm_s``)."""
        t_end = self.now() + max_s
        fb = arm.feedback()
        while fb.speed_cm_s > speed_cm_s and self.now() < t_end:
            self.advance(0.05)
            fb = arm.feedback()
        return fb

    def reset(self, arm: ArmDriver) -> None:
        """Leave the arm ready and at rest for the next test."""
        try:
            arm.stop()
        except Exception:
            pass
        if arm.arm_state() == "ARMSTATE_IN_FAULT":
            arm.clear_faults()
        self.settle(arm)

    def go_to(self, arm: ArmDriver, x: float, y: float, speed_cm_s: float = 20.0) -> MotionResult:
        arm.move_to(x, y, speed_cm_s=speed_cm_s, wait=False)
        return self.run_motion(arm, max_s=30.0)

    def close(self) -> None:
        pass


class LockstepEmulatorRig(Rig):
    is_emulator = True

    def __init__(self) -> None:
        from kortex_emulator.emulator import Emulator, loopback_config

        self.emu = Emulator(loopback_config(lockstep=True)).start()
        # The emulator plans waypoint lists in the ExecuteAction handler (about 1 s for 12 points):
        # a longer connection timeout keeps it from treating the waiting client as silent.
        self.url = self.emu.url + "&connection_timeout_ms=10000"

    def now(self) -> float:
        return self.emu.core.clock.time

    def advance(self, dt: float) -> None:
        self.emu.core.clock.advance(dt)

    def close(self) -> None:
        self.emu.stop()


class RealArmRig(Rig):
    is_emulator = False

    def __init__(self, url: str) -> None:
        self.url = url
        self._next: Optional[float] = None

    def now(self) -> float:
        return time.monotonic()

    def advance(self, dt: float) -> None:
        now = time.monotonic()
        if self._next is None or self._next < now - dt:
            self._next = now
        self._next += dt
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
