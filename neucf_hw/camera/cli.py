"""Functions behind `neucf calibrate`, `neucf detect` and `neucf camera serve`.

Each takes plain arguments and returns the text to print; ``add_arguments(subparsers)`` builds
the three argparse subcommands, each with ``set_defaults(handler=...)`` where
``handler(args) -> int`` prints and returns the exit code.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any, Callable, Sequence
from urllib.parse import unquote, urlsplit

import numpy as np

from ..beacons import BeaconKind
from ..datafile import write_atomic
from .annotate import check_image_name, draw_beacons, draw_calibration, encode_image, write_image_file
from .calibration import (CORNER_ORDER, Calibration, calibrate_from_corners, calibration_text, check_table_size,
                          load_calibration)
from .corners import find_table_corners
from .detect import BeaconDetector, DetectorConfig, colors_with, parse_hsv_range
from .errors import CalibrationError, CameraError, SourceError
from .sources import IMAGE_SUFFIXES, open_source, read_one
from .tracking import BeaconTracker
from ..geometry import TABLE_SIZE_CM


def parse_corners(text: str) -> np.ndarray:
    """'u,v;u,v;u,v[;u,v]' -> Nx2 (order: bottom-right, bottom-left, top-left[, top-right])."""
    try:
        pts = [tuple(float(c) for c in p.split(",")) for p in text.strip().split(";") if p.strip()]
    except ValueError:
        pts = []
    if len(pts) not in (3, 4) or any(len(p) != 2 for p in pts):
        raise ValueError(f"corners {text!r}: expected 'u,v;u,v;u,v[;u,v]' "
                         f"({', '.join(CORNER_ORDER)})")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"corners {text!r}: every u and v must be a finite number of pixels")
    return np.array(pts, float)


def _fmt_matrix(m: np.ndarray) -> str:
    return "\n".join("  [" + ", ".join(f"{v: .6g}" for v in row) + "]" for row in m)


def summary(cal: Calibration) -> str:
    lines = [f"calibration {cal.name or '(unnamed)'}: {cal.resolution[0]}x{cal.resolution[1]}, "
             f"table {cal.table_size_cm[0]:g} x {cal.table_size_cm[1]:g} cm, model {cal.model}"]
    for name, (u, v) in zip(CORNER_ORDER, cal.corners_px):
        lines.append(f"  {name:12s} ({u:.2f}, {v:.2f}) px")
    lines.append("affine M (pixel -> W cm):")
    lines.append(_fmt_matrix(cal.affine))
    if cal.homography is not None:
        lines.append("homography H (pixel -> W cm):")
        lines.append(_fmt_matrix(cal.homography))
    for k, v in cal.residuals_cm.items():
        lines.append(f"residual {k}: {v:.4f} cm")
    if "affine_fourth_corner" in cal.residuals_cm and cal.residuals_cm["affine_fourth_corner"] > 0.5:
        lines.append("  (the affine misses the 4th corner by > 0.5 cm: the camera is not overhead; "
                     "detection uses the homography)")
    lines.append(f"scale {cal.px_per_cm():.2f} px/cm at the table centre")
    if cal.camera_center_cm is not None:
        x, y, h = cal.camera_center_cm
        lines.append(f"camera centre W ({x:.1f}, {y:.1f}) cm, {h:.1f} cm above the table "
                     "(ball parallax corrected)")
    else:
        lines.append("camera centre unknown (give --focal-px or --camera-height-cm): ball positions "
                     "are not corrected for parallax (~4% of the distance from the camera's nadir)")
    return "\n".join(lines)


def calibrate(source: str | None = None, image: str | Path | None = None, corners: str | None = None,
              auto: bool = False, table: Sequence[float] = TABLE_SIZE_CM, out: str | Path = "calib/default.yaml",
              focal_px: float | None = None, camera_height_cm: float | None = None,
              name: str | None = None) -> str:
    """Calibrate from one frame (of a source URL or an image file); write ``out`` and an annotated PNG
    beside it (``annotated_path``). Everything is checked, computed and drawn before anything is
    written: a failure leaves every file as it was, and the input frame is never overwritten."""
    if (source is None) == (image is None):
        raise ValueError("give exactly one of source (a URL) or image (a file)")
    if corners is None and not auto:
        raise ValueError("give --corners 'u,v;u,v;u,v[;u,v]' (read off a frame: neucf camera snapshot --source URL "
                         "--out frame.png), --auto, or both (automatic, confirmed by yours)")
    given = parse_corners(corners) if corners is not None else None
    inputs = _input_paths(source, image)
    out_p = _calibration_out(Path(out), inputs)
    png = annotated_path(out_p, inputs)
    img = read_one(source if source is not None else str(image)).image
    c, note = _table_corners(img, given, auto)
    focal_px, principal, camera_height_cm = _intrinsics(source, focal_px, camera_height_cm)
    cal = calibrate_from_corners(c, table, (img.shape[1], img.shape[0]),
                                 source=source if source is not None else str(image),
                                 name=name or out_p.stem, focal_px=focal_px, principal_point=principal,
                                 camera_height_cm=camera_height_cm,
                                 table_to_base=_kept_table_to_base(out_p))
    BeaconDetector(cal)  # what detect and the camera service would refuse is refused here
    text = _with_arm_calibration(calibration_text(cal, out_p), out_p, _kept_arm_calibration(out_p))
    drawing = encode_image(draw_calibration(img, cal), png)
    _make_folder(out_p)
    _written(png, lambda: write_image_file(png, drawing))
    _written(out_p, lambda: write_atomic(out_p, text))  # the calibration last: it is what a failure keeps
    return summary(cal) + note + f"\nwrote {out_p} and {png}"


def _table_corners(img: np.ndarray, given: np.ndarray | None, auto: bool) -> tuple[np.ndarray, str]:
    """The corners to calibrate from, and a note for the summary."""
    if given is not None and auto:
        return confirm_corners(find_table_corners(img), given)
    return (given if given is not None else find_table_corners(img)), ""


def _intrinsics(source: str | None, focal_px: float | None, camera_height_cm: float | None
                ) -> tuple[float | None, Any, float | None]:
    """Focal length, principal point and camera height: the virtual camera's own for an emulator
    source given neither (parallax correction), else those given."""
    if source is not None and source.startswith("emulator://") and focal_px is None and camera_height_cm is None:
        with open_source(source) as src:
            return src.focal_px, src.principal_point, src.camera_height_cm
    return focal_px, None, camera_height_cm


# -- output files: checked before any work, never an input -------------------------------------

CALIBRATION_SUFFIXES = (".yaml", ".yml", ".json")


def annotated_path(out: Path, inputs: Sequence[Path] = ()) -> Path:
    """Where calibrate draws its check image: beside ``out`` with the suffix .png (calib/lab.yaml ->
    calib/lab.png); NAME.annotated.png instead when NAME.png is the input frame. ValueError when
    both would be input (``out`` among a source folder's images) or a directory."""
    for png in (out.with_suffix(".png"), out.with_name(out.stem + ".annotated.png")):
        if not _is_input(png, inputs):
            if png.is_dir():
                raise ValueError(f"the annotated image {png} (beside --out {out}) would replace a directory; "
                                 f"give --out another name")
            return png
    raise ValueError(f"the annotated image beside --out {out} would go among the input frames in {out.parent}; "
                     f"give --out in another folder")


def _calibration_out(out: Path, inputs: Sequence[Path]) -> Path:
    if out.is_dir():
        raise ValueError(f"--out {out} is a directory; give a file name, e.g. --out {out / 'calib.yaml'}")
    if out.suffix.lower() not in CALIBRATION_SUFFIXES:
        raise ValueError(f"--out {out}: a calibration file name ends in .yaml, .yml or .json")
    if _is_input(out, inputs):
        raise ValueError(f"--out {out} is the input; give another file name")
    return out


def _annotated_out(path: Path, inputs: Sequence[Path], flag: str = "--annotated") -> Path:
    """An image to write (detect's --annotated, snapshot's --out): an image file name, in a folder
    that exists, not an input."""
    if path.is_dir():
        raise ValueError(f"{flag} {path} is a directory; give a file name, e.g. {path / 'frame.png'}")
    try:
        check_image_name(path)
    except ValueError as e:
        raise ValueError(f"{flag} {e}") from None
    if not path.parent.is_dir():
        raise ValueError(f"{flag} {path}: folder {path.parent} does not exist")
    if _is_input(path, inputs):
        raise ValueError(f"{flag} {path} is an input of this command; give another file name")
    return path


def _input_paths(source: str | None, image: str | Path | None) -> list[Path]:
    """The files (or folder) a frame is read from: the image, or a file:// source's path."""
    if image is not None:
        return [Path(image)] if "://" not in str(image) else _input_paths(str(image), None)
    if source is not None and urlsplit(source).scheme.lower() == "file":
        return [Path(unquote(urlsplit(source).path))]
    return []


def _is_input(path: Path, inputs: Sequence[Path]) -> bool:
    """``path`` is one of ``inputs``, or an image among an input folder's images."""
    for p in inputs:
        if p.is_dir():
            if path.suffix.lower() in IMAGE_SUFFIXES and _same_file(path.parent, p):
                return True
        elif _same_file(path, p):
            return True
    return False


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _make_folder(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot make output folder {path.parent}: {e.strerror or e}") from None


def _written(path: Path, write: Callable[[], None]) -> None:
    """Run ``write``; an OSError names ``path`` (not the temporary file beside it) and its cause."""
    try:
        write()
    except OSError as e:
        raise CameraError(f"cannot write {path}: {e.strerror or e}") from None


def _kept_table_to_base(out: Path):
    """The table_to_base block of the file being replaced (the arm's calibration outlives a new
    camera calibration); None when there is no such file or block."""
    if not out.is_file():
        return None
    from ..datafile import read_data_file
    from .calibration import _validate_table_to_base

    data = read_data_file(out, "calibration file", CalibrationError)
    block = data.get("table_to_base") if isinstance(data, dict) else None
    return None if block is None else _validate_table_to_base(block)


def _kept_arm_calibration(out: Path) -> dict | None:
    """The arm_calibration block (how calibrate-arm measured table_to_base, the marker's height
    among it) of the file being replaced: it goes with the table_to_base block that is kept."""
    if not out.is_file():
        return None
    from ..datafile import read_data_file

    data = read_data_file(out, "calibration file", CalibrationError)
    block = data.get("arm_calibration") if isinstance(data, dict) and data.get("table_to_base") else None
    return block if isinstance(block, dict) else None


def _with_arm_calibration(text: str, out: Path, block: dict | None) -> str:
    if block is None:
        return text
    if out.suffix.lower() == ".json":
        return json.dumps({**json.loads(text), "arm_calibration": block}, indent=2) + "\n"
    import yaml

    return text + yaml.safe_dump({"arm_calibration": block}, sort_keys=False, default_flow_style=None)


CONFIRM_TOLERANCE_PX = 10.0


def confirm_corners(found: np.ndarray, given: np.ndarray, tolerance_px: float = CONFIRM_TOLERANCE_PX
                    ) -> tuple[np.ndarray, str]:
    """Automatic corners confirmed by the user's rough clicks: the found (sub-pixel) ones are used
    when every given corner lies within ``tolerance_px`` of them; otherwise it is an error."""
    found = np.asarray(found, dtype=float)
    given = np.asarray(given, dtype=float)
    n = len(given)
    if n not in (3, 4):
        raise ValueError(f"give 3 or 4 corners to confirm the automatic ones, got {n}")
    diff = np.linalg.norm(found[:n] - given, axis=1)
    names = ("bottom-right", "bottom-left", "top-left", "top-right")
    worst = int(np.argmax(diff))
    if diff[worst] > tolerance_px:
        raise ValueError(f"automatic {names[worst]} corner ({found[worst][0]:.1f}, {found[worst][1]:.1f}) px is "
                         f"{diff[worst]:.1f} px from yours ({given[worst][0]:.1f}, {given[worst][1]:.1f}); "
                         f"check the corner order or give corners only")
    note = f"\nautomatic corners confirmed: within {diff.max():.1f} px of yours (tolerance {tolerance_px:g} px)"
    return found[:n], note


def detect(image: str | Path, calib: str | Path | Calibration, as_json: bool = False,
           config: DetectorConfig = DetectorConfig(), annotated: str | Path | None = None) -> str:
    """Detect beacons in one image; text (or JSON) with each beacon's colour and W position."""
    out = None
    if annotated is not None:  # checked before any work
        inputs = _input_paths(None, image) + ([] if isinstance(calib, Calibration) else [Path(calib)])
        out = _annotated_out(Path(annotated), inputs)
    cal = calib if isinstance(calib, Calibration) else load_calibration(calib)
    frame = read_one(str(image))
    dets = BeaconDetector(cal, config).detect(frame.image)
    states = BeaconTracker(cal.table_size_cm).update(dets, 0.0)
    if out is not None:
        drawing = encode_image(draw_beacons(frame.image, states), out)
        _written(out, lambda: write_image_file(out, drawing))
    if as_json:
        return json.dumps([{"id": s.id, "kind": s.kind.value, "color": _color(s.kind),
                            "x_cm": round(s.table_cm[0], 3), "y_cm": round(s.table_cm[1], 3),
                            "u_px": round(s.pixel[0], 2), "v_px": round(s.pixel[1], 2)} for s in states], indent=2)
    if not states:
        return "no beacons found"
    return "\n".join(f"{_color(s.kind):6s} ({s.kind.value}) at x={s.table_cm[0]:.2f} cm, y={s.table_cm[1]:.2f} cm"
                     f"  [pixel {s.pixel[0]:.1f}, {s.pixel[1]:.1f}]" for s in states)


def snapshot(source: str, out: str | Path) -> str:
    """One frame of ``source`` saved as an image: the rough table corners ``calibrate --corners``
    takes are read off it (any image viewer shows pixel coordinates)."""
    path = _annotated_out(Path(out), _input_paths(source, None), "--out")
    frame = read_one(source)
    data = encode_image(frame.image, path)
    _written(path, lambda: write_image_file(path, data))
    h, w = frame.image.shape[:2]
    return f"wrote {path} ({w}x{h}): read the table corners off it for calibrate --corners"


def _color(kind: BeaconKind) -> str:
    return {BeaconKind.TARGET: "orange", BeaconKind.STOP: "green"}[kind]


def serve(source: str, calib: str | Path | Calibration, port: int = 50061, host: str = "127.0.0.1",
          config: DetectorConfig = DetectorConfig(), stop_event: threading.Event | None = None) -> str:
    """Run the camera service until Ctrl-C (or stop_event); returns a closing line."""
    from .service import serve as _serve

    server = _serve(source, calib, port, host, detector=config)
    print(f"camera service on {server.address} (source {source}); Ctrl-C to stop", flush=True)
    ev = stop_event or threading.Event()
    if stop_event is None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, lambda *_: ev.set())
        signal.signal(signal.SIGTERM, lambda *_: ev.set())
    try:
        while not ev.wait(0.5):
            if not server.service._thread.is_alive():
                break
    finally:
        frames = server.service._frames
        err = server.service._error
        server.stop()
    if err:  # the source failed (a camera unplugged, an emulator that shut down): not a clean stop
        raise SourceError(f"camera service stopped after {frames} frames: {err}")
    return f"camera service stopped after {frames} frames"


# -- argparse wiring -------------------------------------------------------------------------

def _table(text: str) -> tuple[float, float]:
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"table size {text!r}: expected WxH in cm, e.g. 52x47") from None
    try:
        return check_table_size((w, h))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"table size {text!r}: {e}") from None


