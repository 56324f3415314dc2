"""``neucf bringup``: the checklist a lab runs the first time on a real Gen3-lite.

    neucf bringup --arm kortex://admin:admin@192.168.1.10 --calib calib/lab.yaml [--camera v4l2:///dev/video0]
    neucf bringup --dry-run [--json]          # the same checklist against an emulator started here

One line per check (PASS / FAIL / SKIP and the reason); the exit code is 1 when a check failed,
2 when the input is wrong (the arm or camera URL, the calibration file): then nothing moves.
Checks run in order; one whose prerequisite did not pass is skipped and names what it needs.
Motions are small and slow: Home, a 4 cm square at 3 cm/s around the table centre (approached at
10 cm/s), a 5 cm/s velocity stream that is stopped, the gripper through its whole stroke and back
(keep the fingers clear), and ``calibrate-arm --check``: three points at 5 cm/s around the table
centre where the camera must see the tool's marker within 5 mm of where the arm says it is.
Motions in the table frame need the lab's
calibration (``--calib`` with a ``table_to_base`` block); without it, on a real arm, they are skipped.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import socket
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterator, Optional, TextIO

from ..arm import ArmDriver, ArmError, TableFrame, TableFrameError, check_arm_url, load_table_frame, open_arm
from ..geometry import SPEED_LIMIT_M_S
from ..arm.kortex_arm import UDP_FALLBACK_LOG
from ..arm.url import ArmUrl
from ..camera.errors import CameraError
from .errors import EXIT_USAGE, CliError

SQUARE_SIDE_CM = 4.0
SQUARE_SPEED_CM_S = 3.0
APPROACH_SPEED_CM_S = 10.0
STOP_TEST_SPEED_CM_S = 5.0
STOP_TEST_STREAM_S = 0.6
STOP_BOUND_S = 1.0  # the tool must be at rest this long after stop()
REST_CM_S = 0.1
CORNER_TOL_CM = 0.2
CAMERA_SECONDS = 1.5
MIN_RATE_FRACTION = 0.8  # frames per second, of the source's nominal rate
DRY_RUN_BEACON = ("target", 27.0, 35.0)
ARM_CAMERA_SPEED_CM_S = 5.0
GRIPPER_TIMEOUT_S = 10.0


class CheckFailed(Exception):
    """A check's reason for failing, in words a lab user can act on."""


@dataclass
class CheckResult:
    name: str
    status: str  # "pass" | "fail" | "skip"
    detail: str
    seconds: float = 0.0
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Check:
    name: str
    title: str
    run: Callable[[], str]
    needs: tuple[str, ...] = ()
    skip_reason: Callable[[], Optional[str]] = lambda: None
    moves: bool = False  # the arm moves: never while an input check failed


INPUT_CHECKS = ("url", "calibration")  # what the lab typed: a failure here is bad input (exit 2)


