"""Bird's-eye renderer for the virtual camera, and ground truth for the camera tests.

Pure numpy/OpenCV, self-contained (the emulator must not import camera code).

Geometry
--------
The table frame W is the project's: origin at the table's bottom-right corner as the camera sees
it, +x along the bottom edge toward the bottom-left corner, +y toward the top-right corner, in cm.
For rendering, W gets a third axis z pointing *down into* the table (that makes W right-handed
and the overhead camera a plain rotation of it). The table top is the plane z = 0; a ball of
radius r resting on it at (x, y) has its centre at (x, y, -r).

"The beacon position" is the ball's resting point (x, y) in W: the vertical projection of its
centre onto the table. Its ground-truth *pixel* is the image of the ball's centre (not of the
contact point, which the ball hides). A detector that maps the blob centroid through the table
plane must correct for the parallax of the centre's height r (see neucf_hw.camera.detect).

The camera is a distortion-free pinhole. Placement: the optical axis passes through ``look_at_cm``
(default: table centre); the camera centre is ``height_cm`` above the table; ``tilt_deg`` tilts the
axis away from vertical (camera moved toward the side ``tilt_azimuth_deg`` points away from:
azimuth 0 puts the camera over the bottom edge side looking toward +y); ``yaw_deg`` rotates the
camera about its optical axis. With yaw = tilt = 0 the W origin appears at the image bottom-right.
Pixel coordinates follow OpenCV: (u, v), pixel centres at integers.
"""
from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np
from neucf_hw.geometry import BALL_DIAMETER_CM, TABLE_SIZE_CM


Box = tuple[int, int, int, int]  # pixels x0, y0, x1, y1 (end exclusive)

#: BGR colours of the two beacon kinds (OpenCV hue ~ 11 for orange, ~ 57 for green).
BALL_BGR = {"target": (20, 115, 245), "stop": (55, 170, 40)}

#: The camera's tilt from vertical (tilt_deg) must stay inside (-MAX_TILT_DEG, MAX_TILT_DEG) degrees.
MAX_TILT_DEG = 80.0


