"""A World as the live view runs it: the lockstep clock paced to wall time, camera frames
published to the hub, and scripted beacon events that tolerate a viewer's edits.

In lockstep the emulated run goes many times faster than real time, too fast for a person to
place a ball; with ``pace`` = 1 each ``wait`` also sleeps until wall time has caught up with the
emulator's (a loop that falls behind is not made to rush: at most ``MAX_LAG_S`` is caught up).
"""
from __future__ import annotations

import logging
import time
from typing import Any, Optional

from ..beacons import BeaconState
from .hub import Hub
from .observer import FRAME

log = logging.getLogger(__name__)

MAX_LAG_S = 0.25


class LiveWorld:
    """Wraps a World (``experiments/world.py``); everything not defined here is the inner world's."""

    def __init__(self, inner: Any, hub: Hub, pace: Optional[float] = None) -> None:
        if pace is not None and not pace >= 0:
            raise ValueError(f"pace {pace} must be >= 0 (emulated seconds per wall second; 0: as fast as possible)")
        self.inner = inner
        self.hub = hub
        self.pace = pace or None
        self._due = time.monotonic()
        self._frame: Any = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def wait(self, seconds: float) -> None:
        self.inner.wait(seconds)
        if self.pace is None:
            return
        now = time.monotonic()
        self._due = max(self._due + seconds / self.pace, now - MAX_LAG_S)
        if self._due > now:
            time.sleep(self._due - now)

    def beacons(self) -> list[BeaconState]:
        states = self.inner.beacons()
        frame = getattr(self.inner, "last_frame", None)
        if frame is not None and frame is not self._frame:
            self._frame = frame
            self.hub.publish(FRAME, (frame.owned(), states))  # the hub's readers keep it past the next advance
        return states

    def apply(self, event: Any) -> None:
        """A scripted move or remove of a beacon the viewer already removed is skipped, not fatal."""
        import grpc

        try:
            self.inner.apply(event)
        except grpc.RpcError as exc:
            if event.action in ("move", "remove") and exc.code() == grpc.StatusCode.NOT_FOUND:
                log.warning("scripted %s of beacon %d skipped: it is no longer on the table", event.action, event.id)
                return
            raise
