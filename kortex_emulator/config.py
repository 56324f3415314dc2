"""Emulator configuration: defaults, a YAML/JSON file, then command-line overrides.

Every setting is checked against one table (``FIELDS``, ``CAMERA_FIELDS``, ``MARKER_FIELDS``: its
type, its range and what it means), whether it comes from a file, the command line or code
(``Emulator`` validates the config it is given); a bad one is a ValueError of one line that names
the source, the setting and what it may hold.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from neucf_hw.datafile import read_data_file
from neucf_hw.geometry import SPEED_LIMIT_M_S, TableFrame, TableFrameError

from .scene.render import MAX_TILT_DEG

DEFAULT_HOST = "127.0.0.1"  # loopback: nothing outside this machine reaches the emulator unless asked (0.0.0.0)


@dataclass
class CameraConfig:
    width: int = 1920
    height: int = 1080
    fps: float = 30.0
    height_above_table_m: float = 1.0  # camera centre above the table plane
    tilt_deg: float = 0.0  # 0: straight down
    yaw_deg: float = 0.0  # rotation of the image about the optical axis
    noise_sigma: float = 2.0


@dataclass
class MarkerConfig:
    """The calibration marker: a coloured cap on the back of the tool, on the tool axis (what
    ``neucf calibrate-arm`` looks for). Off by default, as a real arm comes without one."""
    enabled: bool = False
    bgr: tuple[int, int, int] = (200, 60, 210)  # magenta (OpenCV hue ~152)
    diameter_cm: float = 4.0
    offset_m: float = 0.15  # along the tool axis, behind (above) the tool point


@dataclass
class EmulatorConfig:
    host: str = DEFAULT_HOST
    port: int = 10000
    udp_port: Optional[int] = 10001
    scene_port: Optional[int] = 10010
    lockstep: bool = False
    speed_limit: float = SPEED_LIMIT_M_S  # m/s, tool linear speed
    credentials: dict[str, str] = field(default_factory=lambda: {"admin": "admin"})
    physics_dt: float = 0.001
    camera: CameraConfig = field(default_factory=CameraConfig)
    marker: MarkerConfig = field(default_factory=MarkerConfig)
    # W (cm) -> base (m) placement of the table: the same block as a calibration file's
    # table_to_base (matrix 2x3, plane_z_m, ...), or a bare 2x3 matrix with plane_z_m beside it;
    # None: the default placement (neucf_hw.geometry)
    table_to_base: Optional[Any] = None
    plane_z_m: Optional[float] = None
    seed: int = 0
    #: Gripper position at start: 0 open .. 1 closed (closed: the virtual camera then shows no
    #: finger outside the gripper body).
    gripper_position: float = 1.0
    #: Preloaded entities, each as the Kortex message in protobuf JSON (the field names of the
    #: API, camelCase or snake_case): ProtectionZone, Sequence, and FullUserProfile.
    protection_zones: list[dict[str, Any]] = field(default_factory=list)
    sequences: list[dict[str, Any]] = field(default_factory=list)
    users: list[dict[str, Any]] = field(default_factory=list)
    stall_ms: float = 0.0  # > 0: log what holds the UDP path up longer than this (kortex_emulator.stalls)

    @classmethod
    def from_file(cls, path: str | Path) -> "EmulatorConfig":
        data = read_data_file(path, "emulator config") or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at the top level")
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> "EmulatorConfig":
        _refuse_unknown(data, [*FIELDS, *SECTIONS], source, "setting")
        data = dict(data)
        if "camera" in data:
            data["camera"] = CameraConfig(**_section(data["camera"], "camera", CAMERA_FIELDS, source))
        if "marker" in data:
            marker = _section(data["marker"], "marker", MARKER_FIELDS, source)
            if isinstance(marker.get("bgr"), list):
                marker["bgr"] = tuple(marker["bgr"])
            data["marker"] = MarkerConfig(**marker)
        cfg = cls(**data)
        cfg.validate(source)
        return cfg

    def validate(self, source: str = "config") -> None:
        """Every setting against its rule (ValueError, one line, at the first bad one), then the
        table placement by the calibration files' rules."""
        check_fields(self, FIELDS, source)
        for name, (cls, rules) in SECTIONS.items():
            section = getattr(self, name)
            if not isinstance(section, cls):
                raise ValueError(f"{source}: {name} must be a {cls.__name__} ({', '.join(rules)})")
            check_fields(section, rules, source, f"{name}.")
        if self.table_to_base is not None or self.plane_z_m is not None:
            self.table_frame(source)

    def table_frame(self, source: str = "config") -> TableFrame:
        """The configured placement of the table (TableFrameError, a ValueError, when unusable)."""
        block = self.table_to_base
        if block is None:
            if self.plane_z_m is None:
                return TableFrame()
            try:
                return TableFrame(plane_z_m=float(self.plane_z_m))
            except TableFrameError as exc:
                raise TableFrameError(f"{source}: {exc}") from None
        if not isinstance(block, dict):
            block = {"matrix": block, "plane_z_m": 0.0 if self.plane_z_m is None else self.plane_z_m}
        elif self.plane_z_m is not None:
            raise ValueError(f"{source}: give plane_z_m inside the table_to_base block, not beside it")
        return TableFrame.from_mapping(block, where=f"{source}: table_to_base")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --- what each setting may hold ------------------------------------------------------------------

