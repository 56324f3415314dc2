"""The camera frame for the page: scaled down, the tracked beacons and their states drawn on it, JPEG."""
from __future__ import annotations

import base64
from dataclasses import replace
from typing import Sequence

import cv2
import numpy as np

from ..beacons import BeaconState, Visibility
from ..camera.annotate import KIND_BGR
from ..camera.sources import Frame

MAX_WIDTH_PX = 640
JPEG_QUALITY = 75


def frame_jpeg(frame: Frame, states: Sequence[BeaconState], max_width: int = MAX_WIDTH_PX,
               quality: int = JPEG_QUALITY) -> bytes:
    image = frame.image
    k = min(1.0, max_width / image.shape[1])
    if k < 1.0:
        image = cv2.resize(image, (round(image.shape[1] * k), round(image.shape[0] * k)), interpolation=cv2.INTER_AREA)
    image = draw_states(image, [replace(s, pixel=(s.pixel[0] * k, s.pixel[1] * k)) for s in states])
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("could not encode the camera frame as JPEG")
    return buf.tobytes()


def draw_states(image: np.ndarray, states: Sequence[BeaconState]) -> np.ndarray:
    """A ring per tracked beacon (thin when it has disappeared) and a small "#id state" label."""
    out = image.copy()
    radius = max(6, round(0.03 * image.shape[1]))
    for s in states:
        c = (round(s.pixel[0]), round(s.pixel[1]))
        colour = KIND_BGR.get(s.kind, (255, 255, 255))
        cv2.circle(out, c, radius, colour, 1 if s.visibility is Visibility.DISAPPEARED else 2, cv2.LINE_AA)
        label, at = f"#{s.id} {s.visibility.value}", (c[0] + radius + 3, c[1] + 4)
        cv2.putText(out, label, at, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, label, at, cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    return out


def frame_data_url(frame: Frame, states: Sequence[BeaconState]) -> dict:
    data = base64.b64encode(frame_jpeg(frame, states)).decode()
    return {"src": "data:image/jpeg;base64," + data, "t": round(float(frame.t), 3), "index": int(frame.index)}
