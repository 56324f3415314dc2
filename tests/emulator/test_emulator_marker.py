"""The emulator's calibration marker: configuration, where it is, and that the virtual camera draws it."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from kortex_emulator.cli import build_parser, config_from_args
from kortex_emulator.config import EmulatorConfig, MarkerConfig
from kortex_emulator.emulator import Emulator, loopback_config


def test_marker_configuration() -> None:
    assert EmulatorConfig().marker.enabled is False  # a real arm comes without one
    cfg = EmulatorConfig.from_dict({"marker": {"enabled": True, "bgr": [10, 20, 30], "offset_m": 0.1}})
    assert cfg.marker == MarkerConfig(enabled=True, bgr=(10, 20, 30), diameter_cm=4.0, offset_m=0.1)
    for bad, message in (({"colour": 1}, "unknown marker setting"), ({"bgr": [1, 2]}, "marker.bgr"),
                         ({"bgr": [0, 0, 300]}, "marker.bgr"), ({"diameter_cm": 0}, "marker.diameter_cm"),
                         ({"offset_m": 1.0}, "marker.offset_m")):
        with pytest.raises(ValueError, match=message):
            EmulatorConfig.from_dict({"marker": bad})
    with pytest.raises(ValueError, match="marker must be a mapping"):
        EmulatorConfig.from_dict({"marker": [1]})
    args = build_parser().parse_args(["--marker"])
    assert config_from_args(args).marker.enabled
    assert not config_from_args(build_parser().parse_args([])).marker.enabled


def _magenta(image: np.ndarray) -> tuple[int, np.ndarray]:
    mask = cv2.inRange(cv2.cvtColor(image, cv2.COLOR_BGR2HSV), (140, 90, 60), (172, 255, 255))
    vv, uu = np.nonzero(mask)
    return len(uu), np.array([uu.mean(), vv.mean()]) if len(uu) else np.full(2, np.nan)


def test_the_marker_sits_on_the_tool_axis_and_is_drawn_only_when_on() -> None:
    with Emulator(loopback_config(marker=MarkerConfig(enabled=True))) as emu:
        x, y, h = emu.core.marker_cm()
        ex, ey = emu.core.end_effector_cm()
        assert math.hypot(x - ex, y - ey) < 1e-6 and h == pytest.approx(15.0, abs=1e-4)  # tool straight down
        count, centre = _magenta(emu.scene.render())
        assert count > 1000
        camera = emu.scene.camera
        expected = camera.project(np.array([[x, y, -h]]))[0]
        assert np.hypot(*(centre - expected)) < 0.5
        # tilt the tool by 10 degrees: the cap, 15 cm up its axis, leaves the point above the tool
        pose = emu.core.arm.tool_pose()
        with emu.core.robot() as arm:
            arm.reach_pose([*pose[:3], pose[3] - 10.0, pose[4], pose[5]])
        emu.core.clock.advance(3.0)
        x2, y2, h2 = emu.core.marker_cm()
        ex, ey = emu.core.end_effector_cm()
        assert math.hypot(x2 - ex, y2 - ey) == pytest.approx(15.0 * math.sin(math.radians(10.0)), abs=0.05)
        assert h2 == pytest.approx(15.0 * math.cos(math.radians(10.0)), abs=0.05)
    with Emulator(loopback_config()) as emu:
        assert emu.core.marker_cm() is None and _magenta(emu.scene.render())[0] == 0
