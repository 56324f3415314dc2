"""One exchange per control period with a lockstep emulator's scene service.

A control period in lockstep costs the two Kortex exchanges a real arm costs (feedback over
BaseCyclic/UDP, the twist over TCP: both stay on the driver's sockets) plus this one: the Advance
that moves the emulator's clock also brings back the camera frame when one is due (rendered at
the end of the advance, the instant the runner then looks at), so frames need no exchange of
their own. A frame is thrown away and taken afresh when the scene changed after it was rendered
(a scripted event at that instant), so what the camera shows is exactly what a separate request
at that instant would show.

An advance whose physics produced Kortex notifications (a motion's end) answers only after they
are on the driver's connection; the driver is then brought up to date (``KortexArm.catch_up``),
so whatever the arm reported during the advance is known when ``wait`` returns, with no
wall-clock wait and the same outcome however loaded the machine is.
"""
from __future__ import annotations

from typing import Optional

from ..camera.sources import Frame


class LockstepExchange:
    """The Advance of an ``EmulatorWorld`` (its scene stub, camera source and driver)."""

    def __init__(self, world, state) -> None:
        self.world = world
        self._published = state.notifications_published
        self._camera_in_use = False  # frames come with advances only once the runner looks
        self._frame: Optional[Frame] = None

    def advance(self, seconds: float) -> float:
        """Run ``seconds`` of emulator time; returns the emulator time after it."""
        w = self.world
        request = w._pb.AdvanceRequest(seconds=seconds)
        if self._camera_in_use:
            request.frame.CopyFrom(w.source.request)
            request.frame_not_before_s = w._last_frame_t + 1.0 / w.camera_fps - 1e-9
        state = w.scene.Advance(request, timeout=60.0)
        self._frame = w.source.frame_of(state.frame) if state.HasField("frame") else None
        if state.notifications_published != self._published:
            self._published = state.notifications_published
            w.arm.catch_up()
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
