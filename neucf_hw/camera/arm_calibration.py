"""Calibrating the table to the arm with the arm itself (``neucf calibrate-arm``), and checking it.

The arm carries its marker (a coloured cap on the tool, ``camera/marker.py``) to points spread over
the table, given in its base frame, slowly and inside a safe box; at each point, once settled, the
arm's own pose says where the tool is and the camera says where it sees the marker. ``arm_fit`` turns
the pairs into ``table_to_base``; the plane height is the mean of the arm's own heights at the points.
``run_check`` moves to a few points and reports how far the camera sees the marker from where the
arm, through the calibration file's ``table_to_base``, says it is.

This module drives devices through their interfaces (an arm driver, a frame source, a clock); the
maths is in ``arm_fit`` and the file handling in the CLI (``neucf_hw/cli/calibrate_arm.py``).
"""
from __future__ import annotations

import datetime as _dt
import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Optional, Protocol, Sequence

import numpy as np

from ..arm import ArmCommandError, ArmDriver, ArmTimeoutError, MotionResult, TableFrame
from .arm_fit import (ArmFit, Placement, camera_errors_cm, fit_arm_placement, placement_difference,
                      plane_scale_for, require_usable)
from .calibration import CORNER_ORDER, Calibration, table_corners_cm
from .corners import find_table_corners, refine_corners
from .errors import ArmCalibrationError, CameraMismatchError, MarkerNotSeenError, SourceError, TableNotFoundError
from .marker import DEFAULT_MARKER_HEIGHT_CM, MarkerConfig, MarkerDetector, camera_nadir_cm
from .sources import FrameSource

log = logging.getLogger(__name__)

DEFAULT_SPEED_CM_S = 5.0
MAX_SPEED_CM_S = 10.0  # calibration motions are slow whatever is asked
SETTLE_S = 0.4  # after the reach ends, before the frames are taken
FRAMES_PER_POINT = 5
CAMERA_TOLERANCE_CM = 0.5  # the table's corners must be this close to where the calibration puts them
CHECK_TOLERANCE_CM = 0.5
GRID_INSET_CM = (8.0, 8.0, 11.0)  # from the side edges, the near (robot) edge and the far edge
CHECK_OFFSETS_CM = ((-8.0, -6.0), (8.0, -6.0), (0.0, 8.0))  # around the table centre


class Clock(Protocol):
    def sleep(self, seconds: float) -> None: ...

    def wait_motion(self, arm: ArmDriver, timeout_s: float) -> MotionResult: ...


class RealTime:
    """A real arm, or an emulator in real time."""

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def wait_motion(self, arm: ArmDriver, timeout_s: float) -> MotionResult:
        return arm.wait_motion(timeout_s)

    def close(self) -> None:
        pass


class LockstepScene:
    """An emulator in lockstep: its time moves only when this advances it (its scene service)."""

    STEP_S = 0.05

    def __init__(self, target: str) -> None:
        import grpc

        from ..pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg

        self._pb = pb
        self._channel = grpc.insecure_channel(target)
        self._scene = pbg.SceneStub(self._channel)

    def sleep(self, seconds: float) -> None:
        self._scene.Advance(self._pb.AdvanceRequest(seconds=seconds), timeout=60.0)

    def wait_motion(self, arm: ArmDriver, timeout_s: float) -> MotionResult:
        waited = 0.0
        while waited < timeout_s:
            self.sleep(self.STEP_S)
            waited += self.STEP_S
            try:  # the end notification is on its way once the step that ended the motion ran
                return arm.wait_motion(timeout_s=0.002)
            except ArmTimeoutError:
                continue
        raise ArmTimeoutError(f"motion did not finish within {timeout_s:g} s of emulator time",
                              sub_code="METHOD_TIMEOUT", hint="Stop the arm and check what blocks it")

    def close(self) -> None:
        self._channel.close()


def clock_for(camera_url: str) -> RealTime | LockstepScene:
    """Lockstep when the camera is an emulator's virtual camera and that emulator runs in lockstep."""
    from urllib.parse import urlsplit

    parts = urlsplit(camera_url)
    if parts.scheme != "emulator" or not parts.hostname or parts.port is None:
        return RealTime()
    import grpc

    from ..pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg

    target = f"{parts.hostname}:{parts.port}"
    try:
        with grpc.insecure_channel(target) as channel:
            lockstep = pbg.SceneStub(channel).GetState(pb.Empty(), timeout=5.0).lockstep
    except grpc.RpcError as exc:
        raise SourceError(f"emulator scene service at {target} unreachable: {exc.code().name}") from None
    return LockstepScene(target) if lockstep else RealTime()