class Bringup:
    """The checklist against one arm URL; ``run()`` returns one CheckResult per check."""

    def __init__(self, arm_url: str, camera: Optional[str] = None, calib: Optional[str] = None,
                 dry_run: bool = False, emulator: Any = None,
                 report: Callable[[CheckResult], None] = lambda r: None) -> None:
        self.arm_url, self.camera_url, self.calib_path = arm_url, camera, calib
        self.dry_run, self.emulator, self.report = dry_run, emulator, report
        self.url: Optional[ArmUrl] = None
        self.table: Optional[TableFrame] = None
        self.camera_calib: Any = None
        self.arm: Optional[ArmDriver] = None
        self.frames: list[Any] = []
        self.data: dict[str, Any] = {}
        self.results: dict[str, CheckResult] = {}

    # ------------------------------------------------------------------ driver
    def checks(self) -> list[_Check]:
        motion_needs = ("arm_state", "servoing", "limits")
        return [
            _Check("url", "arm URL", self.check_url),
            _Check("calibration", "calibration file", self.check_calibration,
                   skip_reason=lambda: None if (self.calib_path or self.dry_run) else "no --calib given"),
            _Check("tcp", "TCP port", self.check_tcp, ("url",)),
            _Check("session", "session", self.check_session, ("tcp",)),
            _Check("udp", "UDP session", self.check_udp, ("session",),
                   skip_reason=lambda: "udp_port=0 in the arm URL" if self.url and not self.url.options.udp_port
                   else None),
            _Check("product", "product", self.check_product, ("session",)),
            _Check("arm_state", "arm state", self.check_arm_state, ("session",)),
            _Check("servoing", "servoing mode", self.check_servoing, ("session",)),
            _Check("limits", "limits", self.check_limits, ("session",)),
            _Check("home", "Home", self.check_home, motion_needs, moves=True),
            _Check("square", "square", self.check_square, ("home",), skip_reason=self._table_missing, moves=True),
            _Check("stop", "stop", self.check_stop, ("home",), skip_reason=self._table_missing, moves=True),
            _Check("gripper", "gripper", self.check_gripper, ("arm_state", "servoing"), moves=True),
            _Check("camera", "camera frames", self.check_camera,
                   skip_reason=lambda: None if self.camera_url else "no --camera given"),
            _Check("beacons", "beacons", self.check_beacons, ("camera", "calibration")),
            _Check("arm_camera", "arm vs camera", self.check_arm_camera, ("home", "camera", "calibration"),
                   skip_reason=self._table_missing, moves=True),
        ]

    def _table_missing(self) -> Optional[str]:
        if self.table is None and not self.dry_run:
            return ("no table frame: give --calib with a table_to_base block (motions in the table frame need "
                    "the lab calibration)")
        return None

    def run(self) -> list[CheckResult]:
        out: list[CheckResult] = []
        try:
            for check in self.checks():
                result = self._run_one(check)
                self.results[check.name] = result
                out.append(result)
                self.report(result)
        finally:
            self.close()
        return out

    def _run_one(self, check: _Check) -> CheckResult:
        reason = check.skip_reason()
        if reason:
            return CheckResult(check.name, "skip", reason)
        missing = [n for n in check.needs if self.results.get(n) is None or self.results[n].status != "pass"]
        if missing:
            return CheckResult(check.name, "skip", f"needs {', '.join(missing)} to pass")
        wrong = self.wrong_inputs()
        if check.moves and wrong:
            return CheckResult(check.name, "skip", f"not moved: {', '.join(wrong)} failed (fix the input first)")
        self.data = {}
        t0 = time.monotonic()
        try:
            detail = check.run()
            status = "pass"
        except (CheckFailed, CameraError) as exc:  # the camera's errors name the source and the problem
            status, detail = "fail", str(exc)
        except (ArmError, OSError, ValueError) as exc:
            status, detail = "fail", f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # a lab tool reports, it does not crash mid-checklist
            status, detail = "fail", f"unexpected {type(exc).__name__}: {exc}"
        return CheckResult(check.name, status, detail, round(time.monotonic() - t0, 3), dict(self.data))

    def wrong_inputs(self) -> list[str]:
        return [n for n in INPUT_CHECKS if n in self.results and self.results[n].status == "fail"]

    def close(self) -> None:
        if self.arm is not None:
            try:
                self.arm.close()
            except Exception:
                pass
            self.arm = None

    # ------------------------------------------------------------------ checks
    def check_url(self) -> str:
        """The arm URL's form and backend, and the camera URL's form (nothing is opened)."""
        from ..camera.sources import source_factory

        self.url = check_arm_url(self.arm_url)
        if self.camera_url is not None:
            try:
                source_factory(self.camera_url)
            except ValueError as exc:
                raise CheckFailed(f"camera URL: {exc}") from None
        o = self.url.options
        return (f"{self.url.redacted()} (udp_port {o.udp_port}, session timeout {o.session_timeout_ms} ms, "
                f"watchdog {o.watchdog_ms} ms)")

    def check_calibration(self) -> str:
        from ..camera.calibration import load_calibration

        if self.calib_path is None:  # dry run: the emulator's placement and camera
            # the placement the emulator was configured with (its configuration, not its insides)
            self.table = self.emulator.config.table_frame() if self.emulator is not None else TableFrame()
            self.camera_calib = self._emulator_camera_calibration()
            return "dry run: the emulator's table placement" + (
                "; camera calibration from the virtual camera's table corners" if self.camera_calib else "")
        parts = []
        try:
            self.table = load_table_frame(self.calib_path)
            x, y, z = self.table.to_base(*(s / 2 for s in self.table.table_size_cm))
            parts.append(f"table_to_base: table centre at base ({x:.3f}, {y:.3f}, {z:.3f}) m")
        except TableFrameError as exc:
            self.table = None
            parts.append(f"no usable table_to_base ({exc})")
        camera_error = None
        try:
            self.camera_calib = load_calibration(self.calib_path)
            c = self.camera_calib
            parts.append(f"camera {c.resolution[0]}x{c.resolution[1]}, {c.model}, "
                         f"{c.px_per_cm():.2f} px/cm")
        except Exception as exc:  # CalibrationError and friends
            camera_error = str(exc)
            parts.append(f"no camera calibration ({exc})")
        if self.table is None and (self.camera_calib is None or self.camera_url is None):
            raise CheckFailed(f"{self.calib_path}: " + "; ".join(parts))
        if self.camera_url is not None and camera_error is not None:
            raise CheckFailed(f"{self.calib_path}: " + "; ".join(parts))
        return f"{self.calib_path}: " + "; ".join(parts)

    def _emulator_camera_calibration(self) -> Any:
        if self.emulator is None or self.emulator.scene_port is None:
            return None
        from ..camera.sources import open_source

        with open_source(f"emulator://127.0.0.1:{self.emulator.scene_port}") as src:
            return src.calibration(name="dry-run")

    def check_tcp(self) -> str:
        assert self.url is not None
        t0 = time.monotonic()
        try:
            with socket.create_connection((self.url.host, self.url.port), timeout=3.0):
                pass
        except OSError as exc:
            raise CheckFailed(f"cannot connect to {self.url.host}:{self.url.port} over TCP "
                              f"({exc.strerror or exc}): is the arm powered, on this network, and is the address "
                              f"right?") from None
        return f"{self.url.host}:{self.url.port} accepts TCP connections ({(time.monotonic() - t0) * 1e3:.1f} ms)"

    def check_session(self) -> str:
        assert self.url is not None
        self.arm = open_arm(self.arm_url, calib=self.table)
        return (f"session open as {self.url.username!r} "
                f"(session timeout {self.url.options.session_timeout_ms} ms)")

    def check_udp(self) -> str:
        assert self.url is not None and self.arm is not None
        port = self.url.options.udp_port
        if self.arm.cyclic_transport != "udp":
            why = getattr(self.arm, "udp_error", None)
            raise CheckFailed(f"no UDP session on {self.url.host}:{port}" + (f" ({why})" if why else "")
                              + f"; cyclic feedback falls back to TCP: check that UDP port {port} is not filtered")
        t0 = time.monotonic()
        self.arm.feedback()
        return f"UDP session on port {port}, cyclic feedback answered in {(time.monotonic() - t0) * 1e3:.1f} ms"

    def check_product(self) -> str:
        info = self.arm.info()
        self.data = asdict(info)
        text = f"{info.model}, {info.degrees_of_freedom} DoF, {info.actuator_count} actuators, serial {info.serial}"
        if not info.is_gen3_lite:
            raise CheckFailed(f"not a Gen3-lite: {text} (expected MODEL_ID_L31 with 6 DoF)")
        return f"Gen3-lite: {text}"

    def check_arm_state(self) -> str:
        state = self.arm.arm_state()
        if state == "ARMSTATE_IN_FAULT":
            raise CheckFailed("the arm is in fault (ARMSTATE_IN_FAULT): find the cause (emergency stop pressed? "
                              "a collision?), clear the fault (driver clear_faults() or the Kinova Web App), rerun")
        if state != "ARMSTATE_SERVOING_READY":
            raise CheckFailed(f"arm state {state}, expected ARMSTATE_SERVOING_READY")
        return f"{state}, no fault"

    def check_servoing(self) -> str:
        mode = self.arm.servoing_mode()
        if mode != "SINGLE_LEVEL_SERVOING":
            raise CheckFailed(f"servoing mode {mode}: the driver needs SINGLE_LEVEL_SERVOING (another client may "
                              f"hold low-level control)")
        return mode

    def check_limits(self) -> str:
        lim = self.arm.limits()
        self.data = asdict(lim)
        problems = []
        if not 0 < lim.twist_linear_m_s <= SPEED_LIMIT_M_S + 1e-6:
            problems.append(f"Cartesian linear limit {lim.twist_linear_m_s:.3f} m/s outside (0, {SPEED_LIMIT_M_S}]")
        if not lim.twist_angular_deg_s > 0:
            problems.append(f"Cartesian angular limit {lim.twist_angular_deg_s:g} deg/s")
        if len(lim.joint_speeds_deg_s) != 6 or min(lim.joint_speeds_deg_s, default=0) <= 0:
            problems.append(f"joint speed limits {lim.joint_speeds_deg_s}")
        if len(lim.joint_accelerations_deg_s2) != 6 or min(lim.joint_accelerations_deg_s2, default=0) <= 0:
            problems.append(f"joint acceleration limits {lim.joint_accelerations_deg_s2}")
        if problems:
            raise CheckFailed("; ".join(problems))
        return (f"Cartesian {lim.twist_linear_m_s:.3f} m/s, {lim.twist_angular_deg_s:.1f} deg/s; joint speeds "
                f"{_fmt(lim.joint_speeds_deg_s, 1)} deg/s; joint accelerations "
                f"{_fmt(lim.joint_accelerations_deg_s2, 0)} deg/s^2")

    def check_home(self) -> str:
        t0 = time.monotonic()
        result = self.arm.home(timeout_s=60.0)
        if not result.ok:
            raise CheckFailed(f"Home aborted: {result.abort_reason}")
        joints = self.arm.joint_angles()
        pose = self.arm.pose()
        self.data = {"joints_deg": joints, "tool_pose": pose}
        return (f"Home reached in {time.monotonic() - t0:.1f} s: joints {_fmt(joints, 2)} deg, tool at base "
                f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}) m")

    def _square_corners(self) -> list[tuple[float, float]]:
        w, h = self.arm.table.table_size_cm
        cx, cy, a = w / 2, h / 2, SQUARE_SIDE_CM / 2
        return [(cx - a, cy - a), (cx + a, cy - a), (cx + a, cy + a), (cx - a, cy + a), (cx - a, cy - a)]

    def check_square(self) -> str:
        corners = self._square_corners()
        arm = self.arm
        result = arm.move_to(*corners[0], speed_cm_s=APPROACH_SPEED_CM_S, timeout_s=120.0)
        if not result.ok:
            raise CheckFailed(f"approach to {corners[0]} aborted: {result.abort_reason}")
        speeds: list[float] = []
        cancel = arm.on_feedback(lambda fb: speeds.append(fb.speed_cm_s), rate_hz=50.0)
        errors = []
        try:
            for corner in corners[1:]:
                result = arm.move_to(*corner, speed_cm_s=SQUARE_SPEED_CM_S, timeout_s=60.0)
                if not result.ok:
                    raise CheckFailed(f"move to {corner} aborted: {result.abort_reason}")
                x, y = arm.position_cm()
                errors.append(math.hypot(x - corner[0], y - corner[1]))
        finally:
            cancel()
        peak = max(speeds, default=0.0)
        self.data = {"corner_errors_cm": errors, "peak_speed_cm_s": peak}
        text = (f"{SQUARE_SIDE_CM:g} cm square at {SQUARE_SPEED_CM_S:g} cm/s around the table centre: corner errors "
                f"<= {max(errors) * 10:.2f} mm, peak speed {peak:.2f} cm/s")
        if max(errors) > CORNER_TOL_CM:
            raise CheckFailed(f"{text}: a corner is missed by more than {CORNER_TOL_CM * 10:g} mm")
        if peak > SQUARE_SPEED_CM_S * 1.1 + 0.2:
            raise CheckFailed(f"{text}: faster than asked")
        if peak < SQUARE_SPEED_CM_S * 0.5:
            raise CheckFailed(f"{text}: the arm did not move as asked (feedback speed too low)")
        return text

    def check_stop(self) -> str:
        arm = self.arm
        w, h = arm.table.table_size_cm
        x, y = arm.position_cm()
        span = STOP_TEST_SPEED_CM_S * STOP_TEST_STREAM_S + 2.0
        if not arm.table.inside(x + span, y, arm.margin_cm + 1.0):  # stream toward the table centre instead
            if not arm.table.inside(x - span, y, arm.margin_cm + 1.0):
                result = arm.move_to(w / 2, h / 2, speed_cm_s=APPROACH_SPEED_CM_S, timeout_s=120.0)
                if not result.ok:
                    raise CheckFailed(f"approach to the table centre aborted: {result.abort_reason}")
                x, y = arm.position_cm()
        direction = 1.0 if arm.table.inside(x + span, y, arm.margin_cm + 1.0) else -1.0
        v = direction * STOP_TEST_SPEED_CM_S
        t_end = time.monotonic() + STOP_TEST_STREAM_S
        reached = 0.0
        while time.monotonic() < t_end:
            arm.set_velocity(v, 0.0)
            time.sleep(1 / 40)
            reached = max(reached, arm.feedback().speed_cm_s)
        start = arm.feedback()
        arm.stop()
        t0 = time.monotonic()
        stopped_after = None
        fb = start
        while time.monotonic() - t0 < STOP_BOUND_S + 1.0:
            fb = arm.feedback()
            if fb.speed_cm_s < REST_CM_S:
                stopped_after = fb.t - t0
                break
            time.sleep(0.01)
        travel = math.hypot(fb.position_cm[0] - start.position_cm[0], fb.position_cm[1] - start.position_cm[1])
        self.data = {"reached_cm_s": reached, "stop_s": stopped_after, "stop_travel_cm": travel}
        if reached < 0.8 * STOP_TEST_SPEED_CM_S:
            raise CheckFailed(f"streaming {STOP_TEST_SPEED_CM_S:g} cm/s for {STOP_TEST_STREAM_S:g} s reached only "
                              f"{reached:.2f} cm/s: velocity commands are not followed")
        if stopped_after is None or stopped_after > STOP_BOUND_S:
            raise CheckFailed(f"after stop() the tool still moves at {fb.speed_cm_s:.2f} cm/s "
                              f"(bound {STOP_BOUND_S:g} s to < {REST_CM_S:g} cm/s)")
        return (f"streamed {STOP_TEST_SPEED_CM_S:g} cm/s (reached {reached:.2f}), stop() brought it below "
                f"{REST_CM_S:g} cm/s in {stopped_after:.2f} s over {travel * 10:.1f} mm")

    def check_gripper(self) -> str:
        """The fingers go to the far end of the stroke and back, each within 1 % of the target."""
        g = self.arm.gripper
        start = g.state().position
        far = 0.0 if start >= 0.5 else 1.0
        there = g(far, timeout_s=GRIPPER_TIMEOUT_S)
        back = g(start, timeout_s=GRIPPER_TIMEOUT_S)
        self.data = {"start": start, "far": far, "far_reached": there.position, "back": back.position,
                     "seconds": [there.seconds, back.seconds]}
        for result, target in ((there, far), (back, start)):
            if not result.reached:
                raise CheckFailed(f"the gripper stopped at {result.position:.3f} on its way to {target:.2f}: is "
                                  f"something between the fingers or in their way?")
        name = "open" if far == 0.0 else "closed"
        return (f"{name} ({there.position:.3f}) in {there.seconds:.2f} s and back to {back.position:.3f} in "
                f"{back.seconds:.2f} s")

    def check_camera(self) -> str:
        from ..camera.sources import open_source

        with open_source(self.camera_url) as src:
            nominal = (src.width, src.height, src.fps)
            frames, arrivals = [], []
            t_end = time.monotonic() + CAMERA_SECONDS
            while time.monotonic() < t_end:
                frame = src.read()
                if frame is None:
                    break
                frames.append(frame)
                arrivals.append(time.monotonic())
        if not frames:
            raise CheckFailed(f"{self.camera_url} gave no frame")
        self.frames = frames[-5:]
        h, w = frames[-1].image.shape[:2]
        expected = tuple(self.camera_calib.resolution) if self.camera_calib is not None else nominal[:2]
        rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else 0.0
        self.data = {"size": [w, h], "expected_size": list(expected), "rate_hz": rate, "nominal_fps": nominal[2]}
        text = f"{len(frames)} frames {w}x{h} at {rate:.1f} fps (source says {nominal[2]:g} fps)"
        if expected[0] and (w, h) != tuple(expected):
            raise CheckFailed(f"{text}; expected {expected[0]}x{expected[1]}"
                              + (" (the calibration's resolution)" if self.camera_calib is not None else ""))
        if nominal[2] > 0 and rate < MIN_RATE_FRACTION * nominal[2]:
            raise CheckFailed(f"{text}: below {MIN_RATE_FRACTION:.0%} of the nominal rate (USB bandwidth? exposure? "
                              f"use MJPG)")
        return text

    def check_beacons(self) -> str:
        from ..camera.detect import BeaconDetector

        if self.camera_calib is None:
            raise CheckFailed("no camera calibration in the --calib file")
        detector = BeaconDetector(self.camera_calib)
        found = [detector.detect(f.image) for f in self.frames]
        best = max(found, key=len, default=[])
        self.data = {"beacons": [{"kind": getattr(d.kind, "name", str(d.kind)), "table_cm": list(d.table_cm)}
                                 for d in best]}
        if not best:
            raise CheckFailed(f"no beacon detected in {len(self.frames)} frames: put a beacon on the table, check "
                              f"the light and the HSV colour ranges")
        seen = ", ".join(f"{getattr(d.kind, 'name', d.kind)} at ({d.table_cm[0]:.1f}, {d.table_cm[1]:.1f}) cm"
                         for d in best)
        return f"{len(best)} beacon(s) in the last frames: {seen}"

    def check_arm_camera(self) -> str:
        """``neucf calibrate-arm --check``: the camera sees the tool's marker where the arm says it is."""
        from ..camera.arm_calibration import (MarkerSampler, Plan, RealTime, check_plane_scale, check_points,
                                              check_start, run_check, table_box)
        from ..camera.errors import ArmCalibrationError
        from ..camera.sources import open_source
        from ..datafile import read_data_file

        if self.camera_calib is None:
            raise CheckFailed("no camera calibration in the --calib file")
        block = read_data_file(self.calib_path, "calibration file").get("arm_calibration") if self.calib_path else None
        height = self.emulator.config.marker.offset_m * 100.0 if self.emulator is not None and block is None else None
        scale, source = check_plane_scale(self.camera_calib, block, height, given_by="the dry run's emulator")
        table = self.arm.table
        plan = Plan(check_points(table), table_box(table), ARM_CAMERA_SPEED_CM_S, table.tool_theta_deg)
        try:
            with open_source(self.camera_url) as src:
                check_start(self.arm, plan.box)
                outcome = run_check(self.arm, MarkerSampler(src, self.camera_calib), plan, RealTime(), table, scale)
        except ArmCalibrationError as exc:
            raise CheckFailed(str(exc)) from None
        self.data = {"errors_cm": outcome.errors_cm.tolist(), "max_cm": outcome.max_cm, "plane_scale": scale}
        if not outcome.ok:
            raise CheckFailed(f"{outcome.summary()}: run neucf calibrate-arm")
        return f"{outcome.summary()}; {source}"


