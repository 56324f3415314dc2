"""A setup's beacon events played into a world: what is due when, and what the scene holds."""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Optional, Protocol, Sequence

from .scenarios import BeaconEvent

Layout = dict[int, tuple[str, tuple[float, float], float]]  # scene id -> (kind, position, expected outcome)


class EventSink(Protocol):
    def apply(self, event: BeaconEvent) -> None: ...


def apply_to_layout(layout: Layout, e: BeaconEvent) -> Layout:
    """The scene after one event (a new dict)."""
    layout = dict(layout)
    if e.action == "place":
        layout[e.id] = (e.kind.value, tuple(e.position_cm), 1.0 if e.value is None else e.value)
    elif e.action == "move":
        kind, _, value = layout[e.id]
        layout[e.id] = (kind, tuple(e.position_cm), value)
    else:
        layout.pop(e.id, None)
    return layout


def scene_id_near(layout: Layout, position_cm, within_cm: float = 6.0) -> Optional[int]:
    """The placed target nearest to a position the camera reported (tracker ids are the camera's own)."""
    if position_cm is None:
        return None
    best, best_d = None, within_cm
    for sid, (kind, pos, _value) in layout.items():
        d = math.dist(pos, position_cm)
        if kind == "target" and d <= best_d:
            best, best_d = sid, d
    return best


class EventScript:
    """Events fire at ``t`` from the trial start, or ``t`` after movement onset (``after_onset``);
    ``id: selected`` resolves to the target the controller is reaching for when the event fires.
    Cue times are the trial times at which the events scheduled after the start fired."""

    def __init__(self, events: Sequence[BeaconEvent], start_cm: Optional[tuple[float, float]] = None) -> None:
        self.events = list(events)
        self.start_cm = start_cm
        # the reach target a half-way cue measures against: the first target of the opening scene
        self.reach_cm = next((e.position_cm for e in self.events if e.action == "place" and e.t == 0
                              and not (e.after_onset or e.half_way) and e.kind is not None
                              and e.kind.value == "target"), None)
        self.applied: set[int] = set()
        self.cues: list[float] = []
        self.removed: list[int] = []
        self.layout: Layout = {}

    @property
    def done(self) -> bool:
        return len(self.applied) == len(self.events)

    @property
    def last_cue(self) -> float:
        return self.cues[-1] if self.cues else 0.0

    def half_way(self, hand_cm) -> bool:
        """The hand has covered half the straight distance from the start to the reach target."""
        if hand_cm is None or self.start_cm is None or self.reach_cm is None:
            return False
        return math.dist(hand_cm, self.start_cm) >= 0.5 * math.dist(self.reach_cm, self.start_cm)

    def due(self, t: float, onset: Optional[float], hand_cm=None) -> list[int]:
        """Indices of the events due at trial time ``t`` that have not fired yet."""
        out = []
        for i, e in enumerate(self.events):
            if i in self.applied:
                continue
            if e.half_way:
                if self.half_way(hand_cm):
                    out.append(i)
                continue
            when = e.t if not e.after_onset else (None if onset is None else onset + e.t)
            if when is not None and when <= t + 1e-9:
                out.append(i)
        return out

    def play(self, sink: EventSink, t: float, onset: Optional[float], selected_cm=None,
             hand_cm=None) -> list[BeaconEvent]:
        """Fire every due event into ``sink``; returns them as fired."""
        fired = []
        for i in self.due(t, onset, hand_cm):
            e = self.events[i]
            if e.selected:
                chosen = scene_id_near(self.layout, selected_cm)
                if chosen is not None:
                    e = replace(e, id=chosen)
            sink.apply(e)
            self.layout = apply_to_layout(self.layout, e)
            self.applied.add(i)
            if e.action == "remove":
                self.removed.append(e.id)
            is_cue = e.t > 1e-9 or e.after_onset or e.half_way  # the opening scene is no cue
            if is_cue and (not self.cues or self.cues[-1] != round(t, 3)):
                self.cues.append(round(t, 3))
            fired.append(e)
        return fired

    def outcome_near(self, position_cm) -> Optional[float]:
        """The expected outcome of the placed target at a position the camera reports."""
        sid = scene_id_near(self.layout, position_cm)
        return None if sid is None else self.layout[sid][2]

    def position_of(self, scene_id: Optional[int]) -> Optional[tuple[float, float]]:
        entry = self.layout.get(scene_id) if scene_id is not None else None
        return None if entry is None else entry[1]