# -- the plan ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SafeBox:
    """Where calibration motions may go: a rectangle of the base frame (m) at one height."""
    x_m: tuple[float, float]
    y_m: tuple[float, float]
    z_m: float

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("x", self.x_m), ("y", self.y_m)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"safe box {name} range {lo}..{hi} m must be finite and increasing")
        if not math.isfinite(self.z_m) or abs(self.z_m) > 2.0:
            raise ValueError(f"safe box height {self.z_m} m must be a finite height within 2 m")

    def contains(self, x_m: float, y_m: float) -> bool:
        return self.x_m[0] <= x_m <= self.x_m[1] and self.y_m[0] <= y_m <= self.y_m[1]

    def describe(self) -> str:
        return (f"x {self.x_m[0]:.3f}..{self.x_m[1]:.3f} m, y {self.y_m[0]:.3f}..{self.y_m[1]:.3f} m, "
                f"z {self.z_m:.3f} m")


PLANE_RAISE_MAX_M = 0.30  # a motion plane this far above the file's is a typo, not a choice


def check_plane_height(z_m: float, file_z_m: float) -> float:
    """A motion height given by the user: never below the file's plane, where NeuCF moves (lower,
    the tool may meet the table), nor more than PLANE_RAISE_MAX_M above it."""
    if not math.isfinite(z_m):
        raise ValueError(f"--plane-z-m {z_m} must be a finite height in metres")
    if z_m < file_z_m - 1e-4:
        raise ValueError(f"--plane-z-m {z_m:.3f} m is {100 * (file_z_m - z_m):.1f} cm below the calibration's plane "
                         f"({file_z_m:.3f} m): the tool could meet the table; only a higher plane may be given")
    if z_m > file_z_m + PLANE_RAISE_MAX_M:
        raise ValueError(f"--plane-z-m {z_m:.3f} m is more than {100 * PLANE_RAISE_MAX_M:.0f} cm above the "
                         f"calibration's plane ({file_z_m:.3f} m)")
    return float(z_m)


def table_box(table: TableFrame, z_m: Optional[float] = None, margin_cm: float = 1.0) -> SafeBox:
    """The table's footprint by the current calibration (inset by ``margin_cm``), as a base-frame box."""
    w, h = table.table_size_cm
    m = margin_cm
    corners = table.apply([[m, m], [w - m, m], [w - m, h - m], [m, h - m]])
    lo, hi = corners[:, :2].min(axis=0), corners[:, :2].max(axis=0)
    return SafeBox((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])),
                   table.plane_z_m if z_m is None else float(z_m))


def grid_points(table: TableFrame, columns: int = 3, rows: int = 3) -> np.ndarray:
    """Base-frame points (m) of a grid over the table by the current calibration, row by row from the
    robot's edge, each row the other way round (no long diagonal moves)."""
    if columns < 2 or rows < 2:
        raise ValueError(f"the grid needs at least 2x2 points, got {columns}x{rows}")
    w, h = table.table_size_cm
    side, near, far = GRID_INSET_CM
    xs, ys = np.linspace(side, w - side, columns), np.linspace(near, h - far, rows)
    pts = [(x, y) for j, y in enumerate(ys) for x in (xs if j % 2 == 0 else xs[::-1])]
    return table.apply(pts)[:, :2]


def check_points(table: TableFrame) -> np.ndarray:
    """Base-frame points (m) for ``run_check``: a small triangle around the table centre."""
    w, h = table.table_size_cm
    return table.apply([(w / 2 + dx, h / 2 + dy) for dx, dy in CHECK_OFFSETS_CM])[:, :2]


