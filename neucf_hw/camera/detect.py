"""Beacon detection: coloured balls on the table -> pixel centroids and W positions (cm).

Pipeline (per frame):
1. Crop the table's region of interest (the calibrated table grown by one ball diameter, so balls
   on an edge are whole) and downscale it (bilinear) so a ball is ~16 px across.
2. HSV masks per colour (OpenCV hue 0-179), optionally AND a difference mask against an
   empty-table reference frame; a 3x3 opening; connected components.
3. Area filter. The paper drops regions "less than 15% of the image plane", which cannot be
   meant literally for 7.5 cm balls (one covers ~0.5% of a 1080p frame). Instead a blob is kept
   when its area is between ``min_area_frac`` and ``max_area_frac`` of the area a ball should
   have given the calibration's pixels/cm (defaults 0.3 and 1.7: a ball half hidden by the arm is
   kept, two touching balls of one colour are not mistaken for one).
4. Each kept blob is refined at full resolution in a small ROI (mask centroid), mapped to W with
   the calibration and corrected for the parallax of the ball centre's height; blobs whose centre
   lies outside the table (beyond ``table_margin_cm``), or that lie mostly off the table polygon in
   the image (``min_on_table_frac``), are dropped as floor clutter.

Default colour ranges (H, S, V) lower..upper:
    target (orange): (3, 110, 60)..(24, 255, 255)
    stop (green):    (38, 70, 40)..(88, 255, 255)
A range whose lower hue exceeds its upper hue wraps through 0 (for red).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import cv2
import numpy as np

from ..beacons import BeaconKind
from .calibration import Calibration


@dataclass(frozen=True)
class HsvRange:
    lower: tuple[int, int, int]
    upper: tuple[int, int, int]

    def __post_init__(self) -> None:
        for name, t in (("lower", self.lower), ("upper", self.upper)):
            if len(t) != 3 or not 0 <= t[0] <= 179 or not all(0 <= v <= 255 for v in t[1:]):
                raise ValueError(f"HSV {name} {t} out of range (hue 0-179, saturation/value 0-255)")

    @functools.cached_property
    def _bounds(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The inRange bounds: one pair, or two for a range that wraps through hue 0."""
        lo, hi = np.array(self.lower, np.uint8), np.array(self.upper, np.uint8)
        if self.lower[0] <= self.upper[0]:
            return [(lo, hi)]
        return [(lo, np.array([179, hi[1], hi[2]], np.uint8)), (np.array([0, lo[1], lo[2]], np.uint8), hi)]

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        masks = [cv2.inRange(hsv, lo, hi) for lo, hi in self._bounds]
        return masks[0] if len(masks) == 1 else cv2.bitwise_or(*masks)


_OPENING = np.ones((3, 3), np.uint8)  # the masks' 3x3 opening


def _coarse_interpolation(factor: int) -> int:
    """The bilinear downscale by an integer ``factor``. For an odd factor each coarse pixel's
    source point, ((x + 0.5) f - 0.5), is a pixel centre, so bilinear is the pixel itself: the
    same image as INTER_NEAREST_EXACT, which reads a third of the rows and takes half the time."""
    return cv2.INTER_NEAREST_EXACT if factor % 2 else cv2.INTER_LINEAR

DEFAULT_COLORS: Mapping[BeaconKind, HsvRange] = {
    BeaconKind.TARGET: HsvRange((3, 110, 60), (24, 255, 255)),
    BeaconKind.STOP: HsvRange((38, 70, 40), (88, 255, 255)),
}


@dataclass(frozen=True)
class DetectorConfig:
    colors: Mapping[BeaconKind, HsvRange] = field(default_factory=lambda: dict(DEFAULT_COLORS))
    min_area_frac: float = 0.3
    max_area_frac: float = 1.7
    table_margin_cm: float = 1.0
    coarse_ball_px: float = 16.0  # ball diameter in the downscaled detection image
    reference_threshold: int = 30  # grey-level difference from the empty-table frame
    min_on_table_frac: float = 0.25  # share of a blob that must lie over the table polygon

    def __post_init__(self) -> None:
        if not 0 < self.min_area_frac < self.max_area_frac:
            raise ValueError(f"need 0 < min_area_frac < max_area_frac, got {self.min_area_frac}, "
                             f"{self.max_area_frac}")
        if self.coarse_ball_px < 6:
            raise ValueError(f"coarse_ball_px must be >= 6, got {self.coarse_ball_px}")


@dataclass(frozen=True)
class Detection:
    kind: BeaconKind
    pixel: tuple[float, float]  # blob centroid (image of the ball's centre), full-resolution pixels
    table_cm: tuple[float, float]  # ball's resting point in W
    area_px: float


OUTLINE_REACH = 4.0  # the table's image (grown by a ball) may reach this many frame sizes beyond the frame


