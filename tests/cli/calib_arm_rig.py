"""Helpers for the calibrate-arm tests: a misplaced table, the CLI run in-process, a camera with faults."""
from __future__ import annotations

import io
import math
import shutil
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from neucf_hw.camera.sources import Frame

REPO = Path(__file__).resolve().parents[2]
NOMINAL = np.array([[0.0, 0.01, 0.085], [0.01, 0.0, -0.26]])  # calib/example.yaml's belief
TABLE = (52.0, 47.0)


def moved(matrix: np.ndarray, shift_m=(0.018, 0.024), turn_deg: float = 4.0) -> np.ndarray:
    """``matrix`` with the table turned about its centre and shifted (3 cm by default), in the base frame."""
    t = math.radians(turn_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    centre = matrix[:, :2] @ np.array(TABLE) / 2 + matrix[:, 2]
    return np.column_stack([rot @ matrix[:, :2], rot @ (matrix[:, 2] - centre) + centre + np.asarray(shift_m)])


MISPLACED = moved(NOMINAL)


def lab_file(tmp: Path, name: str = "lab.yaml") -> Path:
    """calib/example.yaml (the default virtual camera, the nominal placement) with a key of the lab's own."""
    path = tmp / name
    shutil.copy(REPO / "calib" / "example.yaml", path)
    text = path.read_text().replace("  plane_z_m: 0.0\n", "  plane_z_m: 0.0\n  tool_theta_deg: [180.0, 0.0, -90.0]\n")
    path.write_text(text + "lab_notes: {bench: 3, camera: overhead}\n")
    return path


def camera_url(emu) -> str:
    return f"emulator://127.0.0.1:{emu.scene_port}?encoding=raw"


def run_cli(*argv: str, ask: Optional[Callable[[str], str]] = None) -> tuple[int, str, str]:
    """``neucf calibrate-arm ARGV`` in-process: (exit code, stdout, stderr)."""
    from neucf_hw.cli.calibrate_arm import main
    from neucf_hw.cli.main import build_parser

    args = build_parser().parse_args(["calibrate-arm", *argv])
    out, err = io.StringIO(), io.StringIO()

    def no_stdin(prompt: str) -> str:
        raise EOFError

    code = main(args, out=out, err=err, ask=ask or no_stdin)
    return code, out.getvalue(), err.getvalue()


def tool_base(emu) -> np.ndarray:
    """The emulated tool's true position in the base frame (m)."""
    return np.asarray(emu.core.arm.tool_pose()[:3], float)


MAGENTA = (200, 60, 210)


def hide_marker(image: np.ndarray) -> np.ndarray:
    """Paint the marker's pixels table-grey (as if something hid it)."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    core = cv2.morphologyEx(cv2.inRange(hsv, (135, 80, 50), (179, 255, 255)), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    mask = cv2.dilate(core, np.ones((7, 7), np.uint8))  # and its anti-aliased rim
    image[mask > 0] = (200, 212, 218)
    return image


class TamperedSource:
    """A frame source whose frames ``fault(image, tool_base_m)`` changes, e.g. at some points only."""

    def __init__(self, source, emu, fault: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        self.source, self.emu, self.fault = source, emu, fault
        self.url, self.width, self.height, self.fps = source.url, source.width, source.height, source.fps

    def read(self):
        frame = self.source.read()
        if frame is None:
            return None
        return Frame(self.fault(frame.image.copy(), tool_base(self.emu)), frame.t, frame.index)

    def discard_queued(self) -> None:
        self.source.discard_queued()

    def close(self) -> None:
        self.source.close()


def tamper(monkeypatch, emu, fault) -> None:
    """Make the CLI's camera a TamperedSource over the emulator's."""
    import neucf_hw.camera.sources as sources

    real = sources.open_source
    monkeypatch.setattr(sources, "open_source", lambda url: TamperedSource(real(url), emu, fault))


def near(base: np.ndarray, *points: tuple[float, float], within_m: float = 0.01) -> bool:
    return any(math.hypot(base[0] - x, base[1] - y) < within_m for x, y in points)