@dataclass(frozen=True)
class CameraModel:
    width: int = 1920
    height: int = 1080
    fx: float = 1400.0
    fy: float = 1400.0
    cx: float | None = None  # default: image centre
    cy: float | None = None
    height_cm: float = 100.0  # camera centre above the table top
    look_at_cm: tuple[float, float] | None = None  # default: table centre
    yaw_deg: float = 0.0
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")
        if self.height_cm <= 0:
            raise ValueError(f"height_cm must be positive, got {self.height_cm}")
        if not -MAX_TILT_DEG < self.tilt_deg < MAX_TILT_DEG:
            raise ValueError(f"tilt_deg must be within (-{MAX_TILT_DEG:g}, {MAX_TILT_DEG:g}), got {self.tilt_deg}")

    @property
    def principal_point(self) -> tuple[float, float]:
        cx = (self.width - 1) / 2.0 if self.cx is None else self.cx
        cy = (self.height - 1) / 2.0 if self.cy is None else self.cy
        return cx, cy

    def intrinsics(self) -> np.ndarray:
        cx, cy = self.principal_point
        return np.array([[self.fx, 0.0, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])

    def pose(self, table_size_cm: tuple[float, float] = TABLE_SIZE_CM) -> tuple[np.ndarray, np.ndarray]:
        """(R, C): rotation W -> camera (rows are the camera axes in W) and camera centre in W."""
        tx, ty = self.look_at_cm if self.look_at_cm is not None else (
            table_size_cm[0] / 2.0, table_size_cm[1] / 2.0)
        t, a = math.radians(self.tilt_deg), math.radians(self.tilt_azimuth_deg)
        # horizontal direction the camera looks toward; azimuth 0 = +y
        hx, hy = -math.sin(a), math.cos(a)
        d = np.array([math.sin(t) * hx, math.sin(t) * hy, math.cos(t)])
        down_hint = np.array([0.0, -1.0, 0.0])  # image "down" is -y for the overhead camera
        y_c = down_hint - down_hint.dot(d) * d
        y_c /= np.linalg.norm(y_c)
        x_c = np.cross(y_c, d)
        cyaw, syaw = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        x_r = cyaw * x_c + syaw * y_c
        y_r = -syaw * x_c + cyaw * y_c
        R = np.vstack([x_r, y_r, d])
        C = np.array([tx, ty, 0.0]) - (self.height_cm / math.cos(t)) * d
        return R, C

    def table_homography(self, table_size_cm: tuple[float, float] = TABLE_SIZE_CM) -> np.ndarray:
        """3x3 homography mapping table-plane W points (x, y, 1) in cm to pixels."""
        R, C = self.pose(table_size_cm)
        tvec = -R @ C
        H = self.intrinsics() @ np.column_stack([R[:, 0], R[:, 1], tvec])
        return H / H[2, 2]

    def project(self, points_w: np.ndarray, table_size_cm: tuple[float, float] = TABLE_SIZE_CM) -> np.ndarray:
        """Project Nx3 W points (z down, cm) to Nx2 pixels."""
        R, C = self.pose(table_size_cm)
        pc = (np.asarray(points_w, float).reshape(-1, 3) - C) @ R.T
        if np.any(pc[:, 2] <= 0):
            raise ValueError("point behind the camera")
        uv = pc[:, :2] / pc[:, 2:3]
        cx, cy = self.principal_point
        return np.column_stack([uv[:, 0] * self.fx + cx, uv[:, 1] * self.fy + cy])


@dataclass(frozen=True)
class Ball:
    kind: str  # "target" (orange) or "stop" (green); BeaconKind values compare equal
    x_cm: float
    y_cm: float
    diameter_cm: float = BALL_DIAMETER_CM


@dataclass(frozen=True)
class RenderOptions:
    noise_sigma: float = 0.0  # Gaussian noise, grey levels
    shadows: bool = False
    clutter: bool = False  # textured, cluttered floor around the table (else plain dark floor)
    gradient: float = 0.0  # lighting gradient: brightness varies by +-gradient/2 across the image
    gradient_angle_deg: float = 30.0
    light_azimuth_deg: float = 135.0  # light direction (in W's xy plane) for shading and shadows
    light_elevation_deg: float = 55.0
    table_bgr: tuple[int, int, int] = (200, 212, 218)
    floor_bgr: tuple[int, int, int] = (60, 66, 72)
    arm_bgr: tuple[int, int, int] = (42, 42, 46)
    seed: int = 0


@dataclass(frozen=True)
class Marker:
    """A flat coloured disc facing up (the calibration cap on the tool), ``height_cm`` above the table."""
    x_cm: float
    y_cm: float
    height_cm: float
    diameter_cm: float = 4.0
    bgr: tuple[int, int, int] = (200, 60, 210)


@dataclass(frozen=True)
class Scene:
    beacons: Sequence[Ball] = ()
    table_size_cm: tuple[float, float] = TABLE_SIZE_CM
    end_effector_cm: tuple[float, float] | None = None  # draws the arm silhouette when set
    arm_base_cm: tuple[float, float] = (26.0, -14.0)
    arm_width_cm: float = 6.0
    marker: Marker | None = None  # drawn over the arm
    #: Distance between the gripper's finger pads (cm); draws the fingers when set (with the arm).
    gripper_gap_cm: float | None = None
    gripper_axis_deg: float = 0.0  # direction in W along which the fingers open (0 = +x)
    finger_pad_cm: tuple[float, float] = (1.0, 2.0)  # pad size along and across that direction


@dataclass
class Rendered:
    image: np.ndarray  # BGR uint8
    table_corners_px: np.ndarray  # 4x2: bottom-right (W origin), bottom-left, top-left, top-right
    beacon_px: np.ndarray  # Nx2: image of each ball's centre (order of Scene.beacons)
    beacon_cm: np.ndarray  # Nx2: each ball's resting point in W
    homography: np.ndarray = field(repr=False)  # table plane W cm -> pixel
    camera_center_cm: np.ndarray = field(repr=False)  # W, z down (so z = -height)
    marker_px: np.ndarray | None = None  # image of the marker's centre, when the scene has one


_NOISE_BAND_ROWS = 128  # rows of a frame the noise is added to at a time (see Renderer._finish)


def table_corners_cm(table_size_cm: tuple[float, float]) -> np.ndarray:
    w, h = table_size_cm
    return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])


