"""Experiment scenarios: scripted beacon events, loaded from YAML (``setups/*.yaml``).

A scenario (static_1, stop, switch_2, ...) holds several beacon setups; each setup is a list of
timed events (place / move / remove a target or stop beacon), a time limit, the start position
of the end-effector and what should happen (which beacon should be reached, or that the arm
should stop).  Event times are when the physical change happens on the table; the camera
tracker adds its own delays (e.g. 3 s before a removed beacon is reported "disappeared").

File format (one scenario per file)::

    name: switch_1
    description: free text
    time_limit_s: 36          # default for every setup (optional, 36)
    start_cm: [26, 4]         # default for every setup (optional, W (26, 4))
    setups:
      - name: A
        expected: {reach: 2}  # and/or {stop: true}
        events:
          - {t: 0,  action: place,  id: 1, kind: target, position_cm: [27, 35]}
          - {t: 10, action: remove, id: 1}
          - {t: 10, action: place,  id: 2, kind: target, position_cm: [12, 30]}

Validation raises :class:`ScenarioError` naming the offending field, e.g.
``switch_1.setups[0].events[2].position_cm: x=50 outside the reachable range [6, 46]``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Union

from neucf_hw.beacons import BeaconKind
from ..datafile import read_data_file
from ..geometry import START_CM, TABLE_SIZE_CM

SETUPS_DIR = Path(__file__).resolve().parent / "setups"
REACHABLE_X_CM = (6.0, 46.0)
REACHABLE_Y_CM = (12.0, 40.0)
MIN_SEPARATION_CM = 10.0
DEFAULT_TIME_LIMIT_S = 36.0
TIME_LIMIT_S = (1.0, 600.0)  # a trial's time limit: long enough for a run, short enough to end
MAX_BEACON_ID = 2**32 - 1  # the scene's and the tracker's ids are uint32
DEFAULT_START_CM = START_CM
ACTIONS = ("place", "move", "remove")
# when an event fires: t s after the trial start, t s after the controller's own movement onset,
# or when the hand has covered half of the straight distance from the start to the reach target
# (the setup's first target): the same rule for every controller
TRIGGERS = ("start", "movement_onset", "half_way")


class ScenarioError(ValueError):
    """A scenario file is malformed; the message starts with the path of the bad field."""


@dataclass(frozen=True)
class BeaconEvent:
    t: float
    action: str  # "place" | "move" | "remove"
    id: int
    kind: Optional[BeaconKind] = None  # place only
    position_cm: Optional[tuple[float, float]] = None  # place and move
    value: Optional[float] = None  # place only: expected outcome (NeuCF's goods value), default 1
    after_onset: bool = False  # t counts from the controller's movement onset, not the trial start
    half_way: bool = False  # fires when the hand has covered half the start-to-target distance
    selected: bool = False  # id "selected": the beacon the controller is reaching for (resolved at run time;
    #                         ``id`` holds the static stand-in: the target that is not expected to be reached)


@dataclass(frozen=True)
class PlacedBeacon:
    id: int
    kind: BeaconKind
    position_cm: tuple[float, float]


@dataclass(frozen=True)
class Expected:
    reach_id: Optional[int] = None  # the beacon the arm should end at
    stop: bool = False  # the arm should stop on the stop beacon instead of reaching


@dataclass(frozen=True)
class Setup:
    name: str
    events: list[BeaconEvent]
    time_limit_s: float
    expected: Expected
    start_cm: tuple[float, float] = DEFAULT_START_CM

    def beacons_at(self, t: float) -> dict[int, PlacedBeacon]:
        """Beacons on the table after applying every event with time <= t."""
        return _replay(self.events, t)

    def final_beacons(self) -> dict[int, PlacedBeacon]:
        return _replay(self.events, math.inf)

    def expected_target_cm(self) -> Optional[tuple[float, float]]:
        """Final position of the expected beacon (None for stop setups)."""
        if self.expected.reach_id is None:
            return None
        return self.final_beacons()[self.expected.reach_id].position_cm

    @property
    def has_cues(self) -> bool:
        """Whether anything happens after the opening scene (a stop, switch or later event)."""
        return any(e.t > 0 or e.after_onset or e.half_way for e in self.events)

    def without_cues(self) -> "Setup":
        """The same setup with only its opening scene (no stop, switch or later events): the
        single reach, whose duration paces a controller that takes its pace from outside."""
        opening = [e for e in self.events if e.t == 0 and not (e.after_onset or e.half_way)]
        return Setup(self.name, opening, self.time_limit_s, Expected(reach_id=None, stop=False), self.start_cm)

    def cue_times(self) -> list[float]:
        """Times of events after the initial placement (stop / switch cues)."""
        t0 = self.events[0].t if self.events else 0.0
        return sorted({e.t for e in self.events if e.t > t0})


@dataclass(frozen=True)
class Scenario:
    name: str
    setups: list[Setup]
    description: str = ""
    source: Optional[Path] = field(default=None, compare=False)

    def setup(self, name: str) -> Setup:
        for s in self.setups:
            if s.name == name:
                return s
        raise KeyError(f"scenario {self.name} has no setup {name!r} (has {[s.name for s in self.setups]})")


def _replay(events: list[BeaconEvent], t: float) -> dict[int, PlacedBeacon]:
    on: dict[int, PlacedBeacon] = {}
    for e in events:
        if e.t > t:
            break
        on = _apply(on, e)
    return on


# --- parsing ----------------------------------------------------------------------------------

def _check_keys(d: Any, where: str, allowed: set[str], required: set[str]) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise ScenarioError(f"{where}: expected a mapping, got {type(d).__name__}")
    unknown = set(d) - allowed
    if unknown:
        raise ScenarioError(f"{where}.{sorted(unknown)[0]}: unknown field (allowed: {sorted(allowed)})")
    missing = required - set(d)
    if missing:
        raise ScenarioError(f"{where}.{sorted(missing)[0]}: required field missing")
    return d


def _number(v: Any, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{where}: expected a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise ScenarioError(f"{where}: {v} outside [{lo:g}, {hi:g}]")
    return float(v)


def _point(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ScenarioError(f"{where}: expected [x, y] in cm, got {v!r}")
    return _number(v[0], where + "[0]"), _number(v[1], where + "[1]")


def _beacon_point(v: Any, where: str) -> tuple[float, float]:
    x, y = _point(v, where)
    for name, val, (lo, hi) in (("x", x, REACHABLE_X_CM), ("y", y, REACHABLE_Y_CM)):
        if not lo <= val <= hi:
            raise ScenarioError(f"{where}: {name}={val:g} outside the reachable range [{lo:g}, {hi:g}]")
    return x, y


def _start_point(v: Any, where: str) -> tuple[float, float]:
    x, y = _point(v, where)
    w, h = TABLE_SIZE_CM
    if not (0.0 <= x <= w and 0.0 <= y <= h):
        raise ScenarioError(f"{where}: ({x:g}, {y:g}) is off the {w:g} x {h:g} cm table")
    return x, y


def _parse_event(d: Any, where: str, time_limit: float) -> BeaconEvent:
    d = _check_keys(d, where, {"t", "action", "id", "kind", "position_cm", "after", "value"}, {"t", "action", "id"})
    t = _number(d["t"], where + ".t", 0.0)
    if t >= time_limit:
        raise ScenarioError(f"{where}.t: {t:g} s is not before the time limit {time_limit:g} s")
    action = d["action"]
    if action not in ACTIONS:
        raise ScenarioError(f"{where}.action: {action!r} is not one of {list(ACTIONS)}")
    after = d.get("after", "start")
    if after not in TRIGGERS:
        raise ScenarioError(f"{where}.after: {after!r} is not one of {', '.join(TRIGGERS)}")
    if after == "half_way" and t != 0:
        raise ScenarioError(f"{where}.t: must be 0 with after: half_way (the cue fires when the hand is half way)")
    bid = d["id"]
    selected = bid == "selected"
    if selected:
        if action == "place":
            raise ScenarioError(f"{where}.id: 'selected' is only allowed for move and remove")
        bid = -1  # resolved by _parse_setup
    elif isinstance(bid, bool) or not isinstance(bid, int) or not 0 <= bid <= MAX_BEACON_ID:
        raise ScenarioError(f"{where}.id: expected an integer in [0, {MAX_BEACON_ID}] or 'selected', got {bid!r}")
    kind = None
    if action == "place":
        if "kind" not in d:
            raise ScenarioError(f"{where}.kind: required for place")
        try:
            kind = BeaconKind(d["kind"])
        except ValueError:
            raise ScenarioError(f"{where}.kind: {d['kind']!r} is not one of "
                                f"{[k.value for k in BeaconKind]}") from None
    elif "kind" in d:
        raise ScenarioError(f"{where}.kind: only allowed for place")
    pos = None
    if action in ("place", "move"):
        if "position_cm" not in d:
            raise ScenarioError(f"{where}.position_cm: required for {action}")
        pos = _beacon_point(d["position_cm"], where + ".position_cm")
    elif "position_cm" in d:
        raise ScenarioError(f"{where}.position_cm: not allowed for remove")
    value = None
    if "value" in d:
        if action != "place":
            raise ScenarioError(f"{where}.value: only allowed for place")
        value = _number(d["value"], where + ".value", 0.0, 1.0)
    return BeaconEvent(t, action, bid, kind, pos, value=value, after_onset=after == "movement_onset",
                       selected=selected, half_way=after == "half_way")


def _validate_sequence(events: list[BeaconEvent], where: str, min_sep: float) -> None:
    on: dict[int, PlacedBeacon] = {}
    for i, e in enumerate(events):
        w = f"{where}.events[{i}]"
        relative = e.after_onset or e.half_way or events[i - 1].after_onset or events[i - 1].half_way
        if i and e.t < events[i - 1].t and not relative:
            raise ScenarioError(f"{w}.t: {e.t:g} s is before the previous event ({events[i - 1].t:g} s); "
                                "list events in time order")
        if e.action == "place" and e.id in on:
            raise ScenarioError(f"{w}.id: beacon {e.id} is already on the table")
        if e.action in ("move", "remove") and e.id not in on:
            raise ScenarioError(f"{w}.id: beacon {e.id} is not on the table")
        on = _apply(on, e)
        last_at_t = i + 1 == len(events) or events[i + 1].t != e.t
        if last_at_t:  # check the layout once all simultaneous events are applied
            items = sorted(on.values(), key=lambda b: b.id)
            for a_i, a in enumerate(items):
                for b in items[a_i + 1:]:
                    d = math.dist(a.position_cm, b.position_cm)
                    if d < min_sep:
                        raise ScenarioError(f"{w}.position_cm: beacons {a.id} and {b.id} are {d:.1f} cm apart "
                                            f"at t={e.t:g} s (minimum {min_sep:g} cm)")


def _resolve_selected(events: list[BeaconEvent], reach: Any, where: str) -> list[BeaconEvent]:
    """Give each 'selected' event a static stand-in id: the one target present then that is not
    the expected one (so the static checks can replay the setup)."""
    from dataclasses import replace as _replace

    out: list[BeaconEvent] = []
    for i, e in enumerate(events):
        if e.selected:
            on = _replay([x for x in out if x.t <= e.t], e.t)
            others = [b.id for b in on.values() if b.kind is BeaconKind.TARGET and b.id != reach]
            if len(others) != 1:
                raise ScenarioError(f"{where}.events[{i}].id: 'selected' needs exactly one target besides the "
                                    f"expected one on the table at t={e.t:g} s, found {len(others)}")
            e = _replace(e, id=others[0])
        out.append(e)
    return out


def _apply(on: dict[int, PlacedBeacon], e: BeaconEvent) -> dict[int, PlacedBeacon]:
    new = dict(on)
    if e.action == "place":
        assert e.kind is not None and e.position_cm is not None
        new[e.id] = PlacedBeacon(e.id, e.kind, e.position_cm)
    elif e.action == "move":
        assert e.position_cm is not None
        new[e.id] = PlacedBeacon(e.id, on[e.id].kind, e.position_cm)
    else:
        del new[e.id]
    return new


def _parse_setup(d: Any, where: str, defaults: Mapping[str, Any], min_sep: float) -> Setup:
    d = _check_keys(d, where, {"name", "events", "time_limit_s", "start_cm", "expected"},
                    {"name", "events", "expected"})
    name = d["name"]
    if not isinstance(name, (str, int)) or str(name) == "":
        raise ScenarioError(f"{where}.name: expected a non-empty string")
    limit = _number(d.get("time_limit_s", defaults["time_limit_s"]), where + ".time_limit_s", *TIME_LIMIT_S)
    start = _start_point(d.get("start_cm", defaults["start_cm"]), where + ".start_cm")
    if not isinstance(d["events"], list) or not d["events"]:
        raise ScenarioError(f"{where}.events: expected a non-empty list")
    events = [_parse_event(e, f"{where}.events[{i}]", limit) for i, e in enumerate(d["events"])]
    ex = _check_keys(d["expected"], where + ".expected", {"reach", "stop"}, set())
    events = _resolve_selected(events, ex.get("reach"), where)
    _validate_sequence(events, where, min_sep)

    stop = ex.get("stop", False)
    if not isinstance(stop, bool):
        raise ScenarioError(f"{where}.expected.stop: expected true or false, got {stop!r}")
    reach = ex.get("reach")
    final = _replay(events, math.inf)
    if reach is not None:
        if reach not in final:
            raise ScenarioError(f"{where}.expected.reach: beacon {reach!r} is not on the table at the end")
        if final[reach].kind is not BeaconKind.TARGET:
            raise ScenarioError(f"{where}.expected.reach: beacon {reach} is not a target beacon")
    if stop and not any(e.kind is BeaconKind.STOP for e in events):
        raise ScenarioError(f"{where}.expected.stop: no stop beacon is ever placed")
    if reach is None and not stop:
        raise ScenarioError(f"{where}.expected: give reach: <beacon id> and/or stop: true")
    return Setup(str(name), events, limit, Expected(reach, stop), start)


def parse_scenario(data: Any, origin: str = "<scenario>", source: Optional[Path] = None) -> Scenario:
    """Build a Scenario from already-parsed YAML/JSON data."""
    top = _check_keys(data, origin, {"name", "description", "time_limit_s", "start_cm", "setups",
                                     "min_separation_cm"}, {"name", "setups"})
    name = top["name"]
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{origin}.name: expected a non-empty string")
    where = name
    defaults = {"time_limit_s": top.get("time_limit_s", DEFAULT_TIME_LIMIT_S),
                "start_cm": top.get("start_cm", list(DEFAULT_START_CM))}
    min_sep = _number(top.get("min_separation_cm", MIN_SEPARATION_CM), where + ".min_separation_cm", 0.0)
    if not isinstance(top["setups"], list) or not top["setups"]:
        raise ScenarioError(f"{where}.setups: expected a non-empty list")
    setups = [_parse_setup(s, f"{where}.setups[{i}]", defaults, min_sep) for i, s in enumerate(top["setups"])]
    names = [s.name for s in setups]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ScenarioError(f"{where}.setups: duplicate setup name {dup!r}")
    desc = top.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError(f"{where}.description: expected a string")
    return Scenario(name, setups, desc, source)


def load_scenario(path: Union[str, Path]) -> Scenario:
    """A scenario file (YAML, or JSON for .json); one that cannot be read or parsed is a
    ScenarioError naming it (bad input)."""
    p = Path(path)
    return parse_scenario(read_data_file(p, "scenario file", ScenarioError), p.name, p)


def load_all(directory: Union[str, Path, None] = None) -> dict[str, Scenario]:
    """Every ``*.yaml`` scenario in directory (default: the built-in setups), keyed by name."""
    d = Path(directory) if directory is not None else SETUPS_DIR
    out: dict[str, Scenario] = {}
    for p in sorted(d.glob("*.yaml")):
        sc = load_scenario(p)
        if sc.name in out:
            raise ScenarioError(f"{p.name}.name: scenario {sc.name!r} also defined in {out[sc.name].source}")
        out[sc.name] = sc
    return out


def builtin_names() -> list[str]:
    return sorted(load_all().keys())


def load_builtin(name: str) -> Scenario:
    all_ = load_all()
    if name not in all_:
        raise ValueError(f"unknown scenario {name!r}; built-in: {sorted(all_)}")
    return all_[name]
