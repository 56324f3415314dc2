"""Emulator configuration: defaults, a YAML/JSON file, then command-line overrides."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Optional

from neucf_hw.datafile import read_data_file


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
class EmulatorConfig:
    host: str = "127.0.0.1"
    port: int = 10000
    udp_port: Optional[int] = 10001
    scene_port: Optional[int] = 10010
    lockstep: bool = False
    speed_limit: float = 0.25  # m/s, tool linear speed
    credentials: dict[str, str] = field(default_factory=lambda: {"admin": "admin"})
    physics_dt: float = 0.001
    camera: CameraConfig = field(default_factory=CameraConfig)
    # W (cm) -> base (m) placement of the table, 2x3; None: the robot model's default
    table_to_base: Optional[list[list[float]]] = None
    plane_z_m: Optional[float] = None
    seed: int = 0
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
        cfg = cls(**data)
        cfg.validate(source)
        return cfg

    def validate(self, source: str = "config") -> None:
        if not 0 < self.speed_limit <= 0.25 + 1e-9:
            raise ValueError(f"{source}: speed_limit {self.speed_limit} m/s must be in (0, 0.25] (the Gen3-lite maximum)")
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
        if self.table_to_base is not None:
            rows = self.table_to_base
            if len(rows) != 2 or any(len(r) != 3 for r in rows):
                raise ValueError(f"{source}: table_to_base must be a 2x3 matrix (W cm -> base m)")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