@dataclass(frozen=True)
class Plan:
    points_m: np.ndarray  # Nx2 base frame
    box: SafeBox
    speed_cm_s: float = DEFAULT_SPEED_CM_S
    tool_theta_deg: tuple[float, float, float] = (180.0, 0.0, -90.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_cm_s) and 0 < self.speed_cm_s <= MAX_SPEED_CM_S):
            raise ValueError(f"calibration speed {self.speed_cm_s} cm/s must be in (0, {MAX_SPEED_CM_S:g}]")
        for i, (x, y) in enumerate(self.points_m):
            if not self.box.contains(x, y):
                raise ValueError(f"point {i + 1} at base ({x:.3f}, {y:.3f}) m is outside the safe box "
                                 f"({self.box.describe()})")

    def describe(self) -> str:
        return (f"The arm will carry its marker, tool pointing down, at {self.speed_cm_s:g} cm/s through "
                f"{len(self.points_m)} points at z = {self.box.z_m:.3f} m inside the safe box "
                f"{self.box.describe()} of the base frame.")


def check_start(arm: ArmDriver, box: SafeBox) -> None:
    """The tool must start over the safe box, so the first straight move stays inside it."""
    x, y, z = arm.pose()[:3]
    if not box.contains(x, y):
        raise ArmCalibrationError(f"the tool is at base ({x:.3f}, {y:.3f}, {z:.3f}) m, outside the safe box "
                         f"({box.describe()}): move it over the table first")


# -- the camera side ---------------------------------------------------------------------------

def verify_camera(calib: Calibration, image: np.ndarray, where: str,
                  tolerance_cm: float = CAMERA_TOLERANCE_CM) -> str:
    """Stop (CameraMismatchError) unless the frame comes from the camera ``calib`` describes: same
    resolution, and the table's edges where it puts them (looked for near the calibrated edges, so
    the arm lying across the table does not hide them, then anywhere). Returns what was confirmed."""
    w, h = calib.resolution
    if image.shape[:2] != (h, w):
        raise CameraMismatchError(f"the camera gives {image.shape[1]}x{image.shape[0]} frames but {where} was "
                                  f"calibrated at {w}x{h}: not the calibrated camera (or another mode)")
    expected = calib.table_to_pixel(table_corners_cm(calib.table_size_cm))
    try:
        found = refine_corners(image, expected)
    except TableNotFoundError:
        try:
            found = find_table_corners(image)
        except TableNotFoundError as exc:
            raise CameraMismatchError(f"no table edges where {where} puts them, nor anywhere in the frame ({exc}): "
                                      f"not the camera that was calibrated, or it has moved (recalibrate with neucf "
                                      f"calibrate, or pass --skip-camera-check if the table's edges are hard to see)"
                                      ) from None
    scale = calib.px_per_cm()
    off = [float(np.min(np.linalg.norm(found - c, axis=1))) / scale for c in expected]
    worst = int(np.argmax(off))
    if off[worst] > tolerance_cm:
        raise CameraMismatchError(f"the table's {CORNER_ORDER[worst].replace('_', '-')} corner is {off[worst]:.1f} cm from where "
                                  f"{where} puts it: not the camera that was calibrated, or it has moved "
                                  f"(recalibrate with neucf calibrate)")
    return f"{w}x{h} frames, table corners within {max(off):.2f} cm of {where}"


@dataclass(frozen=True)
class MarkerSample:
    plane_cm: Optional[tuple[float, float]]  # median over the frames that saw it; None: not seen enough
    seen: int
    frames: int


def check_frames(frames: int) -> int:
    """Frames per point: at least one."""
    if frames < 1:
        raise ValueError(f"frames per point must be at least 1, got {frames}")
    return frames


class MarkerSampler:
    """Reads a few fresh frames and takes the median of the marker's table-plane point. Frames a
    live camera queued while the arm was still moving are dropped first (``discard_queued``)."""

    def __init__(self, source: FrameSource, calib: Calibration, config: MarkerConfig = MarkerConfig(),
                 frames: int = FRAMES_PER_POINT) -> None:
        self.source, self.calib, self.frames = source, calib, check_frames(frames)
        self.detector = MarkerDetector(calib, config)

    def image(self) -> np.ndarray:
        frame = self.source.read()
        if frame is None:
            raise SourceError(f"{self.source.url} gave no frame")
        return frame.image

    def sample(self, predicted_cm: Optional[Sequence[float]] = None) -> MarkerSample:
        self.source.discard_queued()
        hits = []
        for _ in range(self.frames):
            found = self.detector.detect(self.image())
            if found and predicted_cm is not None:
                found.sort(key=lambda d: math.dist(d.plane_cm, predicted_cm))
            if found:
                hits.append(found[0].plane_cm)
        if len(hits) * 2 <= self.frames:
            return MarkerSample(None, len(hits), self.frames)
        x, y = np.median(np.array(hits), axis=0)
        return MarkerSample((float(x), float(y)), len(hits), self.frames)


