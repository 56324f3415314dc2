"""Our own wire client for the emulator tests: a router, a session, and recorders of notifications."""
from __future__ import annotations

import threading
import time
from typing import Callable, Optional

import numpy as np

from kortex_emulator.emulator import Emulator
from neucf_hw.kortex.ids import BASE, uid
from neucf_hw.kortex.router import Router
from neucf_hw.kortex.session import SessionManager
from neucf_hw.kortex.transport import TcpTransport, UdpTransport
from neucf_hw.pb import Base_pb2, Common_pb2


class Recorded(list):
    handle: Common_pb2.NotificationHandle


class Client:
    """Router + session + action-notification recorder."""

    def __init__(self, emu: Emulator, user: str = "admin", password: str = "admin",
                 connection_timeout_ms: int = 2000, udp: bool = False) -> None:
        transport = UdpTransport("127.0.0.1", emu.udp_port) if udp else TcpTransport("127.0.0.1", emu.port)
        self.router = Router(transport)
        self.session = SessionManager(self.router)
        self.session.create(user, password, 60000, connection_timeout_ms)
        self.events: list[Base_pb2.ActionNotification] = []
        self._cv = threading.Condition()

    def call(self, name, request=None, response=None, timeout=5.0):
        return self.router.call(uid(name), request, response, timeout=timeout)

    def subscribe_actions(self) -> None:
        handle = self.call("Base.OnNotificationActionTopic", Common_pb2.NotificationOptions(),
                           Common_pb2.NotificationHandle)

        def on(payload: bytes) -> None:
            note = Base_pb2.ActionNotification()
            note.ParseFromString(payload)
            with self._cv:
                self.events.append(note)
                self._cv.notify_all()

        self.router.subscribe(BASE, handle.identifier, on)

    def wait_event(self, kinds, timeout=5.0) -> Base_pb2.ActionNotification:
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                for note in self.events:
                    if note.action_event in kinds:
                        self.events.remove(note)
                        return note
                left = deadline - time.monotonic()
                assert left > 0, f"no action event {kinds} (got {[e.action_event for e in self.events]})"
                self._cv.wait(left)

    def close(self) -> None:
        self.session.close()
        self.router.close()

    def record(self, topic: str, message_type) -> "Recorded":
        """Subscribe to ``Base.<topic>`` (e.g. "OnNotificationSequenceInfoTopic"); returns the list that
        fills with its notifications (``.handle``: the subscription's handle)."""
        handle = self.call(f"Base.{topic}", Common_pb2.NotificationOptions(), Common_pb2.NotificationHandle)
        got = Recorded()
        got.handle = handle

        def on(payload: bytes) -> None:
            note = message_type()
            note.ParseFromString(payload)
            with self._cv:
                got.append(note)
                self._cv.notify_all()

        self.router.subscribe(BASE, handle.identifier, on)
        return got

    def settle(self, emu: Emulator) -> None:
        """Every notification the emulator has published so far has reached this client's callbacks:
        flush the emulator's sender, make a round trip (TCP keeps the order), then let the client's
        notification thread run through what it had queued."""
        emu.core.notifier.flush()
        self.call("Session.KeepAlive")
        done = threading.Event()
        self.router._notify_queue.put((lambda payload: done.set(), b""))
        assert done.wait(5.0), "the client's notification thread is stuck"

    def wait_for(self, what: Callable[[], bool], timeout: float = 5.0, advance: Optional[Emulator] = None) -> None:
        """Wait until ``what()`` is true; with ``advance``, run its lockstep clock 20 ms at a time meanwhile."""
        deadline = time.monotonic() + timeout
        while not what():
            assert time.monotonic() < deadline, "condition not met in time"
            if advance is not None:
                advance.core.clock.advance(0.02)
                advance.core.notifier.flush()
            with self._cv:
                self._cv.wait(0.005)


def run_until_idle(emu: Emulator, max_s: float = 30.0, sample=None) -> float:
    """Advance the lockstep clock until the arm is idle; returns the peak tool speed (m/s)."""
    peak = 0.0
    t = 0.0
    while t < max_s:
        emu.core.clock.advance(0.02)
        t += 0.02
        speed = float(np.linalg.norm(emu.core.arm.tool_twist()[:3]))
        peak = max(peak, speed)
        if sample:
            sample(speed)
        if not emu.core.arm.busy:
            break
    emu.core.publish_pending()
    emu.core.notifier.flush()
    return peak