def _apply_h(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.column_stack([pts, np.ones(len(pts))]) @ H.T
    return p[:, :2] / p[:, 2:3]


def _poly(pts: np.ndarray, shift: int = 8) -> np.ndarray:
    # OpenCV draws integer points at pixel centres; shift gives sub-pixel vertices
    return np.round(pts * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)


def _convex_coverage(poly: np.ndarray, h: int, w: int) -> np.ndarray:
    """Anti-aliased coverage (0..1, float32) of a convex polygon, exact for straight edges.

    OpenCV's LINE_AA fill is off by up to half a pixel; ground truth needs better.
    """
    cov = np.zeros((h, w), np.float32)
    lo = np.maximum(np.floor(poly.min(axis=0)) - 2, 0).astype(int)
    hi = np.minimum(np.ceil(poly.max(axis=0)) + 3, [w, h]).astype(int)
    if np.any(hi <= lo):
        return cov
    vv, uu = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float64)
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    sign = 1.0 if area > 0 else -1.0
    d = np.full(uu.shape, np.inf)
    for p, q in zip(poly, np.roll(poly, -1, axis=0)):
        e = (q - p) / np.linalg.norm(q - p)
        # signed distance, positive inside (for a polygon with positive area in u-v coordinates)
        d = np.minimum(d, sign * ((uu - p[0]) * e[1] - (vv - p[1]) * e[0]) * -1.0)
    cov[lo[1]:hi[1], lo[0]:hi[0]] = np.clip(d + 0.5, 0.0, 1.0)
    return cov