@dataclass(frozen=True)
class Kind:
    """A type of setting: what it is called in a message, and whether a value is one."""
    noun: str
    fits: Callable[[Any], bool]


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _is_whole(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_host(value: Any) -> bool:
    return isinstance(value, str) and value != "" and not any(c.isspace() for c in value)


def _is_credentials(value: Any) -> bool:
    return (isinstance(value, dict) and len(value) > 0
            and all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()))


def _is_mapping_list(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(e, dict) for e in value)


def _is_bgr(value: Any) -> bool:
    return (isinstance(value, (tuple, list)) and len(value) == 3
            and all(_is_whole(v) and 0 <= v <= 255 for v in value))


NUMBER = Kind("a number", _is_number)
WHOLE = Kind("a whole number", _is_whole)
SWITCH = Kind("true or false", lambda value: isinstance(value, bool))
HOST = Kind(f"an address or host name to bind ({DEFAULT_HOST}, the default: this machine only; "
            "0.0.0.0: every interface)", _is_host)
CREDENTIALS = Kind("a mapping of user names to passwords, both strings (quote a password of digits), "
                   "at least one user", _is_credentials)
MESSAGES = Kind("a list of mappings (Kortex messages as protobuf JSON)", _is_mapping_list)
BGR = Kind("three integers 0-255 (blue, green, red)", _is_bgr)
TABLE_BLOCK = Kind("a table_to_base block or a 2x3 matrix", lambda value: True)  # TableFrame checks it


@dataclass(frozen=True)
class Rule:
    """One setting: its kind, its range (``low`` / ``high``, either may be open or absent) and what
    the message adds (units, what an end means)."""
    kind: Kind
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    high_open: bool = False
    optional: bool = False  # None is a value of its own (said in ``note``)
    note: str = ""
    secret: bool = False  # the message never shows the value (passwords)
    also: Optional[Callable[[Any], Optional[str]]] = None  # a further check: its message, or None

    def allows(self, value: Any) -> bool:
        if value is None:
            return self.optional
        if not self.kind.fits(value):
            return False
        above = self.low is None or (value > self.low if self.low_open else value >= self.low)
        below = self.high is None or (value < self.high if self.high_open else value <= self.high)
        return above and below

    def span(self) -> str:
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            return f" in {'(' if self.low_open else '['}{lo:g}, {hi:g}{')' if self.high_open else ']'}"
        if lo is not None:
            return f" {'>' if self.low_open else '>='} {lo:g}"
        return "" if hi is None else f" {'<' if self.high_open else '<='} {hi:g}"

    def problem(self, name: str, value: Any) -> Optional[str]:
        """What is wrong with ``value`` as the setting ``name`` (None: nothing)."""
        if not self.allows(value):
            shown = "" if self.secret else f" {value!r}"
            note = f" {self.note}" if self.note else ""
            return f"{name}{shown} must be {self.kind.noun}{self.span()}{note}"
        return None if self.also is None or value is None else self.also(value)


