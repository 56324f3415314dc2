"""Emulator configuration: defaults, a YAML/JSON file, then command-line overrides."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Optional

from neucf_hw.datafile import read_data_file
from neucf_hw.geometry import SPEED_LIMIT_M_S, TableFrame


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

    def validate(self, source: str) -> None:
        if len(self.bgr) != 3 or not all(isinstance(v, int) and 0 <= v <= 255 for v in self.bgr):
            raise ValueError(f"{source}: marker.bgr {self.bgr!r} must be three integers 0-255 (blue, green, red)")
        if not 0.5 <= self.diameter_cm <= 20.0:
            raise ValueError(f"{source}: marker.diameter_cm {self.diameter_cm} must be in [0.5, 20]")
        if not 0.0 <= self.offset_m <= 0.5:
            raise ValueError(f"{source}: marker.offset_m {self.offset_m} must be in [0, 0.5] m")


@dataclass
class EmulatorConfig:
    host: str = "127.0.0.1"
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
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"{source}: unknown setting(s) {sorted(unknown)}; known: {sorted(known)}")
        data = dict(data)
        if "camera" in data:
            cam = data["camera"] or {}
            cam_known = {f.name for f in fields(CameraConfig)}
            bad = set(cam) - cam_known
            if bad:
                raise ValueError(f"{source}: unknown camera setting(s) {sorted(bad)}; known: {sorted(cam_known)}")
            data["camera"] = CameraConfig(**cam)
        if "marker" in data:
            data["marker"] = _marker_from_dict(data["marker"] or {}, source)
        cfg = cls(**data)
        cfg.validate(source)
        return cfg

    def validate(self, source: str = "config") -> None:
        if not 0 < self.speed_limit <= SPEED_LIMIT_M_S + 1e-9:
            raise ValueError(f"{source}: speed_limit {self.speed_limit} m/s must be in (0, {SPEED_LIMIT_M_S}] "
                             "(the Gen3-lite maximum)")
        if self.physics_dt <= 0 or self.physics_dt > 0.01:
            raise ValueError(f"{source}: physics_dt {self.physics_dt} s must be in (0, 0.01]")
        for name in ("port", "udp_port", "scene_port"):
            value = getattr(self, name)
            if value is not None and not 0 <= value <= 65535:
                raise ValueError(f"{source}: {name} {value} is not a port number")
        if not 0 <= self.stall_ms <= 10000:
            raise ValueError(f"{source}: stall_ms {self.stall_ms} must be in [0, 10000] (0: no stall log)")
        if not self.credentials:
            raise ValueError(f"{source}: credentials must name at least one user")
        if any(not isinstance(name, str) or not name.strip() for name in self.credentials):
            raise ValueError(f"{source}: a user name in credentials is empty")
        for name in ("protection_zones", "sequences", "users"):
            entries = getattr(self, name)
            if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
                raise ValueError(f"{source}: {name} must be a list of mappings (Kortex messages as protobuf JSON)")
        if not 0.0 <= self.gripper_position <= 1.0:
            raise ValueError(f"{source}: gripper_position {self.gripper_position} must be in [0, 1] (0 open, 1 closed)")
        if self.table_to_base is not None:
            self.table_frame(source)  # validated by the calibration files' rules
        self.marker.validate(source)

    def table_frame(self, source: str = "config") -> TableFrame:
        """The configured placement of the table (TableFrameError, a ValueError, when unusable)."""
        block = self.table_to_base
        if block is None:
            return TableFrame() if self.plane_z_m is None else TableFrame(plane_z_m=float(self.plane_z_m))
        if not isinstance(block, dict):
            block = {"matrix": block, "plane_z_m": 0.0 if self.plane_z_m is None else self.plane_z_m}
        elif self.plane_z_m is not None:
            raise ValueError(f"{source}: give plane_z_m inside the table_to_base block, not beside it")
        return TableFrame.from_mapping(block, where=f"{source}: table_to_base")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _marker_from_dict(data: Any, source: str) -> MarkerConfig:
    if not isinstance(data, dict):
        raise ValueError(f"{source}: marker must be a mapping (enabled, bgr, diameter_cm, offset_m)")
    known = {f.name for f in fields(MarkerConfig)}
    bad = set(data) - known
    if bad:
        raise ValueError(f"{source}: unknown marker setting(s) {sorted(bad)}; known: {sorted(known)}")
    data = dict(data)
    if "bgr" in data:
        data["bgr"] = tuple(data["bgr"]) if isinstance(data["bgr"], (list, tuple)) else data["bgr"]
    return MarkerConfig(**data)