class Renderer:
    """Renders frames of one camera over one table; the static background is built once."""

    def __init__(self, camera: CameraModel = CameraModel(),
                 table_size_cm: tuple[float, float] = TABLE_SIZE_CM,
                 options: RenderOptions = RenderOptions()) -> None:
        if table_size_cm[0] <= 0 or table_size_cm[1] <= 0:
            raise ValueError(f"table size must be positive, got {table_size_cm}")
        self.camera, self.table_size_cm, self.options = camera, tuple(map(float, table_size_cm)), options
        self.R, self.C = camera.pose(self.table_size_cm)
        self.K = camera.intrinsics()
        self.H = camera.table_homography(self.table_size_cm)
        self.corners_px = _apply_h(self.H, table_corners_cm(self.table_size_cm))
        self._rng = np.random.default_rng(options.seed)
        self._frame = 0
        h, w = camera.height, camera.width
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
        a = math.radians(options.gradient_angle_deg)
        self.gain = (1.0 + options.gradient * ((uu / w - 0.5) * math.cos(a) + (vv / h - 0.5) * math.sin(a))
                     ).astype(np.float32)
        self.background = self._background()
        self._balls_key: tuple[Ball, ...] | None = None  # see _with_balls
        self._balls_img, self._balls_centres = self.background, []
        self._work = self.background.copy()  # see render
        self._lock = threading.Lock()  # one frame at a time: frames share _work
        self._noise_pos = self._noise_neg = None
        if options.noise_sigma > 0:
            pad = 32
            n = self._rng.standard_normal((h + pad, w + pad, 3), dtype=np.float32) * options.noise_sigma
            n = np.round(n)
            self._noise_pos = np.clip(n, 0, 255).astype(np.uint8)
            self._noise_neg = np.clip(-n, 0, 255).astype(np.uint8)
        el, az = math.radians(options.light_elevation_deg), math.radians(options.light_azimuth_deg)
        # unit vector from a surface point toward the light (z down, so "up" is -z)
        self.light_w = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])
        self.light_c = self.R @ self.light_w

    # -- static parts -----------------------------------------------------------------------
    def _background(self) -> np.ndarray:
        o, cam, rng = self.options, self.camera, self._rng
        h, w = cam.height, cam.width
        img = np.empty((h, w, 3), np.uint8)
        img[:] = o.floor_bgr
        if o.clutter:
            small = rng.integers(0, 60, (h // 24 + 2, w // 24 + 2, 3), dtype=np.uint8)
            tex = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
            img = cv2.add(cv2.subtract(img, np.full_like(img, 30)), tex)
            for _ in range(90):
                col = tuple(int(c) for c in rng.integers(20, 150, 3))
                kind = rng.integers(0, 3)
                p = (int(rng.integers(0, w)), int(rng.integers(0, h)))
                if kind == 0:
                    q = (p[0] + int(rng.integers(-160, 160)), p[1] + int(rng.integers(-160, 160)))
                    cv2.rectangle(img, p, q, col, -1, cv2.LINE_AA)
                elif kind == 1:
                    cv2.circle(img, p, int(rng.integers(8, 90)), col, -1, cv2.LINE_AA)
                else:
                    q = (p[0] + int(rng.integers(-400, 400)), p[1] + int(rng.integers(-400, 400)))
                    cv2.line(img, p, q, col, int(rng.integers(2, 14)), cv2.LINE_AA)
        table = np.empty_like(img)
        table[:] = o.table_bgr
        if o.clutter:  # a faint grain on the table top too
            grain = rng.integers(0, 10, (h // 40 + 2, w // 40 + 2, 1), dtype=np.uint8)
            grain = cv2.resize(grain, (w, h), interpolation=cv2.INTER_CUBIC)
            table = cv2.subtract(table, cv2.merge([grain, grain, grain]))
        a = _convex_coverage(self.corners_px, h, w)[..., None]
        out = img.astype(np.float32) * (1.0 - a) + table.astype(np.float32) * a
        out *= self.gain[..., None]
        return np.clip(out, 0, 255).astype(np.uint8)

    # -- per frame --------------------------------------------------------------------------
    def _roi(self, center: np.ndarray, radius: float) -> tuple[int, int, int, int] | None:
        cam = self.camera
        x0, y0 = int(math.floor(center[0] - radius)), int(math.floor(center[1] - radius))
        x1, y1 = int(math.ceil(center[0] + radius)) + 1, int(math.ceil(center[1] + radius)) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cam.width), min(y1, cam.height)
        return None if x0 >= x1 or y0 >= y1 else (x0, y0, x1, y1)

    def _shadow(self, img: np.ndarray, ball: Ball) -> None:
        r = ball.diameter_cm / 2.0
        lw = self.light_w
        if lw[2] >= -1e-6:
            return
        s = r / -lw[2]
        cx, cy = ball.x_cm - s * lw[0], ball.y_cm - s * lw[1]
        horiz = lw[:2] / (np.linalg.norm(lw[:2]) + 1e-12)
        perp = np.array([-horiz[1], horiz[0]])
        th = np.linspace(0, 2 * math.pi, 48, endpoint=False)
        major = r / max(math.sin(math.radians(self.options.light_elevation_deg)), 0.2)
        pts = (np.array([cx, cy]) + np.outer(np.cos(th) * major, horiz) + np.outer(np.sin(th) * r, perp))
        px = _apply_h(self.H, pts)
        lo, hi = px.min(axis=0) - 12, px.max(axis=0) + 12
        roi = self._roi((lo + hi) / 2, float(np.max(hi - lo) / 2))
        if roi is None:
            return
        x0, y0, x1, y1 = roi
        m = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(m, [_poly(px - [x0, y0])], 255, cv2.LINE_AA, shift=8)
        m = cv2.GaussianBlur(m, (0, 0), 3.0).astype(np.float32) * (0.45 / 255.0)
        sub = img[y0:y1, x0:x1].astype(np.float32) * (1.0 - m)[..., None]
        img[y0:y1, x0:x1] = sub.astype(np.uint8)

    def _ball(self, img: np.ndarray, ball: Ball) -> np.ndarray:
        r = ball.diameter_cm / 2.0
        S = self.R @ (np.array([ball.x_cm, ball.y_cm, -r]) - self.C)
        if S[2] <= r:
            raise ValueError(f"ball at ({ball.x_cm}, {ball.y_cm}) is not in front of the camera")
        fx, fy = self.camera.fx, self.camera.fy
        cx, cy = self.camera.principal_point
        centre = np.array([fx * S[0] / S[2] + cx, fy * S[1] / S[2] + cy])
        dist = float(np.linalg.norm(S))
        rad_px = max(fx, fy) * r / math.sqrt(max(dist * dist - r * r, 1e-9)) * (dist / S[2]) ** 2 + 4
        roi = self._roi(centre, rad_px)
        if roi is None:
            return centre
        x0, y0, x1, y1 = roi
        vv, uu = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        d = np.stack([(uu - cx) / fx, (vv - cy) / fy, np.ones_like(uu)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        proj = d @ S.astype(np.float32)
        perp2 = np.maximum(dist * dist - proj * proj, 0.0)
        perp = np.sqrt(perp2)
        cover = np.clip((r - perp) * (fx / np.maximum(proj, 1e-3)) + 0.5, 0.0, 1.0)
        thit = proj - np.sqrt(np.maximum(r * r - perp2, 0.0))
        n = (thit[..., None] * d - S.astype(np.float32)) / r
        lam = np.maximum(n @ self.light_c.astype(np.float32), 0.0)
        half = self.light_c.astype(np.float32)[None, None, :] - d
        half /= np.linalg.norm(half, axis=-1, keepdims=True) + 1e-9
        spec = np.maximum(np.sum(n * half, axis=-1), 0.0) ** 40 * 0.35
        shade = (0.40 + 0.75 * lam) * self.gain[y0:y1, x0:x1]
        base = np.array(BALL_BGR.get(str(getattr(ball.kind, "value", ball.kind)), (128, 128, 128)),
                        np.float32)
        col = base[None, None, :] * shade[..., None] + (255.0 * spec)[..., None]
        sub = img[y0:y1, x0:x1].astype(np.float32)
        a = cover[..., None]
        img[y0:y1, x0:x1] = np.clip(sub * (1 - a) + col * a, 0, 255).astype(np.uint8)
        return centre

    def _arm(self, img: np.ndarray, scene: Scene, dirty: list[Box]) -> None:
        """Draw the arm's silhouette (and the fingers); the box it may touch goes to ``dirty`` first."""
        if scene.end_effector_cm is None:
            return
        pts = _apply_h(self.H, np.array([scene.arm_base_cm, scene.end_effector_cm], float))
        px_per_cm = math.sqrt(abs(np.linalg.det(self.H[:2, :2])))  # rough, for line width only
        width = max(int(round(scene.arm_width_cm * px_per_cm)), 1)
        fingers = self._finger_polygons(scene) if scene.gripper_gap_cm is not None else []
        # the thick line reaches width/2 from its axis and the cap 0.6 width from the tool, anti-aliasing
        # one pixel more: a margin of width + 3 pixels holds all of it
        dirty.append(self._box(np.vstack([pts, *fingers]), width + 3.0))
        p = _poly(pts, shift=4).reshape(-1, 2)
        col = self.options.arm_bgr
        cv2.line(img, tuple(map(int, p[0])), tuple(map(int, p[1])), col, width, cv2.LINE_AA, shift=4)
        cv2.circle(img, tuple(map(int, p[1])), int(round(0.6 * width * 16)), col, -1, cv2.LINE_AA, shift=4)
        for poly in fingers:
            cv2.fillPoly(img, [_poly(poly)], col, cv2.LINE_AA, shift=8)

    def _finger_polygons(self, scene: Scene) -> list[np.ndarray]:
        """Two finger pads (rectangles on the table plane, as pixel polygons), gap_cm apart along the
        gripper axis."""
        a = math.radians(scene.gripper_axis_deg)
        axis, across = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        along_cm, across_cm = scene.finger_pad_cm
        centre = np.asarray(scene.end_effector_cm, float)
        out = []
        for side in (-1.0, 1.0):
            c = centre + side * (scene.gripper_gap_cm / 2.0 + along_cm / 2.0) * axis
            corners = [c + sx * along_cm / 2.0 * axis + sy * across_cm / 2.0 * across
                       for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            out.append(_apply_h(self.H, np.array(corners)))
        return out

    def _box(self, px: np.ndarray, margin: float) -> Box:
        """The pixel box (x0, y0, x1, y1, clipped to the image) holding the points ``px`` grown by ``margin``."""
        lo, hi = np.floor(px.min(axis=0) - margin), np.ceil(px.max(axis=0) + margin) + 1
        w, h = self.camera.width, self.camera.height
        x0, y0 = int(min(max(lo[0], 0), w)), int(min(max(lo[1], 0), h))
        return x0, y0, int(min(max(hi[0], x0), w)), int(min(max(hi[1], y0), h))

    def _marker(self, img: np.ndarray, marker: Marker, dirty: list[Box]) -> np.ndarray:
        """Draw the disc (exact anti-aliased coverage of its projected outline); returns the image of its centre."""
        th = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
        r = marker.diameter_cm / 2.0
        rim = np.column_stack([marker.x_cm + r * np.cos(th), marker.y_cm + r * np.sin(th),
                               np.full(th.shape, -marker.height_cm)])
        centre = self.camera.project(np.array([[marker.x_cm, marker.y_cm, -marker.height_cm]]), self.table_size_cm)[0]
        px = self.camera.project(rim, self.table_size_cm)
        roi = self._roi(centre, float(np.max(np.linalg.norm(px - centre, axis=1))) + 3)
        if roi is None:
            return centre
        dirty.append(roi)
        x0, y0, x1, y1 = roi
        cover = _convex_coverage(px - [x0, y0], y1 - y0, x1 - x0)[..., None]
        col = np.array(marker.bgr, np.float32)[None, None, :] * self.gain[y0:y1, x0:x1, None]
        sub = img[y0:y1, x0:x1].astype(np.float32)
        img[y0:y1, x0:x1] = np.clip(sub * (1 - cover) + col * cover, 0, 255).astype(np.uint8)
        return centre

    def _with_balls(self, balls: tuple[Ball, ...]) -> list[np.ndarray]:
        """Make ``_balls_img`` the background with the balls and their shadows (and ``_work`` a copy
        of it); returns the balls' centre pixels. The balls stay put between scene changes, so the
        composite is kept (the same pixels as drawing them again); only the arm and the noise are
        drawn every frame."""
        if self._balls_key != balls:
            img = self.background.copy()
            if self.options.shadows:
                for b in balls:
                    self._shadow(img, b)
            self._balls_centres = [self._ball(img, b) for b in balls]
            self._balls_img, self._work, self._balls_key = img, img.copy(), balls
        return [c.copy() for c in self._balls_centres]

    def _noise_offsets(self) -> tuple[int, int, int, int] | None:
        """Where this frame's noise is cut from the padded noise images (None: no noise)."""
        if self._noise_pos is None:
            return None
        ox, oy = (int(v) for v in self._rng.integers(0, 32, 2))
        qx, qy = (int(v) for v in self._rng.integers(0, 32, 2))
        return ox, oy, qx, qy

    def _finish(self, src: np.ndarray, dst: np.ndarray, offsets: tuple[int, int, int, int] | None) -> None:
        """``dst`` = ``src`` with this frame's noise (added, then subtracted, saturating)."""
        if offsets is None:
            np.copyto(dst, src)
            return
        h, w = self.camera.height, self.camera.width
        ox, oy, qx, qy = offsets
        for y0 in range(0, h, _NOISE_BAND_ROWS):  # band by band: the subtraction finds the sums in the cache
            y1 = min(y0 + _NOISE_BAND_ROWS, h)
            band = dst[y0:y1]
            cv2.add(src[y0:y1], self._noise_pos[oy + y0:oy + y1, ox:ox + w], dst=band)
            cv2.subtract(band, self._noise_neg[qy + y0:qy + y1, qx:qx + w], dst=band)

    def render(self, scene: Scene = Scene(), out: np.ndarray | None = None) -> Rendered:
        """One frame of ``scene``; its image is written into ``out`` (an HxWx3 uint8 array, e.g. a
        shared-memory slot) when given, else into a new array.

        The arm and the marker are drawn on ``_work``, a copy of the balls' composite, the noise is
        added from it into the image, and the boxes they were drawn in are then copied back from
        the composite: the same pixels as drawing on a fresh copy, without copying the frame."""
        if tuple(map(float, scene.table_size_cm)) != self.table_size_cm:
            raise ValueError(f"scene table {scene.table_size_cm} != renderer table {self.table_size_cm}")
        shape = (self.camera.height, self.camera.width, 3)
        if out is not None and (out.shape != shape or out.dtype != np.uint8):
            raise ValueError(f"out must be a {shape} uint8 array, got {out.shape} {out.dtype}")
        with self._lock:
            centres = self._with_balls(tuple(scene.beacons))
            img = np.empty(shape, np.uint8) if out is None else out
            work, dirty = self._work, []
            try:
                self._arm(work, scene, dirty)
                marker_px = None if scene.marker is None else self._marker(work, scene.marker, dirty)
                self._finish(work, img, self._noise_offsets())
            finally:
                for x0, y0, x1, y1 in dirty:
                    work[y0:y1, x0:x1] = self._balls_img[y0:y1, x0:x1]
            self._frame += 1
        return Rendered(
            image=img,
            table_corners_px=self.corners_px.copy(),
            beacon_px=np.array(centres, float).reshape(-1, 2),
            beacon_cm=np.array([[b.x_cm, b.y_cm] for b in scene.beacons], float).reshape(-1, 2),
            homography=self.H.copy(),
            camera_center_cm=self.C.copy(),
            marker_px=marker_px,
        )


@functools.lru_cache(maxsize=8)
def _cached_renderer(camera: CameraModel, table_size_cm: tuple[float, float], options: RenderOptions) -> Renderer:
    return Renderer(camera, table_size_cm, options)


def render(scene: Scene = Scene(), camera: CameraModel = CameraModel(),
           options: RenderOptions = RenderOptions()) -> Rendered:
    """Render one frame (the renderer for this camera/table/options is built once and cached)."""
    return _cached_renderer(camera, tuple(map(float, scene.table_size_cm)), options).render(scene)
