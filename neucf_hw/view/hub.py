"""An in-process hub of latest values: the control loop publishes, the live view reads.

Each topic holds one slot: the newest value and a sequence number. Publishing is a dict store
(no queue, no lock, no wake-up), so it costs the control loop next to nothing whether or not
anyone watches; a reader that falls behind simply sees the newest value next time (older ones
are dropped), and it can never slow the publisher down. Values are shared, not copied:
publish only objects that are not changed afterwards.
"""
from __future__ import annotations

import itertools
import threading
from typing import Any, Optional


class Hub:
    def __init__(self) -> None:
        self._slots: dict[str, tuple[int, Any]] = {}
        self._seq = itertools.count(1)  # next() on a count is atomic under the GIL
        self._readers = 0
        self._lock = threading.Lock()  # readers only; the publisher never takes it

    def publish(self, topic: str, value: Any) -> None:
        self._slots[topic] = (next(self._seq), value)

    def get(self, topic: str) -> tuple[int, Any]:
        """(sequence, value) of the topic's newest value; (0, None) before the first."""
        return self._slots.get(topic, (0, None))

    def latest(self, topic: str) -> Any:
        return self.get(topic)[1]

    def reader(self) -> "HubReader":
        return HubReader(self)

    @property
    def readers(self) -> int:
        """How many readers (open views) are attached now."""
        return self._readers

    def _attach(self, delta: int) -> None:
        with self._lock:
            self._readers += delta


class HubReader:
    """One view's cursor: ``changed(topic)`` gives a value only when it is newer than the last seen."""

    def __init__(self, hub: Hub) -> None:
        self.hub = hub
        self._seen: dict[str, int] = {}
        self._open = True
        hub._attach(+1)

    def changed(self, topic: str) -> Optional[Any]:
        seq, value = self.hub.get(topic)
        if seq == 0 or self._seen.get(topic) == seq:
            return None
        self._seen[topic] = seq
        return value

    def close(self) -> None:
        if self._open:
            self._open = False
            self.hub._attach(-1)

    def __enter__(self) -> "HubReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
