"""Whether the camera showed each scripted beacon event.

In a lab an operator places and removes the balls when prompted, and may miss one, be late, or put
one where the camera does not see it; a trial that did not get its scene measures nothing the
tables claim. So every event fired is watched in the camera's raw beacon states: a placed or moved
beacon must be seen (its kind, within ``near_cm`` of its position), a removed one must stop being
seen there, within ``within_s``. What is not is reported with the trial (``missed_events``), and
such a trial is left out of the tables.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

from ..beacons import BeaconState
from .scenarios import BeaconEvent
from .script import Layout

SEEN_WITHIN_S = 5.0  # an operator's reaction and a hand over the table, with room to spare
NEAR_CM = 5.0  # half the scenarios' least separation of two beacons (10 cm)
FRESH_S = 0.5  # a beacon the camera reported this recently is on the table


@dataclass
class _Watch:
    what: str  # "place target at (27, 35) cm"
    kind: str
    position_cm: tuple[float, float]
    gone: bool  # a removal: done when nothing of its kind is seen near its position
    since: float  # trial time the event fired


def describe(event: BeaconEvent, layout: Layout) -> tuple[str, str, tuple[float, float]]:
    """(words, kind, position) of an event, the scene before it giving what a removal takes away."""
    if event.action == "place":
        kind, pos = event.kind.value, tuple(event.position_cm)
        return f"place {kind} at {_at(pos)}", kind, pos
    kind, was = layout[event.id][0], tuple(layout[event.id][1])
    if event.action == "move":
        pos = tuple(event.position_cm)
        return f"move the {kind} at {_at(was)} to {_at(pos)}", kind, pos
    return f"remove the {kind} at {_at(was)}", kind, was


def _at(pos) -> str:
    return f"({pos[0]:.0f}, {pos[1]:.0f}) cm"


class EventCheck:
    """Feed it the events as they fire (``fired``) and the camera's states every step (``observe``);
    ``finish`` gives what the camera never showed."""

    def __init__(self, within_s: float = SEEN_WITHIN_S, near_cm: float = NEAR_CM, fresh_s: float = FRESH_S) -> None:
        self.within_s, self.near_cm, self.fresh_s = within_s, near_cm, fresh_s
        self.pending: list[_Watch] = []
        self.missed: list[str] = []

    def fired(self, event: BeaconEvent, layout: Layout, t: float) -> None:
        what, kind, pos = describe(event, layout)
        self.pending.append(_Watch(what, kind, pos, event.action == "remove", t))

    def observe(self, states: Sequence[BeaconState], now: float, t: float) -> Optional[str]:
        """One step's camera states (``now``: the world's clock, as their ``last_seen``; ``t``: trial
        time). Returns a newly missed event's words, if any."""
        newly = None
        for w in list(self.pending):
            seen = any(_kind(b) == w.kind and math.dist(b.table_cm, w.position_cm) <= self.near_cm
                       and now - b.last_seen <= self.fresh_s for b in states)
            if seen != w.gone:
                self.pending.remove(w)
            elif t - w.since > self.within_s:
                self.pending.remove(w)
                newly = f"{w.what}: the camera did not show it within {self.within_s:g} s"
                self.missed.append(newly)
        return newly

    def finish(self) -> list[str]:
        self.missed += [f"{w.what}: the camera had not shown it when the trial ended" for w in self.pending]
        self.pending = []
        return self.missed


def _kind(b: BeaconState) -> str:
    return getattr(b.kind, "value", str(b.kind))