# -- moving and measuring ----------------------------------------------------------------------

@dataclass
class PointMeasurement:
    index: int
    target_m: tuple[float, float]
    pose: Optional[tuple[float, ...]] = None  # the arm's own, once settled
    sample: Optional[MarkerSample] = None
    problem: Optional[str] = None  # why the point cannot be used

    @property
    def plane_cm(self) -> Optional[tuple[float, float]]:
        return None if self.problem or self.sample is None else self.sample.plane_cm


def _predict(table: TableFrame, calib: Calibration) -> Callable[[Sequence[float]], tuple[float, float]]:
    """Where the marker should appear on the table plane for a tool pose, by the current belief."""
    nadir, _ = camera_nadir_cm(calib)
    height = calib.camera_center_cm[2] if calib.camera_center_cm is not None else None
    k = plane_scale_for(DEFAULT_MARKER_HEIGHT_CM, height) if height and height > DEFAULT_MARKER_HEIGHT_CM else 1.0

    def predict(pose: Sequence[float]) -> tuple[float, float]:
        x, y = table.to_table(pose[0], pose[1])
        return nadir[0] + k * (x - nadir[0]), nadir[1] + k * (y - nadir[1])

    return predict


def measure_points(arm: Any, sampler: MarkerSampler, plan: Plan, clock: Clock, table: TableFrame,
                   report: Callable[[PointMeasurement], None] = lambda m: None) -> list[PointMeasurement]:
    """Visit the plan's points; at each, once settled, the arm's pose and the marker's median position."""
    predict = _predict(table, sampler.calib)
    out: list[PointMeasurement] = []
    speed_m_s = plan.speed_cm_s / 100.0
    last = np.asarray(arm.pose()[:2])
    for i, (x, y) in enumerate(plan.points_m):
        m = PointMeasurement(i, (float(x), float(y)))
        timeout = 10.0 + 3.0 * float(np.linalg.norm(np.array([x, y]) - last)) / speed_m_s
        try:
            arm.move_to_pose((float(x), float(y), plan.box.z_m, *plan.tool_theta_deg), speed_m_s=speed_m_s,
                             wait=False)
            result = clock.wait_motion(arm, timeout)
        except ArmCommandError as exc:  # refused, e.g. out of the arm's reach
            result = MotionResult(False, "refused", exc.sub_code, str(exc))
        if not result.ok:
            m.problem = f"not reached ({result.abort_reason})"
        else:
            clock.sleep(SETTLE_S)
            m.pose = tuple(arm.pose())
            last = np.asarray(m.pose[:2])
            m.sample = sampler.sample(predict(m.pose))
            if m.sample.plane_cm is None:
                m.problem = f"marker not seen ({m.sample.seen} of {m.sample.frames} frames)"
        out.append(m)
        report(m)
    return out


def _require_seen(points: list[PointMeasurement], sampler: MarkerSampler) -> None:
    reached = sum(p.pose is not None for p in points)
    if not reached:
        raise ArmCalibrationError(f"the arm reached none of the {len(points)} points: {points[0].problem}")
    if not any(p.plane_cm is not None for p in points):
        hsv = sampler.detector.config.hsv
        raise MarkerNotSeenError(
            f"the camera never saw the marker at any of the {reached} points reached: is the cap on the tool, lit, "
            f"and within the colour range {','.join(map(str, hsv.lower))}-{','.join(map(str, hsv.upper))} "
            f"(--marker-hsv)? (An emulator draws the cap only when started with --marker.)")


# -- calibrate ---------------------------------------------------------------------------------

