"""The emulated scene: the table, the beacons on it, and the virtual bird's-eye camera."""
from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass
from typing import Callable, Optional

import cv2
import numpy as np

from .render import Ball, CameraModel, Marker, RenderOptions, Renderer, Scene as RenderScene

KINDS = ("target", "stop")


@dataclass
class SceneBeacon:
    id: int
    kind: str  # "target" | "stop"
    x_cm: float
    y_cm: float


class SceneError(ValueError):
    """A scene request that cannot be honoured (unknown beacon, position off the table, ...)."""


class SceneModel:
    def __init__(self, table_size_cm: tuple[float, float], camera: CameraModel,
                 options: RenderOptions, end_effector_cm: Callable[[], Optional[tuple[float, float]]],
                 arm_base_cm: tuple[float, float], fps: float = 30.0,
                 marker: Callable[[], Optional[Marker]] = lambda: None,
                 gripper: Callable[[], Optional[tuple[float, float]]] = lambda: None) -> None:
        self.table_size_cm = table_size_cm
        self.camera = camera
        self.fps = fps
        self._renderer = Renderer(camera, table_size_cm, options)
        self._end_effector_cm = end_effector_cm
        self._marker = marker
        self._gripper = gripper  # () -> (finger gap cm, opening axis deg in W) or None
        self.arm_base_cm = arm_base_cm
        self._beacons: dict[int, SceneBeacon] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self.frame_index = 0

    # ------------------------------------------------------------ beacons
    def _check_position(self, x: float, y: float) -> None:
        w, h = self.table_size_cm
        if not (np.isfinite(x) and np.isfinite(y)):
            raise SceneError(f"beacon position ({x}, {y}) is not finite")
        if not (0.0 <= x <= w and 0.0 <= y <= h):
            raise SceneError(f"beacon position ({x:.1f}, {y:.1f}) cm is off the {w:g} x {h:g} cm table")

    def place(self, kind: str, x: float, y: float, beacon_id: int = 0) -> SceneBeacon:
        if kind not in KINDS:
            raise SceneError(f"beacon kind {kind!r} is not one of {KINDS}")
        self._check_position(x, y)
        with self._lock:
            if beacon_id and beacon_id in self._beacons:
                raise SceneError(f"beacon {beacon_id} already exists")
            if not beacon_id:
                beacon_id = next(self._ids)
                while beacon_id in self._beacons:
                    beacon_id = next(self._ids)
            beacon = SceneBeacon(beacon_id, kind, float(x), float(y))
            self._beacons[beacon_id] = beacon
            return beacon

    def move(self, beacon_id: int, x: float, y: float) -> SceneBeacon:
        self._check_position(x, y)
        with self._lock:
            if beacon_id not in self._beacons:
                raise SceneError(f"no beacon {beacon_id}")
            b = self._beacons[beacon_id]
            b.x_cm, b.y_cm = float(x), float(y)
            return b

    def remove(self, beacon_id: int) -> None:
        with self._lock:
            if self._beacons.pop(beacon_id, None) is None:
                raise SceneError(f"no beacon {beacon_id}")

    def clear(self) -> None:
        with self._lock:
            self._beacons.clear()

    def beacons(self) -> list[SceneBeacon]:
        with self._lock:
            return [SceneBeacon(b.id, b.kind, b.x_cm, b.y_cm) for b in self._beacons.values()]

    # ------------------------------------------------------------- camera
    def render(self, out: Optional[np.ndarray] = None) -> np.ndarray:
        """The camera's frame now, written into ``out`` when given (see ``Renderer.render``)."""
        ee = self._end_effector_cm()
        gap, axis = self._gripper() or (None, 0.0)
        scene = RenderScene(beacons=tuple(Ball(b.kind, b.x_cm, b.y_cm) for b in self.beacons()),
                            table_size_cm=self.table_size_cm, end_effector_cm=ee, arm_base_cm=self.arm_base_cm,
                            marker=self._marker(), gripper_gap_cm=gap, gripper_axis_deg=axis)
        image = self._renderer.render(scene, out).image
        self.frame_index += 1
        return image

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return self.camera.height, self.camera.width, 3

    def table_corners_px(self) -> np.ndarray:
        return self._renderer.corners_px.copy()


def encode_image(image: np.ndarray, encoding: str, jpeg_quality: int = 90) -> bytes:
    if encoding == "raw":
        return np.ascontiguousarray(image).tobytes()
    ext = ".png" if encoding == "png" else ".jpg"
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, image, params)
    if not ok:
        raise SceneError(f"could not encode the frame as {encoding}")
    return buf.tobytes()
