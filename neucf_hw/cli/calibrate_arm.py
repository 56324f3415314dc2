"""``neucf calibrate-arm``: fit the table's placement in the robot base frame with the arm itself.

    neucf calibrate-arm --arm URL --camera URL --calib FILE [--yes]     # writes table_to_base into FILE
    neucf calibrate-arm --arm URL --camera URL --calib FILE --check     # reports, changes nothing

The tool carries its marker (a magenta cap on the back of the tool, on the tool axis) through a grid
of points over the table, slowly, inside a safe box shown before anything moves; the camera measures
each point, ``camera/arm_fit.py`` fits the placement, and the file gets ``table_to_base`` and an
``arm_calibration`` block with the residuals (written whole or not at all; its other keys are kept).

Exit codes: 0 done (check: within tolerance); 1 the calibration or check failed (the message says
why; the file is unchanged), or the user declined; 2 bad usage or input (arguments, unreadable file,
a plan that leaves the safe box, no answer on a closed stdin without --yes); 130 interrupted.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any, Callable, Optional, TextIO

import numpy as np

EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


class UsageError(Exception):
    """Bad arguments or input: exit 2."""


class Declined(Exception):
    """The user did not confirm the motion: exit 1."""


def _floats(text: str, n: int, what: str, form: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise UsageError(f"{what} {text!r}: expected {form}")
    return values


def parse_points(text: str) -> np.ndarray:
    """'x,y;x,y;...' in base metres -> Nx2."""
    pts = [_floats(p, 2, "--points", "'x,y;x,y;x,y' in base metres") for p in text.split(";") if p.strip()]
    if len(pts) < 3:
        raise UsageError(f"--points gives {len(pts)} point(s): the fit needs at least 3, not on a line")
    return np.array(pts)


def parse_grid(text: str) -> tuple[int, int]:
    try:
        columns, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--grid {text!r}: expected COLUMNSxROWS, e.g. 3x3") from None
    if columns < 2 or rows < 2 or columns * rows > 49:
        raise UsageError(f"--grid {text!r}: needs 2 to 7 columns and rows")
    return columns, rows


@dataclass
class Setup:
    """Everything opened for one run; ``close`` releases it."""
    calib: Any
    table: Any
    block: Any  # the file's arm_calibration block, if any
    source: Any = None
    clock: Any = None
    sampler: Any = None
    arm: Any = None

    def close(self) -> None:
        for thing in (self.arm, self.source, self.clock):
            if thing is not None:
                try:
                    thing.close()
                except Exception:
                    pass


def load_setup(calib_path: str, out: TextIO) -> Setup:
    from ..arm import TableFrame, TableFrameError, load_table_frame
    from ..camera.calibration import load_calibration
    from ..camera.errors import CalibrationError
    from ..datafile import read_data_file

    try:
        calib = load_calibration(calib_path)
        data = read_data_file(calib_path, "calibration file", CalibrationError)
        table = load_table_frame(calib_path) if data.get("table_to_base") is not None else None
    except (CalibrationError, TableFrameError) as exc:
        raise UsageError(str(exc)) from None
    if table is None:
        table = TableFrame()
        print(f"{calib_path} has no table_to_base yet: starting from the nominal placement "
              f"(README, Frames of reference)", file=out)
    return Setup(calib, table, data.get("arm_calibration"))


def open_devices(setup: Setup, args: argparse.Namespace, calib_path: str) -> str:
    """Open the camera (and its clock) and confirm it is the calibrated one, then the arm."""
    from ..arm import open_arm
    from ..camera.arm_calibration import MarkerSampler, clock_for, verify_camera
    from ..camera.sources import open_source

    try:
        setup.source = open_source(args.camera)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    setup.clock = clock_for(args.camera)
    try:
        setup.sampler = MarkerSampler(setup.source, setup.calib, marker_config(args), frames=args.frames)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    image = setup.sampler.image()
    note = ("not checked against the calibration (--skip-camera-check)" if args.skip_camera_check
            else verify_camera(setup.calib, image, calib_path))
    try:
        setup.arm = open_arm(args.arm, calib=setup.table)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return note


def marker_config(args: argparse.Namespace):
    from ..camera.detect import parse_hsv_range
    from ..camera.marker import MarkerConfig

    try:
        hsv = parse_hsv_range(args.marker_hsv) if args.marker_hsv else MarkerConfig().hsv
        return MarkerConfig(hsv=hsv, diameter_cm=args.marker_diameter_cm)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def make_plan(setup: Setup, args: argparse.Namespace):
    from ..camera.arm_calibration import Plan, SafeBox, check_plane_height, check_points, grid_points, table_box
    from ..camera.errors import ArmCalibrationError

    try:
        z = setup.table.plane_z_m if args.plane_z_m is None else check_plane_height(args.plane_z_m,
                                                                                    setup.table.plane_z_m)
        if args.box:
            x0, x1, y0, y1 = _floats(args.box, 4, "--box", "XMIN,XMAX,YMIN,YMAX in base metres")
            box = SafeBox((x0, x1), (y0, y1), z)
        else:
            box = table_box(setup.table, z)
        if args.points:
            points = parse_points(args.points)
        elif args.check:
            points = check_points(setup.table)
        else:
            points = grid_points(setup.table, *parse_grid(args.grid))
        if not args.check:
            from ..camera.arm_fit import require_usable

            require_usable(points, "planned points")
        return Plan(points, box, args.speed_cm_s, setup.table.tool_theta_deg)
    except (ValueError, ArmCalibrationError) as exc:  # ArmCalibrationError: planned points on a line
        raise UsageError(str(exc)) from None


def confirm(plan, yes: bool, out: TextIO, ask: Callable[[str], str]) -> None:
    print(plan.describe(), file=out)
    if yes:
        return
    print("Clear the space over the table and keep a hand on the emergency stop.", file=out)
    try:
        answer = ask("Move the arm? [y/N] ")
    except EOFError:
        raise UsageError("no answer: stdin is closed; pass --yes to move the arm without asking") from None
    if answer.strip().lower() not in ("y", "yes"):
        raise Declined("cancelled: the arm did not move and the file is unchanged")


def _point_line(total: int) -> Callable[[Any], str]:
    def line(m: Any) -> str:
        head = f"point {m.index + 1}/{total} at base ({m.target_m[0]:.3f}, {m.target_m[1]:.3f}) m: "
        if m.problem:
            return head + m.problem
        x, y = m.sample.plane_cm
        return head + f"marker at table-plane W ({x:.2f}, {y:.2f}) cm ({m.sample.seen}/{m.sample.frames} frames)"

    return line


def summary_lines(outcome: Any, calib_path: str) -> list[str]:
    from ..camera.arm_fit import Placement

    fit, table = outcome.fit, outcome.table
    lines = [f"dropped point {i + 1}: {why}" for i, why in outcome.dropped()]
    height = outcome.marker_height_cm
    lines.append(f"fit: {len(outcome.used)} points, residual rms {fit.rms_cm * 10:.2f} mm, max {fit.max_cm * 10:.2f} mm; "
                 f"marker parallax x{fit.plane_scale:.4f}"
                 + ("" if height is None else f" ({height:.1f} cm above the table)"))
    lines.append(f"table_to_base: {Placement(table.matrix).describe(table.table_size_cm)}; "
                 f"plane z {table.plane_z_m:.4f} m (spread {outcome.plane_z_spread_mm:.1f} mm over the points)")
    change = outcome.change()
    lines.append(f"change from the previous placement: {change['centre_mm']:.1f} mm at the table centre "
                 f"(up to {change['max_mm']:.1f} mm at a corner), turned {change['rotation_deg']:+.3f} deg")
    lines.append(f"wrote table_to_base and arm_calibration into {calib_path}")
    return lines


def write_outcome(outcome: Any, setup: Setup, args: argparse.Namespace) -> None:
    from ..camera.arm_calibration import outcome_block
    from ..datafile import read_data_file, update_data_file

    block = dict(read_data_file(args.calib, "calibration file").get("table_to_base") or {})
    block.update(matrix=[[float(v) for v in row] for row in outcome.table.matrix],
                 plane_z_m=round(float(outcome.table.plane_z_m), 6) + 0.0)
    update_data_file(args.calib, {"table_to_base": block,
                                  "arm_calibration": outcome_block(outcome, setup.arm.url.redacted(), args.camera,
                                                                   setup.sampler.detector.config)},
                     "calibration file")


def check_numbers(args: argparse.Namespace) -> None:
    for name in ("tolerance_cm", "outlier_cm", "max_rms_cm", "marker_diameter_cm"):
        value = getattr(args, name)
        if not (np.isfinite(value) and value > 0):
            raise UsageError(f"--{name.replace('_', '-')} {value} must be a positive number")
    from ..camera.arm_calibration import check_frames

    try:
        check_frames(args.frames)  # MarkerSampler checks it too, but only once the camera is open
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace, out: TextIO, ask: Callable[[str], str]) -> int:
    from ..camera.arm_calibration import calibrate_arm, check_plane_scale, check_start, run_check

    if not (args.camera and args.calib):  # after neucf.yaml filled in what it has
        raise UsageError("give --camera SOURCE and --calib FILE (or camera and calib in neucf.yaml)")
    check_numbers(args)
    setup = load_setup(args.calib, out)
    try:
        plan = make_plan(setup, args)  # from the file and the arguments: bad input fails before a device opens
        print(f"camera: {open_devices(setup, args, args.calib)}", file=out)
        if args.check:
            try:
                scale, source = check_plane_scale(setup.calib, setup.block, args.marker_height_cm)
            except ValueError as exc:
                raise UsageError(str(exc)) from None
        check_start(setup.arm, plan.box)
        confirm(plan, args.yes, out, ask)
        line = _point_line(len(plan.points_m))

        def report(m: Any) -> None:
            print(line(m), file=out, flush=True)

        try:
            if args.check:
                outcome = run_check(setup.arm, setup.sampler, plan, setup.clock, setup.table, scale,
                                    args.tolerance_cm, report)
                print(f"{outcome.summary()}; {source}", file=out)
                return 0 if outcome.ok else EXIT_FAILED
            result = calibrate_arm(setup.arm, setup.sampler, plan, setup.clock, setup.table, args.outlier_cm,
                                   args.max_rms_cm, report)
        except BaseException:
            _stop(setup.arm)
            raise
        write_outcome(result, setup, args)
        for text in summary_lines(result, args.calib):
            print(text, file=out)
        return 0
    finally:
        setup.close()


def _stop(arm: Any) -> None:
    try:
        arm.stop()
    except Exception:
        pass


def main(args: argparse.Namespace, out: Optional[TextIO] = None, err: Optional[TextIO] = None,
         ask: Callable[[str], str] = input) -> int:
    """Run and turn every expected failure into one line on ``err`` (default stderr) and an exit code."""
    out, err = out or sys.stdout, err or sys.stderr
    from ..arm import ArmError
    from ..camera.errors import ArmCalibrationError, CameraError

    def fail(code: int, text: str) -> int:
        print(f"neucf calibrate-arm: {text}", file=err)
        return code

    try:
        return run(args, out, ask)
    except UsageError as exc:
        return fail(EXIT_USAGE, str(exc))
    except Declined as exc:
        return fail(EXIT_FAILED, str(exc))
    except ArmCalibrationError as exc:
        return fail(EXIT_FAILED, f"{exc}; {args.calib} is unchanged")
    except (ArmError, CameraError, OSError) as exc:
        return fail(EXIT_FAILED, f"{type(exc).__name__}: {exc}; {args.calib} is unchanged")
    except KeyboardInterrupt:
        return fail(EXIT_INTERRUPTED, f"interrupted: the arm was stopped; {args.calib} is unchanged")


def _handler(args: argparse.Namespace) -> int:
    return main(args)


def add_arguments(subparsers: Any) -> None:
    """Add the ``calibrate-arm`` subcommand (``handler`` set to the command function)."""
    from ..camera.arm_calibration import (CHECK_TOLERANCE_CM, DEFAULT_SPEED_CM_S, FRAMES_PER_POINT,
                                          MAX_SPEED_CM_S)
    from ..camera.arm_fit import MAX_RMS_CM, OUTLIER_CM
    from ..camera.marker import MARKER_DIAMETER_CM

    p = subparsers.add_parser("calibrate-arm", help="fit the table's placement (table_to_base) with the arm itself",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arm", help="arm URL, e.g. kortex://admin:admin@192.168.1.10 (or NEUCF_ARM_URL)")
    p.add_argument("--camera", help="camera source URL, e.g. v4l2:///dev/video0 (or camera in neucf.yaml)")
    p.add_argument("--calib", help="calibration file (camera corners; table_to_base is written; or calib in neucf.yaml)")
    p.add_argument("--check", action="store_true", help="only compare the camera with the arm at a few points")
    p.add_argument("--yes", action="store_true", help="do not ask before moving (scripts)")
    p.add_argument("--grid", default="3x3", help="points over the table, COLUMNSxROWS (default 3x3)")
    p.add_argument("--points", help="the points instead, 'x,y;x,y;...' in base metres")
    p.add_argument("--box", help="safe box XMIN,XMAX,YMIN,YMAX in base metres (default: the table's footprint "
                                 "by the current calibration)")
    p.add_argument("--plane-z-m", type=float, help="height of the motions, base frame (default: the file's plane; only higher, by at most 30 cm)")
    p.add_argument("--speed-cm-s", type=float, default=DEFAULT_SPEED_CM_S,
                   help=f"tool speed (default {DEFAULT_SPEED_CM_S:g}, at most {MAX_SPEED_CM_S:g})")
    p.add_argument("--frames", type=int, default=FRAMES_PER_POINT, help="frames per point (median)")
    p.add_argument("--marker-hsv", help="marker colour 'h,s,v-h,s,v' (default 140,90,60-172,255,255: magenta)")
    p.add_argument("--marker-diameter-cm", type=float, default=MARKER_DIAMETER_CM)
    p.add_argument("--marker-height-cm", type=float, help="--check: the marker's height above the table, if the "
                                                          "file has no arm_calibration yet")
    p.add_argument("--tolerance-cm", type=float, default=CHECK_TOLERANCE_CM, help="--check: largest error that passes")
    p.add_argument("--skip-camera-check", action="store_true",
                   help="do not look for the table's edges where the file puts them (a table hard to see)")
    p.add_argument("--outlier-cm", type=float, default=OUTLIER_CM, help="drop a point this far from the others' fit")
    p.add_argument("--max-rms-cm", type=float, default=MAX_RMS_CM, help="refuse a fit with a larger rms residual")
    p.set_defaults(handler=_handler)