def _fmt(values, digits: int) -> str:
    return "[" + ", ".join(f"{v:.{digits}f}" for v in values) + "]"


def _line(r: CheckResult) -> str:
    return f"{r.status.upper():4s}  {r.name:<12s} {r.detail}"


def _start_dry_run_emulator(calib: Optional[str]):
    from kortex_emulator.emulator import Emulator, loopback_config

    from kortex_emulator.config import CameraConfig, MarkerConfig

    # a 960x540 virtual camera at 15 fps: the checks are the same, and rendering it keeps up on a
    # loaded host (1080p at 30 fps did not, and the camera check then failed for the host's sake)
    overrides: dict[str, Any] = {"lockstep": False, "marker": MarkerConfig(enabled=True),
                                 "camera": CameraConfig(width=960, height=540, fps=15.0)}
    if calib:  # emulate an arm placed as the calibration says, so the table frame is the same
        try:
            t = load_table_frame(calib)
            overrides.update(table_to_base=t.matrix.tolist(), plane_z_m=t.plane_z_m)
        except TableFrameError:
            pass
    emu = Emulator(loopback_config(**overrides)).start()
    if emu.scene is not None:
        emu.scene.place(*DRY_RUN_BEACON)
    return emu


@contextlib.contextmanager
def _udp_fallback_reported_here() -> Iterator[None]:
    """The udp check reports a missing UDP session with the driver's reason; the driver's own
    warning of it would say the same again on stderr."""
    old = UDP_FALLBACK_LOG.level
    UDP_FALLBACK_LOG.setLevel(logging.ERROR)
    try:
        yield
    finally:
        UDP_FALLBACK_LOG.setLevel(old)