def _config(args: argparse.Namespace) -> DetectorConfig:
    over = {}
    if getattr(args, "orange_hsv", None):
        over[BeaconKind.TARGET] = parse_hsv_range(args.orange_hsv)
    if getattr(args, "green_hsv", None):
        over[BeaconKind.STOP] = parse_hsv_range(args.green_hsv)
    return DetectorConfig(colors=colors_with(over))


def _fail(message: object, code: int) -> int:
    """One line on stderr (so ``--json > file`` stays valid), no traceback."""
    print(f"neucf: {message}", file=sys.stderr)
    return code


def _run(fn: Any, *a: Any, **kw: Any) -> int:
    try:
        print(fn(*a, **kw))
    except ValueError as e:  # bad input: a file, a corner list, a colour range
        return _fail(e, 2)
    except (CameraError, OSError) as e:
        return _fail(e, 1)
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    return _run(calibrate, source=args.source, image=args.image, corners=args.corners, auto=args.auto,
                table=args.table, out=args.out, focal_px=args.focal_px, camera_height_cm=args.camera_height_cm)


def _cmd_detect(args: argparse.Namespace) -> int:
    try:
        cfg = _config(args)
    except ValueError as e:
        return _fail(e, 2)
    image = args.image_opt or args.image
    if image is None:
        return _fail("detect needs an image (positional or --image FILE)", 2)
    return _run(detect, image, args.calib, as_json=args.json, config=cfg, annotated=args.annotated)