def _grown_outline_px(calib: Calibration) -> np.ndarray:
    """The table grown by one ball diameter on every side, in pixels. ValueError when the calibration
    maps it to no sensible place in the frame (the loader's checks keep the corners near the frame;
    this keeps a steep homography's view of the table's surroundings from overflowing the masks)."""
    m = calib.ball_diameter_cm
    tw, th = calib.table_size_cm
    w, h = calib.resolution
    grown = np.array([[-m, -m], [tw + m, -m], [tw + m, th + m], [-m, th + m]])
    with np.errstate(all="ignore"):
        poly = calib.table_to_pixel(grown)
    if not np.all(np.isfinite(poly)) or np.abs(poly).max() > OUTLINE_REACH * max(w, h):
        raise ValueError(f"the calibration maps the table and a ball's width around it far outside its {w}x{h} "
                         f"frame: recalibrate")
    return poly


class BeaconDetector:
    """Detector bound to one calibration (precomputes the table ROI and scales)."""

    def __init__(self, calib: Calibration, config: DetectorConfig = DetectorConfig(),
                 reference: np.ndarray | None = None) -> None:
        self.calib, self.config = calib, config
        w, h = calib.resolution
        tw, th = calib.table_size_cm
        poly = _grown_outline_px(calib)
        x0, y0 = np.floor(poly.min(axis=0)).astype(int)
        x1, y1 = np.ceil(poly.max(axis=0)).astype(int) + 1
        self.roi = (max(x0, 0), max(y0, 0), min(x1, w), min(y1, h))
        rx0, ry0, rx1, ry1 = self.roi
        if rx0 >= rx1 or ry0 >= ry1:
            raise ValueError("the calibrated table lies outside the image")
        self.ball_radius_px = calib.ball_radius_px()
        self.expected_area = math.pi * self.ball_radius_px ** 2
        self.factor = max(1, int(2 * self.ball_radius_px // config.coarse_ball_px))
        f = self.factor
        self.coarse_size = ((rx1 - rx0) // f, (ry1 - ry0) // f)
        cw, ch = self.coarse_size
        if cw < 1 or ch < 1:
            raise ValueError(f"only {rx1 - rx0}x{ry1 - ry0} px of the calibrated table (and a ball's width around "
                             f"it) lie inside the {w}x{h} image: too little to find a ball in")
        mask = np.zeros((ch, cw), np.uint8)
        cpoly = (poly - [rx0, ry0]) / f - (f - 1) / (2.0 * f)
        cv2.fillPoly(mask, [np.round(cpoly * 16).astype(np.int32)], 255, cv2.LINE_8, shift=4)
        self.table_mask = mask
        core = np.zeros_like(mask)
        cpoly = (calib.table_to_pixel(np.array([[0, 0], [tw, 0], [tw, th], [0, th]], float)) - [rx0, ry0]) / f \
            - (f - 1) / (2.0 * f)
        cv2.fillPoly(core, [np.round(cpoly * 16).astype(np.int32)], 255, cv2.LINE_8, shift=4)
        self.table_core = core
        self._ref_small: np.ndarray | None = None
        if reference is not None:
            self.set_reference(reference)

    def set_reference(self, reference: np.ndarray | None) -> None:
        """Set (or clear) the empty-table reference frame."""
        if reference is None:
            self._ref_small = None
            return
        self._check(reference)
        self._ref_small = cv2.cvtColor(self._coarse(reference), cv2.COLOR_BGR2GRAY)

    def _check(self, image: np.ndarray) -> None:
        w, h = self.calib.resolution
        if image.ndim != 3 or image.shape[2] != 3 or image.shape[:2] != (h, w):
            raise ValueError(f"expected a {w}x{h} BGR image (the calibration's resolution), "
                             f"got shape {image.shape}")

    def _coarse(self, image: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.roi
        f = self.factor
        cw, ch = self.coarse_size
        crop = image[y0:y0 + ch * f, x0:x0 + cw * f]
        # bilinear, not area averaging: 10x cheaper, and accuracy comes from the full-resolution refinement
        return crop if f == 1 else cv2.resize(crop, (cw, ch), interpolation=_coarse_interpolation(f))

    def detect(self, image: np.ndarray) -> list[Detection]:
        self._check(image)
        cfg, f = self.config, self.factor
        small = self._coarse(image)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        fg = self.table_mask
        if self._ref_small is not None:
            diff = cv2.absdiff(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), self._ref_small)
            fg = cv2.bitwise_and(fg, cv2.threshold(diff, cfg.reference_threshold, 255, cv2.THRESH_BINARY)[1])
        x0, y0 = self.roi[0], self.roi[1]
        lo_area, hi_area = cfg.min_area_frac * self.expected_area, cfg.max_area_frac * self.expected_area
        out: list[Detection] = []
        for kind, rng in cfg.colors.items():
            m = cv2.bitwise_and(rng.mask(hsv), fg)
            if not cv2.countNonZero(m):
                continue  # nothing of this colour (the usual case for one of them): no blobs to label
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _OPENING)
            # 16-bit labels: the coarse image holds far fewer blobs, and its labelling is 3x cheaper
            n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8, ltype=cv2.CV_16U)
            areas = stats[1:, cv2.CC_STAT_AREA] * (f * f)
            # loose bounds: coarse areas are rough
            for i in 1 + np.flatnonzero((areas >= lo_area * 0.6) & (areas <= hi_area * 1.5)):
                bx, by, bw, bh, area = (int(v) for v in stats[i])
                # a ball stands on the table, so much of its image covers the table; floor clutter
                # that merely reaches into the grown ROI lies outside the table polygon
                blob = labels[by:by + bh, bx:bx + bw] == i
                inside = np.count_nonzero(self.table_core[by:by + bh, bx:bx + bw][blob])
                if inside < cfg.min_on_table_frac * area:
                    continue
                det = self._refine(image, rng, kind, x0 + bx * f, y0 + by * f, bw * f, bh * f,
                                   lo_area, hi_area)
                if det is not None:
                    out.append(det)
        return out

    def _refine(self, image: np.ndarray, rng: HsvRange, kind: BeaconKind, bx: int, by: int, bw: int,
                bh: int, lo_area: float, hi_area: float) -> Detection | None:
        pad = self.factor + 3
        H, W = image.shape[:2]
        xa, ya = max(bx - pad, 0), max(by - pad, 0)
        xb, yb = min(bx + bw + pad, W), min(by + bh + pad, H)
        hsv = cv2.cvtColor(image[ya:yb, xa:xb], cv2.COLOR_BGR2HSV)
        m = rng.mask(hsv)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _OPENING)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8, ltype=cv2.CV_16U)  # a ball's ROI: few blobs
        if n <= 1:
            return None
        i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        comp = (labels == i).astype(np.uint8)
        u, v, area = self._disc_centroid(comp)
        if not lo_area <= area <= hi_area:
            return None
        u, v = xa + u, ya + v
        x, y = self.calib.ball_to_table(np.array([[u, v]]))[0]
        mg = self.config.table_margin_cm
        tw, th = self.calib.table_size_cm
        if not (-mg <= x <= tw + mg and -mg <= y <= th + mg):
            return None
        return Detection(kind=kind, pixel=(float(u), float(v)), table_cm=(float(x), float(y)), area_px=area)


    def _disc_centroid(self, comp: np.ndarray) -> tuple[float, float, float]:
        """Centroid of the blob within one expected ball radius (x1.2) of its centre.

        Starts at the distance-transform peak (the centre of the fattest disc in the blob), so
        ball-coloured clutter touching a ball at the table edge does not drag the centroid.
        """
        r = self.ball_radius_px
        dist = cv2.distanceTransform(comp, cv2.DIST_L2, 3)
        _, peak, _, (px, py) = cv2.minMaxLoc(dist)
        if peak < 0.5 * r:  # heavily occluded: take the whole blob
            m = cv2.moments(comp, binaryImage=True)
            return m["m10"] / m["m00"], m["m01"] / m["m00"], float(m["m00"])
        cx, cy = float(px), float(py)
        ys, xs = np.nonzero(comp)  # the blob's pixels: each round sums those within the radius
        R2 = (1.2 * r) ** 2
        area = 0.0
        for _ in range(3):
            inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= R2
            n = int(np.count_nonzero(inside))
            if n == 0:
                break
            # integer sums, exact: the binary image moments m10 / m00 and m01 / m00
            cx, cy, area = float(xs[inside].sum()) / n, float(ys[inside].sum()) / n, float(n)
        return cx, cy, area


