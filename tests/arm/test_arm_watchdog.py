"""The driver's velocity watchdog sleeps until the stream's deadline instead of polling, and still
stops the arm on time."""
from __future__ import annotations

import time

from neucf_hw.arm import parse_arm_url
from neucf_hw.arm.kortex_arm import KortexArm
from neucf_hw.kortex.ids import uid

WATCHDOG_MS = 100


class RecordingRouter:
    connected = True

    def __init__(self) -> None:
        self.stops: list[float] = []

    def call(self, key, *a, **kw):
        if key == uid("Base.Stop"):
            self.stops.append(time.monotonic())
        return b""

    def close(self) -> None:
        pass


def test_watchdog_wakes_per_deadline_and_stops_on_time() -> None:
    url = parse_arm_url(f"kortex://admin:admin@127.0.0.1:1?udp_port=0&watchdog_ms={WATCHDOG_MS}")
    arm = KortexArm(url, connect=False)
    router = arm._router = RecordingRouter()
    waits: list[float] = []
    stop_event = arm._watchdog_stop
    wait = stop_event.wait
    stop_event.wait = lambda timeout=None: (waits.append(timeout), wait(timeout))[1]
    try:
        time.sleep(0.15)  # the watchdog's first (idle) sleep ends and it waits with the recorder
        waits.clear()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:  # what set_velocity leaves behind, every 5 ms
            arm._last_velocity_t, arm._streaming = time.monotonic(), True
            time.sleep(0.005)
        last = arm._last_velocity_t
        assert not router.stops
        # one sleep per deadline (about 0.1 s each); a 20 ms poll would have taken 25
        assert len(waits) <= 0.5 / (WATCHDOG_MS / 1000.0) + 3, waits
        deadline = time.monotonic() + 2.0
        while not router.stops and time.monotonic() < deadline:
            time.sleep(0.002)
        assert router.stops, "the watchdog never stopped the arm"
        late = router.stops[0] - last - WATCHDOG_MS / 1000.0
        assert 0.0 <= late < 0.05, f"stopped {late * 1000:.0f} ms after the deadline"
        assert not arm._streaming
    finally:
        arm.close()


def test_watch_delay_follows_the_stream() -> None:
    arm = KortexArm(parse_arm_url("kortex://admin:admin@127.0.0.1:1?udp_port=0"), connect=False)
    try:
        period = 0.3
        arm._streaming = False
        assert arm._watch_delay(period) == period
        arm._last_velocity_t, arm._streaming = time.monotonic() - 0.1, True
        assert 0.15 < arm._watch_delay(period) <= 0.201
        arm._last_velocity_t = time.monotonic() - 1.0  # overdue: look again at once
        assert arm._watch_delay(period) == 1e-3
    finally:
        arm._streaming = False
        arm.close()
