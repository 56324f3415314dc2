"""Drawing overlays for checking calibration and detection by eye, and writing them to image files."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from ..beacons import BeaconKind, BeaconState, Visibility
from ..datafile import write_atomic
from .calibration import CORNER_ORDER, Calibration

KIND_BGR = {BeaconKind.TARGET: (0, 140, 255), BeaconKind.STOP: (0, 200, 0)}
_CORNER_LABEL = {"bottom_right": "BR (0,0)", "bottom_left": "BL", "top_left": "TL", "top_right": "TR"}


def draw_calibration(image: np.ndarray, calib: Calibration, grid_cm: float = 10.0) -> np.ndarray:
    """Table outline, a W grid every grid_cm and the labelled corners."""
    out = image.copy()
    tw, th = calib.table_size_cm
    for x in np.arange(0.0, tw + 1e-9, grid_cm):
        p = calib.table_to_pixel(np.array([[x, 0.0], [x, th]]))
        cv2.line(out, tuple(np.round(p[0]).astype(int)), tuple(np.round(p[1]).astype(int)), (255, 200, 0), 1,
                 cv2.LINE_AA)
    for y in np.arange(0.0, th + 1e-9, grid_cm):
        p = calib.table_to_pixel(np.array([[0.0, y], [tw, y]]))
        cv2.line(out, tuple(np.round(p[0]).astype(int)), tuple(np.round(p[1]).astype(int)), (255, 200, 0), 1,
                 cv2.LINE_AA)
    outline = calib.table_to_pixel(np.array([[0, 0], [tw, 0], [tw, th], [0, th]], float))
    cv2.polylines(out, [np.round(outline).astype(np.int32)], True, (255, 0, 255), 2, cv2.LINE_AA)
    for name, (u, v) in zip(CORNER_ORDER, calib.corners_px):
        c = (int(round(u)), int(round(v)))
        cv2.circle(out, c, 8, (0, 0, 255), 2, cv2.LINE_AA)
        cv2.putText(out, _CORNER_LABEL[name], (c[0] + 10, c[1] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                    (0, 0, 255), 2, cv2.LINE_AA)
    return out


def draw_beacons(image: np.ndarray, states: Sequence[BeaconState], radius_px: float = 40.0) -> np.ndarray:
    out = image.copy()
    for s in states:
        col = KIND_BGR.get(s.kind, (255, 255, 255))
        c = (int(round(s.pixel[0])), int(round(s.pixel[1])))
        thick = 1 if s.visibility is Visibility.DISAPPEARED else 3
        cv2.circle(out, c, int(radius_px), col, thick, cv2.LINE_AA)
        cv2.drawMarker(out, c, (255, 255, 255), cv2.MARKER_CROSS, 14, 2)
        text = f"#{s.id} {s.kind.value} ({s.table_cm[0]:.1f},{s.table_cm[1]:.1f}) {s.visibility.value}"
        cv2.putText(out, text, (c[0] + int(radius_px) + 4, c[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 4,
                    cv2.LINE_AA)
        cv2.putText(out, text, (c[0] + int(radius_px) + 4, c[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.7, col, 2,
                    cv2.LINE_AA)
    return out


# -- image files -----------------------------------------------------------------------------

def check_image_name(path: str | Path) -> Path:
    """``path`` if its suffix names an image format OpenCV writes (.png, .jpg, ...); else ValueError."""
    p = Path(path)
    if not p.suffix or not cv2.haveImageWriter(str(p)):
        raise ValueError(f"{p} is not an image file name OpenCV can write (give one ending in .png or .jpg)")
    return p


def encode_image(image: np.ndarray, path: str | Path) -> bytes:
    """The image encoded in the format ``path``'s suffix names (nothing is written)."""
    p = check_image_name(path)
    ok, buf = cv2.imencode(p.suffix, image)
    if not ok:
        raise ValueError(f"{p}: OpenCV could not encode the image as {p.suffix}")
    return buf.tobytes()


def write_image_file(path: str | Path, data: bytes) -> None:
    """Write encoded image bytes to ``path``, whole at every instant (``datafile.write_atomic``)."""
    write_atomic(path, data)