@dataclass
class CalibrationOutcome:
    fit: ArmFit
    points: list[PointMeasurement]  # every planned point, in order
    fitted: list[int]  # plan indices of the points given to the fit (fit.used is over these)
    table: TableFrame  # the new placement
    previous: TableFrame
    plane_z_spread_mm: float
    camera_height_cm: Optional[float]
    nadir_known: bool

    @property
    def marker_height_cm(self) -> Optional[float]:
        return None if self.camera_height_cm is None else self.fit.marker_height_cm(self.camera_height_cm)

    @property
    def used(self) -> list[int]:
        return [i for i, ok in zip(self.fitted, self.fit.used) if ok]

    def dropped(self) -> list[tuple[int, str]]:
        """(plan index, why) of every point left out: not reached, not seen, or an outlier of the fit."""
        out = [(p.index, p.problem) for p in self.points if p.problem]
        out += [(self.fitted[j], why) for j, why in self.fit.dropped]
        return sorted(out)

    def change(self) -> dict[str, float]:
        return placement_difference(self.table.matrix, self.previous.matrix, self.table.table_size_cm)


def calibrate_arm(arm: Any, sampler: MarkerSampler, plan: Plan, clock: Clock, table: TableFrame,
                  outlier_cm: float, max_rms_cm: float,
                  report: Callable[[PointMeasurement], None] = lambda m: None) -> CalibrationOutcome:
    """Measure the plan's points and fit the table's placement (raises an ArmCalibrationError subclass
    when the points cannot give one). ``table`` is the current belief, used only to predict where the
    marker should appear."""
    points = measure_points(arm, sampler, plan, clock, table, report)
    _require_seen(points, sampler)
    fitted = [p.index for p in points if p.plane_cm is not None]
    require_usable(np.array([points[i].pose[:2] for i in fitted]), "points where the camera saw the marker")
    base = np.array([points[i].pose[:2] for i in fitted])
    plane = np.array([points[i].plane_cm for i in fitted])
    nadir, known = camera_nadir_cm(sampler.calib)
    if not known:
        log.warning("the camera calibration does not give the camera's position: taking the image centre as "
                    "the point below the camera (right for an overhead camera only)")
    fit = fit_arm_placement(base, plane, nadir, outlier_cm=outlier_cm, max_rms_cm=max_rms_cm)
    z = np.array([points[i].pose[2] for i in fitted])[fit.used]
    new = TableFrame(matrix=fit.matrix, plane_z_m=float(z.mean()), tool_theta_deg=table.tool_theta_deg,
                     table_size_cm=table.table_size_cm)
    centre = sampler.calib.camera_center_cm
    return CalibrationOutcome(fit, points, fitted, new, table, float(np.ptp(z)) * 1000.0,
                              None if centre is None else float(centre[2]), known)


def _r(v: float, digits: int = 6) -> float:
    return round(float(v), digits) + 0.0  # + 0.0: no "-0.0" in the file


def outcome_block(outcome: CalibrationOutcome, arm_url: str, camera_url: str,
                  marker: MarkerConfig) -> dict[str, Any]:
    """The ``arm_calibration`` block written beside ``table_to_base``: how it was obtained and how good it is."""
    fit, placement = outcome.fit, Placement(outcome.table.matrix)
    size = outcome.table.table_size_cm
    centre = placement.to_base(np.asarray(size, float) / 2.0)[0]
    residual = dict(zip(outcome.fitted, fit.residuals_cm))
    change = outcome.change()
    hsv = marker.hsv
    return {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "arm": arm_url, "camera": camera_url,
        "method": "similarity with reflection fitted to arm poses and marker sightings (neucf_hw/camera/arm_fit.py)",
        "points_used": len(outcome.used),
        "points_dropped": [{"point": i + 1, "base_m": [_r(v, 4) for v in outcome.points[i].target_m], "why": why}
                           for i, why in outcome.dropped()],
        "residuals_cm": {"rms": _r(fit.rms_cm, 4), "max": _r(fit.max_cm, 4)},
        "plane_z_spread_mm": _r(outcome.plane_z_spread_mm, 3),
        "marker": {"plane_scale": _r(fit.plane_scale),
                   "height_cm": None if outcome.marker_height_cm is None else _r(outcome.marker_height_cm, 3),
                   "diameter_cm": float(marker.diameter_cm),
                   "hsv": f"{','.join(map(str, hsv.lower))}-{','.join(map(str, hsv.upper))}"},
        "placement": {"origin_base_m": [_r(v) for v in placement.origin_base_m],
                      "table_centre_base_m": [_r(v) for v in centre],
                      "x_axis_deg": _r(placement.x_axis_deg, 4), "mirrored": placement.mirrored},
        "change_from_previous": {"centre_mm": _r(change["centre_mm"], 2), "max_mm": _r(change["max_mm"], 2),
                                 "rotation_deg": _r(change["rotation_deg"], 4)},
        "points": [{"point": i + 1, "base_m": [_r(v) for v in outcome.points[i].pose[:3]],
                    "seen_cm": [_r(v, 4) for v in outcome.points[i].plane_cm],
                    "residual_cm": _r(residual[i], 4), "used": i in outcome.used} for i in outcome.fitted],
    }