def run_bringup(arm_url: Optional[str], camera: Optional[str] = None, calib: Optional[str] = None,
                as_json: bool = False, dry_run: bool = False, out: TextIO = sys.stdout) -> int:
    """Run the checklist; print one line per check (or a JSON list); 0 when no check failed, 2 when an
    input check failed (nothing moved), else 1."""
    emulator = None
    if dry_run:
        emulator = _start_dry_run_emulator(calib)
        arm_url = emulator.url
        if camera is None and emulator.scene_port is not None:
            camera = f"emulator://127.0.0.1:{emulator.scene_port}?mode=stream"
    if not arm_url:
        raise CliError("bringup: give --arm URL (or --dry-run)", EXIT_USAGE)

    def report(r: CheckResult) -> None:
        if not as_json:
            print(_line(r), file=out, flush=True)

    checklist = Bringup(arm_url, camera, calib, dry_run=dry_run, emulator=emulator, report=report)
    try:
        with _udp_fallback_reported_here():
            results = checklist.run()
    finally:
        if emulator is not None:
            emulator.stop()
    failed = [r for r in results if r.status == "fail"]
    if as_json:
        print(json.dumps([asdict(r) for r in results], indent=2, default=_json_default), file=out)
    else:
        print(f"{'FAILED' if failed else 'OK'}: {sum(r.status == 'pass' for r in results)} passed, {len(failed)} "
              f"failed, {sum(r.status == 'skip' for r in results)} skipped", file=out)
    if checklist.wrong_inputs():
        return EXIT_USAGE
    return 1 if failed else 0


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def _handler(args: argparse.Namespace) -> int:
    return run_bringup(args.arm, camera=args.camera, calib=args.calib, as_json=args.json, dry_run=args.dry_run)


def add_arguments(subparsers: Any) -> None:
    """Add the ``bringup`` subcommand (sets both ``func`` and ``handler`` to the command function)."""
    p = subparsers.add_parser("bringup", help="first-time checklist for the arm (and camera) in the lab",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arm", help="arm URL, e.g. kortex://admin:admin@192.168.1.10 (not needed with --dry-run)")
    p.add_argument("--camera", help="camera source URL, e.g. v4l2:///dev/video0 (camera and beacon checks)")
    p.add_argument("--calib", help="calibration file (table_to_base for motions; camera calibration for beacons)")
    p.add_argument("--json", action="store_true", help="print the results as a JSON list")
    p.add_argument("--dry-run", action="store_true", help="start an emulator (real time) and run everything on it")
    p.set_defaults(func=_handler, handler=_handler)
