"""One exchange per control period with a lockstep emulator's clock.

A control period in lockstep costs the twist a real arm costs (Base.SendTwistCommand over the
driver's TCP connection) plus this one exchange: the advance that moves the emulator's clock also
brings back the arm's cyclic feedback at its end (a serialized BaseCyclic.Feedback, what
RefreshFeedback would answer then; the driver returns it from its next ``feedback()``, see
``KortexArm.hold_feedback``) and the camera frame when one is due (rendered at the end of the
advance, the instant the runner then looks at), so neither needs an exchange of its own. While
emulated time stands still the arm's state cannot change, so the feedback is the one a separate
request would get. A frame is thrown away and taken afresh when the scene changed after it was
rendered (a scripted event at that instant), so what the camera shows is exactly what a separate
request at that instant would show.

The exchange goes over the clock's own TCP socket when the emulator has one
(``SceneState.clock_port``; kortex_emulator/scene/clock_socket.py), else over the scene
service's gRPC Advance: the same request and answer, without gRPC's cost per call.

An advance whose physics produced Kortex notifications (a motion's end) answers only after they
are on the driver's connection; the driver is then brought up to date (``KortexArm.catch_up``),
so whatever the arm reported during the advance is known when ``wait`` returns, with no
wall-clock wait and the same outcome however loaded the machine is.
"""
from __future__ import annotations

import socket
import time
from typing import Optional

from .. import clock_wire
from ..camera.sources import Frame
from ..kortex import interrupts
from ..kortex.framing import TcpFrameReader
from ..pb import neucf_scene_pb2 as pb

ADVANCE_TIMEOUT_S = 60.0
_RECV_BYTES = 1 << 20  # an inline raw frame (an emulator on another host) is 1.5 MB


class ClockLink:
    """The client end of the lockstep clock's socket: one AdvanceRequest, one SceneState.

    An exchange is a held section for Ctrl-C (``kortex.interrupts``): a KeyboardInterrupt comes
    between reads, and a reply it left unread is read and dropped by the next exchange, so no
    exchange is answered with the reply to the one before it."""

    def __init__(self, host: str, port: int, timeout_s: float = ADVANCE_TIMEOUT_S) -> None:
        self._sock = socket.create_connection((host, port), timeout=5.0)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.settimeout(interrupts.SLICE_S)
        self._timeout_s = timeout_s
        self._reader = TcpFrameReader()
        self._unanswered = 0  # requests sent whose reply is not read yet
        self._replies: list[bytes] = []  # read, not yet taken
        self.where = f"{host}:{port}"
        interrupts.install()

    def exchange(self, request: pb.AdvanceRequest) -> pb.SceneState:
        held = interrupts.hold()
        try:
            self._sock.sendall(clock_wire.pack(clock_wire.REQUEST, request))
            self._unanswered += 1
            reply = clock_wire.unpack(clock_wire.REPLY, self._latest_reply(), pb.AdvanceReply)
        finally:
            interrupts.release(held)
        if reply.error:
            raise RuntimeError(f"the emulator refused the advance: {reply.error}")
        return reply.state

    def _latest_reply(self) -> bytes:
        """Read until every request sent is answered; the last reply is this exchange's."""
        deadline = time.monotonic() + self._timeout_s
        while len(self._replies) < self._unanswered:
            try:
                data = self._sock.recv(_RECV_BYTES)
            except TimeoutError:
                interrupts.check()
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no answer from the lockstep clock {self.where} within "
                                       f"{self._timeout_s:g} s") from None
                continue
            if not data:
                raise ConnectionError(f"the emulator closed the lockstep clock's socket {self.where}")
            self._replies += self._reader.feed(data)
            interrupts.check()
        last = self._replies[self._unanswered - 1]
        del self._replies[:self._unanswered]
        self._unanswered = 0
        return last

    def close(self) -> None:
        self._sock.close()


class LockstepExchange:
    """The advance of an ``EmulatorWorld`` (its scene stub, camera source and driver)."""

    def __init__(self, world, state) -> None:
        self.world = world
        self._published = state.notifications_published
        self._camera_in_use = False  # frames come with advances only once the runner looks
        self._frame: Optional[Frame] = None
        self._feedback = hasattr(world.arm, "hold_feedback")
        host = world.scene_target.rsplit(":", 1)[0].strip("[]")
        self._link = ClockLink(host, state.clock_port) if state.clock_port else None

    def advance(self, seconds: float) -> float:
        """Run ``seconds`` of emulator time; returns the emulator time after it."""
        w = self.world
        request = pb.AdvanceRequest(seconds=seconds, feedback=self._feedback)
        if self._camera_in_use:
            request.frame.CopyFrom(w.source.request)
            request.frame_not_before_s = w._last_frame_t + 1.0 / w.camera_fps - 1e-9
        if self._link is not None:
            state = self._link.exchange(request)
        else:
            state = w.scene.Advance(request, timeout=ADVANCE_TIMEOUT_S)
        # borrowed: the runner detects on the pixels in place before its next advance (EmulatorWorld.beacons)
        self._frame = w.source.frame_of(state.frame, borrow=True) if state.HasField("frame") else None
        if state.notifications_published != self._published:
            self._published = state.notifications_published
            w.arm.catch_up()
        if self._feedback:  # after catch_up: the driver drops a held sample at its next call
            w.arm.hold_feedback(state.feedback)
        return state.time_s

    def frame_at(self, t: float) -> Optional[Frame]:
        """The frame the last advance brought, if it shows the scene at ``t``."""
        frame, self._frame = self._frame, None
        return frame if frame is not None and frame.t == t else None

    def camera_in_use(self) -> None:
        self._camera_in_use = True

    def scene_changed(self) -> None:
        self._frame = None

    def reset(self) -> None:
        self._camera_in_use, self._frame = False, None

    def close(self) -> None:
        if self._link is not None:
            self._link.close()
