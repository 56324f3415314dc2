"""The arm's calibration marker: a coloured cap on the tool, found in camera frames.

The marker is a flat disc (default magenta, 4 cm) on the back of the tool, on the tool axis, so with
the tool pointing down it is straight above the tool point. Its colour is far from the orange and
green beacons' hue ranges, so neither detector takes one for the other.

A detection is the blob's centroid in pixels and where the viewing ray through it meets the table
plane (``plane_cm``, W cm). The marker sits some height above the table, so that point lies beyond
the tool, radially away from the camera's nadir, by a factor ``plane_scale`` = H / (H - h) (camera
height H, marker height h); ``arm_fit.undo_parallax`` undoes it. ``neucf calibrate-arm`` fits the
factor together with the placement, so the marker height need not be measured.

Default colour range (H, S, V) lower..upper: (140, 90, 60)..(172, 255, 255), OpenCV hue 0-179.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
import cv2
import numpy as np

from .calibration import Calibration
from .detect import HsvRange

MARKER_HSV = HsvRange((140, 90, 60), (172, 255, 255))
MARKER_DIAMETER_CM = 4.0
#: The cap on the back of the Gen3-lite's wrist is about this high above the 2F gripper's tool
#: point (0.13 m tool offset plus the actuator's back face); calibrate-arm measures it.
DEFAULT_MARKER_HEIGHT_CM = 15.0


@dataclass(frozen=True)
class MarkerConfig:
    hsv: HsvRange = field(default_factory=lambda: MARKER_HSV)
    diameter_cm: float = MARKER_DIAMETER_CM
    # blob area over the disc's area on the table plane; a raised disc looks bigger (x plane_scale^2)
    min_area_frac: float = 0.3
    max_area_frac: float = 4.0
    min_roundness: float = 0.6  # blob area over its enclosing circle's (a disc seen 50 deg off-axis: 0.64)
    # how far beyond the table's edges to look: a raised marker appears farther out than the tool
    search_margin_cm: float = 12.0

    def __post_init__(self) -> None:
        if not self.diameter_cm > 0:
            raise ValueError(f"marker diameter {self.diameter_cm} cm must be positive")
        if not 0 < self.min_area_frac < self.max_area_frac:
            raise ValueError(f"need 0 < min_area_frac < max_area_frac, got {self.min_area_frac}, {self.max_area_frac}")


@dataclass(frozen=True)
class MarkerDetection:
    pixel: tuple[float, float]  # blob centroid, full-resolution pixels
    plane_cm: tuple[float, float]  # the viewing ray's intersection with the table plane, W cm
    area_px: float


class MarkerDetector:
    """Finds marker-coloured round blobs over the table and a margin around it (a raised marker
    appears beyond the tool, so near an edge it may appear beyond the table)."""

    def __init__(self, calib: Calibration, config: MarkerConfig = MarkerConfig()) -> None:
        self.calib, self.config = calib, config
        r_px = config.diameter_cm / 2.0 * calib.px_per_cm()
        self.expected_area = math.pi * r_px * r_px
        w, h = calib.resolution
        m = config.search_margin_cm
        tw, th = calib.table_size_cm
        grown = calib.table_to_pixel(np.array([[-m, -m], [tw + m, -m], [tw + m, th + m], [-m, th + m]]))
        self.search = np.zeros((h, w), np.uint8)
        cv2.fillPoly(self.search, [np.round(grown).astype(np.int32)], 255)

    def detect(self, image: np.ndarray) -> list[MarkerDetection]:
        """Every plausible marker blob, largest first."""
        w, h = self.calib.resolution
        if image.ndim != 3 or image.shape[2] != 3 or image.shape[:2] != (h, w):
            raise ValueError(f"expected a {w}x{h} BGR image (the calibration's resolution), got shape {image.shape}")
        mask = cv2.bitwise_and(self.config.hsv.mask(cv2.cvtColor(image, cv2.COLOR_BGR2HSV)), self.search)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        lo, hi = self.config.min_area_frac * self.expected_area, self.config.max_area_frac * self.expected_area
        out = []
        for i in range(1, n):
            area = float(stats[i, cv2.CC_STAT_AREA])
            if lo <= area <= hi and self._round(labels, stats[i], i) >= self.config.min_roundness:
                u, v = (float(c) for c in centroids[i])
                x, y = self.calib.pixel_to_table(np.array([[u, v]]))[0]
                out.append(MarkerDetection((u, v), (float(x), float(y)), area))
        return sorted(out, key=lambda d: -d.area_px)

    @staticmethod
    def _round(labels: np.ndarray, stat: np.ndarray, i: int) -> float:
        """Blob area over the area of its smallest enclosing circle (1 for a disc)."""
        x, y, bw, bh, area = (int(v) for v in stat)
        vv, uu = np.nonzero(labels[y:y + bh, x:x + bw] == i)
        _, radius = cv2.minEnclosingCircle(np.column_stack([uu, vv]).astype(np.float32))
        return area / (math.pi * (radius + 0.5) ** 2)


def camera_nadir_cm(calib: Calibration) -> tuple[tuple[float, float], bool]:
    """The point of the table straight below the camera, and whether it is known (from the camera
    centre in the calibration) rather than assumed (the image centre, right for an overhead camera)."""
    if calib.camera_center_cm is not None:
        return (float(calib.camera_center_cm[0]), float(calib.camera_center_cm[1])), True
    w, h = calib.resolution
    x, y = calib.pixel_to_table(np.array([[(w - 1) / 2.0, (h - 1) / 2.0]]))[0]
    return (float(x), float(y)), False