def _empty_user_name(credentials: dict[str, str]) -> Optional[str]:
    return "a user name in credentials is empty" if any(not n.strip() for n in credentials) else None


def _port(note: str, optional: bool = False) -> Rule:
    return Rule(WHOLE, 0, 65535, optional=optional, note=f"(0: any free one){note}")


FIELDS: dict[str, Rule] = {
    "host": Rule(HOST),
    "port": _port(""),
    "udp_port": _port(", or null (no UDP)", optional=True),
    "scene_port": _port(", or null (no scene service)", optional=True),
    "lockstep": Rule(SWITCH),
    "speed_limit": Rule(NUMBER, 0.0, SPEED_LIMIT_M_S, low_open=True, note="m/s (the Gen3-lite maximum)"),
    "credentials": Rule(CREDENTIALS, secret=True, also=_empty_user_name),
    "physics_dt": Rule(NUMBER, 0.0, 0.01, low_open=True, note="s"),
    "table_to_base": Rule(TABLE_BLOCK, optional=True, note="(the calibration files' block), or null"),
    "plane_z_m": Rule(NUMBER, optional=True, note="(m, checked with table_to_base), or null"),
    "seed": Rule(WHOLE, 0),
    "gripper_position": Rule(NUMBER, 0.0, 1.0, note="(0 open, 1 closed)"),
    "protection_zones": Rule(MESSAGES),
    "sequences": Rule(MESSAGES),
    "users": Rule(MESSAGES),
    "stall_ms": Rule(NUMBER, 0.0, 10000.0, note="(0: no stall log)"),
}

CAMERA_FIELDS: dict[str, Rule] = {
    "width": Rule(WHOLE, 1, 8192, note="pixels"),
    "height": Rule(WHOLE, 1, 8192, note="pixels"),
    "fps": Rule(NUMBER, 0.0, 240.0, low_open=True, note="frames per second"),
    "height_above_table_m": Rule(NUMBER, 0.0, 10.0, low_open=True, note="m"),
    "tilt_deg": Rule(NUMBER, -MAX_TILT_DEG, MAX_TILT_DEG, low_open=True, high_open=True,
                     note="degrees (0: straight down)"),
    "yaw_deg": Rule(NUMBER, -360.0, 360.0, note="degrees"),
    "noise_sigma": Rule(NUMBER, 0.0, 255.0, note="grey levels (0: no noise)"),
}

MARKER_FIELDS: dict[str, Rule] = {
    "enabled": Rule(SWITCH),
    "bgr": Rule(BGR),
    "diameter_cm": Rule(NUMBER, 0.5, 20.0, note="cm"),
    "offset_m": Rule(NUMBER, 0.0, 0.5, note="m"),
}

#: The settings that are blocks of their own, checked field by field.
SECTIONS: dict[str, tuple[type, dict[str, Rule]]] = {"camera": (CameraConfig, CAMERA_FIELDS),
                                                     "marker": (MarkerConfig, MARKER_FIELDS)}


def check_fields(obj: Any, rules: dict[str, Rule], source: str, prefix: str = "") -> None:
    """Each attribute of ``obj`` named in ``rules`` against its rule: ValueError at the first bad one."""
    for name, rule in rules.items():
        problem = rule.problem(prefix + name, getattr(obj, name))
        if problem is not None:
            raise ValueError(f"{source}: {problem}")


def _refuse_unknown(data: dict[str, Any], known: list[str], source: str, what: str) -> None:
    unknown = set(data) - set(known)
    if unknown:
        raise ValueError(f"{source}: unknown {what}(s) {sorted(map(str, unknown))}; known: {sorted(known)}")


def _section(data: Any, name: str, rules: dict[str, Rule], source: str) -> dict[str, Any]:
    """The ``camera`` or ``marker`` mapping of a file, its keys checked (its values are checked with the rest)."""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ValueError(f"{source}: {name} must be a mapping ({', '.join(rules)})")
    _refuse_unknown(data, list(rules), source, f"{name} setting")
    return dict(data)