def _cmd_serve(args: argparse.Namespace) -> int:
    try:
        cfg = _config(args)
    except ValueError as e:
        return _fail(e, 2)
    return _run(serve, args.source, args.calib, port=args.port, host=args.host, config=cfg)


def _color_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--orange-hsv", help="target colour range 'h,s,v-h,s,v' (hue 0-179), default 3,110,60-24,255,255")
    p.add_argument("--green-hsv", help="stop colour range 'h,s,v-h,s,v', default 38,70,40-88,255,255")


def add_arguments(subparsers: Any) -> None:
    """Add `calibrate`, `detect` and `camera serve` to an argparse subparsers object."""
    from ..cli.lab import port_number

    p = subparsers.add_parser("calibrate", help="camera -> table calibration from 3 or 4 table corners")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--source", help="frame source URL (v4l2:///dev/video0, file:///..., emulator://...)")
    src.add_argument("--image", help="image file")
    p.add_argument("--corners", help="'u,v;u,v;u,v[;u,v]': bottom-right (W origin), bottom-left, top-left[, top-right]; "
                                     "with --auto: rough corners that confirm the automatic ones")
    p.add_argument("--auto", action="store_true", help="find the table corners automatically")
    p.add_argument("--table", type=_table, default=TABLE_SIZE_CM, help="table size WxH cm (default 52x47)")
    p.add_argument("--out", type=Path, default=Path("calib/default.yaml"),
                   help="the calibration file to write, .yaml, .yml or .json (default calib/default.yaml); the "
                        "annotated image goes beside it with the suffix .png (NAME.annotated.png when NAME.png "
                        "is the input frame, which is never overwritten)")
    p.add_argument("--focal-px", type=float, help="camera focal length in pixels (enables parallax correction)")
    p.add_argument("--camera-height-cm", type=float, help="camera height above the table (parallax correction)")
    p.set_defaults(handler=_cmd_calibrate)

    p = subparsers.add_parser("detect", help="detect beacons in an image")
    p.add_argument("image", nargs="?", help="image file (or a source URL: its first frame)")
    p.add_argument("--image", dest="image_opt", help="the same, as an option")
    p.add_argument("--calib", required=True, type=Path, help="calibration file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--annotated", type=Path, help="write an annotated image here (.png or .jpg; its folder must "
                                                  "exist; not the input image or the calibration file)")
    _color_args(p)
    p.set_defaults(handler=_cmd_detect)

    p = subparsers.add_parser("camera", help="camera service")
    sub = p.add_subparsers(dest="camera_command", required=True)
    s = sub.add_parser("serve", help="stream beacon states over gRPC")
    s.add_argument("--source", required=True, help="frame source URL")
    s.add_argument("--calib", required=True, type=Path, help="calibration file")
    s.add_argument("--port", type=port_number, default=50061, help="gRPC port (default 50061; 0: any free port)")
    s.add_argument("--host", default="127.0.0.1")
    _color_args(s)
    s.set_defaults(handler=_cmd_serve)
    s = sub.add_parser("snapshot", help="save one frame, to read the table corners off for calibrate --corners")
    s.add_argument("--source", required=True, help="frame source URL (v4l2:///dev/video0, emulator://...)")
    s.add_argument("--out", required=True, type=Path, help="the image to write (.png or .jpg; its folder must exist)")
    s.set_defaults(handler=lambda args: _run(snapshot, args.source, args.out))
