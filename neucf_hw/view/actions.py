"""What the page's buttons and clicks do: stop the run, and edit the emulator's table.

Each action returns (HTTP status, JSON body); errors are one sentence under "error".
"""
from __future__ import annotations

import _thread
import logging
import math
import threading
from typing import Any, Callable

from ..scene.client import KINDS, SceneClient, SceneClientError
from .observer import RunObserver

log = logging.getLogger(__name__)

FIRST_VIEW_ID = 101  # balls placed from the view; scenario files number theirs from 1
_STATUS = {"INVALID_ARGUMENT": 400, "NOT_FOUND": 404, "UNAVAILABLE": 503, "DEADLINE_EXCEEDED": 503}


class StopAction:
    """The Stop button: the arm is stopped through the driver at once, then the run is ended the
    way Ctrl-C ends it (a KeyboardInterrupt in the main thread, whose handler stops the arm again
    and waits until the driver reports it at rest)."""

    def __init__(self, arm: Any, observer: RunObserver, interrupt: Callable[[], None] = _thread.interrupt_main) -> None:
        self.arm, self.observer, self._interrupt = arm, observer, interrupt
        self._lock = threading.Lock()
        self.requested = False

    def __call__(self) -> tuple[int, dict]:
        with self._lock:
            if self.requested:
                return 202, {"ok": True, "message": "already stopping"}
            if self.observer.run_state != "running":
                return 409, {"error": f"no run is playing (the run is {self.observer.run_state})"}
            self.requested = True
        self.observer.status("stopping", "Stop pressed: stopping the arm through the driver")
        try:
            self.arm.stop()
        except Exception as exc:  # noqa: BLE001 - the run's own stop path below still stops it
            log.error("Stop from the view: the driver's stop failed (%s); ending the run", exc)
        self._interrupt()
        return 202, {"ok": True, "message": "stopping"}


def _number(body: dict, key: str) -> float:
    value = body.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{key} must be a finite number (cm), got {value!r}")
    return float(value)


def _beacon_id(body: dict) -> int:
    value = body.get("id")
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"id must be a positive integer, got {value!r}")
    return value


class SceneActions:
    """Place / move / remove / list balls through the scene service, for the page."""

    def __init__(self, client: SceneClient) -> None:
        self.client = client
        self._lock = threading.Lock()

    def handle(self, op: str, body: dict) -> tuple[int, dict]:
        try:
            if op == "place":
                kind = body.get("kind")
                if kind not in KINDS:
                    raise ValueError(f"kind must be one of {sorted(KINDS)}, got {kind!r}")
                x, y = _number(body, "x_cm"), _number(body, "y_cm")
                with self._lock:  # one free id at a time
                    ball = self.client.place(kind, x, y, self._free_id())
                return 200, ball.as_dict()
            if op == "move":
                return 200, self.client.move(_beacon_id(body), _number(body, "x_cm"), _number(body, "y_cm")).as_dict()
            if op == "remove":
                beacon_id = _beacon_id(body)
                self.client.remove(beacon_id)
                return 200, {"id": beacon_id, "removed": True}
            if op == "list":
                return 200, {"beacons": [b.as_dict() for b in self.client.list()]}
        except ValueError as exc:
            return 400, {"error": str(exc)}
        except SceneClientError as exc:
            return _STATUS.get(exc.code, 500), {"error": str(exc)}
        return 404, {"error": f"unknown scene action {op!r} (place, move, remove, list)"}

    def _free_id(self) -> int:
        used = {b.id for b in self.client.list()}
        beacon_id = FIRST_VIEW_ID
        while beacon_id in used:
            beacon_id += 1
        return beacon_id

    def snapshot(self) -> dict:
        """The table as the emulator holds it (ground truth, with the scene's ids), for the page."""
        try:
            s = self.client.state()
        except SceneClientError as exc:
            return {"ok": False, "error": str(exc)}
        return {"ok": True, "time_s": round(s.time_s, 3), "tool": [round(v, 2) for v in s.tool_cm],
                "beacons": [b.as_dict() for b in s.beacons]}