# -- check -------------------------------------------------------------------------------------

def check_plane_scale(calib: Calibration, block: Any, marker_height_cm: Optional[float] = None,
                      given_by: str = "given") -> tuple[float, str]:
    """The marker's parallax factor for ``run_check`` and where it comes from: an explicit marker
    height (``given_by`` says whose), else the file's last calibrate-arm, else the default height
    (needs the camera height)."""
    height = None if calib.camera_center_cm is None else float(calib.camera_center_cm[2])
    stored = block.get("marker") if isinstance(block, dict) and isinstance(block.get("marker"), dict) else {}
    if marker_height_cm is not None:
        if height is None:
            raise ValueError("--marker-height-cm needs a camera calibration that knows the camera's height "
                             "(neucf calibrate --focal-px or --camera-height-cm)")
        return plane_scale_for(marker_height_cm, height), f"marker {marker_height_cm:g} cm above the table ({given_by})"
    if isinstance(stored.get("height_cm"), (int, float)) and height is not None:
        h = float(stored["height_cm"])
        return plane_scale_for(h, height), f"marker {h:.1f} cm above the table (last calibrate-arm)"
    if isinstance(stored.get("plane_scale"), (int, float)):
        return float(stored["plane_scale"]), f"marker parallax x{float(stored['plane_scale']):.4f} (last calibrate-arm)"
    if height is None:
        raise ValueError("the marker's height is unknown: run calibrate-arm first, or give --marker-height-cm with "
                         "a camera calibration that knows the camera's height")
    return (plane_scale_for(DEFAULT_MARKER_HEIGHT_CM, height),
            f"default marker height {DEFAULT_MARKER_HEIGHT_CM:g} cm (calibrate-arm measures it)")


@dataclass
class CheckOutcome:
    points: list[PointMeasurement]
    errors_cm: np.ndarray  # per point; NaN where it could not be measured
    tolerance_cm: float

    @property
    def measured(self) -> int:
        return int(np.isfinite(self.errors_cm).sum())

    @property
    def max_cm(self) -> float:
        return float(np.nanmax(self.errors_cm)) if self.measured else math.nan

    @property
    def ok(self) -> bool:
        return self.measured == len(self.points) and self.max_cm <= self.tolerance_cm

    def summary(self) -> str:
        errs = ", ".join("-" if not math.isfinite(e) else f"{e * 10:.2f}" for e in self.errors_cm)
        text = (f"camera vs arm at {len(self.points)} points: errors [{errs}] mm, max {self.max_cm * 10:.2f} mm "
                f"(tolerance {self.tolerance_cm * 10:g} mm)")
        missing = [f"point {p.index + 1}: {p.problem}" for p in self.points if p.problem]
        return text + ("; " + "; ".join(missing) if missing else "")


def run_check(arm: Any, sampler: MarkerSampler, plan: Plan, clock: Clock, table: TableFrame, plane_scale: float,
              tolerance_cm: float = CHECK_TOLERANCE_CM,
              report: Callable[[PointMeasurement], None] = lambda m: None) -> CheckOutcome:
    """Visit the plan's points and compare, at each, the camera's W position of the marker (parallax
    undone) with the arm's W position through ``table``. Changes nothing."""
    points = measure_points(arm, sampler, plan, clock, table, report)
    _require_seen(points, sampler)
    nadir, _ = camera_nadir_cm(sampler.calib)
    errors = np.full(len(points), np.nan)
    for p in points:
        if p.plane_cm is not None:
            arm_cm = table.to_table(p.pose[0], p.pose[1])
            errors[p.index] = camera_errors_cm(np.array([arm_cm]), np.array([p.plane_cm]), nadir, plane_scale)[0]
    return CheckOutcome(points, errors, tolerance_cm)