def detect_beacons(image: np.ndarray, calib: Calibration, config: DetectorConfig = DetectorConfig(),
                   reference: np.ndarray | None = None) -> list[Detection]:
    """One-shot convenience; build a BeaconDetector once for a stream of frames."""
    return BeaconDetector(calib, config, reference).detect(image)


def parse_hsv_range(text: str) -> HsvRange:
    """'h,s,v-h,s,v' (e.g. '3,110,60-24,255,255') -> HsvRange."""
    try:
        lo, hi = text.split("-")
        a = tuple(int(v) for v in lo.split(","))
        b = tuple(int(v) for v in hi.split(","))
    except ValueError:
        raise ValueError(f"HSV range {text!r}: expected 'h,s,v-h,s,v', e.g. '3,110,60-24,255,255'") from None
    if len(a) != 3 or len(b) != 3:
        raise ValueError(f"HSV range {text!r}: expected 'h,s,v-h,s,v', e.g. '3,110,60-24,255,255'")
    return HsvRange(a, b)  # type: ignore[arg-type]


def colors_with(overrides: Mapping[BeaconKind, HsvRange] | None = None) -> dict[BeaconKind, HsvRange]:
    c = dict(DEFAULT_COLORS)
    c.update(overrides or {})
    return c


__all__: Sequence[str] = ("HsvRange", "DEFAULT_COLORS", "DetectorConfig", "Detection", "BeaconDetector",
                          "detect_beacons", "parse_hsv_range", "colors_with")
