"""`neucf calibrate` writes the camera part of a calibration file and keeps its table_to_base block."""
from __future__ import annotations

import json

import cv2
import numpy as np
import yaml

from neucf_hw.arm import load_table_frame
from neucf_hw.camera.cli import calibrate


def test_recalibrating_the_camera_keeps_the_arm_block(tmp_path) -> None:
    img = np.full((540, 960, 3), 40, np.uint8)
    cv2.rectangle(img, (200, 100), (760, 460), (200, 200, 200), -1)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), img)
    out = tmp_path / "lab.yaml"
    block = {"matrix": [[0.0, 0.01, 0.1], [0.01, 0.0, -0.25]], "plane_z_m": 0.02}
    out.write_text(yaml.safe_dump({"table_to_base": block}))
    calibrate(image=frame, corners="760,460;200,460;200,100;760,100", out=out)
    data = yaml.safe_load(out.read_text())
    assert data["table_to_base"]["matrix"] == block["matrix"] and data["table_to_base"]["plane_z_m"] == 0.02
    assert "affine" in data and load_table_frame(out).plane_z_m == 0.02
    assert not list(tmp_path.glob(".lab.yaml.*"))  # written atomically, no temporary left


def test_and_the_record_of_how_the_arm_measured_it(tmp_path) -> None:
    """The arm_calibration block (the marker's height among it, which bring-up's check uses) goes
    with the table_to_base it describes; it was dropped, and the check fell back to 15 cm."""
    img = np.full((540, 960, 3), 40, np.uint8)
    cv2.rectangle(img, (200, 100), (760, 460), (200, 200, 200), -1)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), img)
    block = {"matrix": [[0.0, 0.01, 0.1], [0.01, 0.0, -0.25]], "plane_z_m": 0.02}
    record = {"date": "2026-12-24", "marker_height_cm": 12.5, "points_used": 9}
    for name in ("lab.yaml", "lab.json"):
        out = tmp_path / name
        out.write_text(json.dumps({"table_to_base": block, "arm_calibration": record}))  # JSON is YAML too
        calibrate(image=frame, corners="760,460;200,460;200,100;760,100", out=out)
        data = yaml.safe_load(out.read_text())
        assert data["arm_calibration"] == record and data["table_to_base"]["plane_z_m"] == 0.02, name
    out = tmp_path / "camera_only.yaml"  # without the table_to_base it describes, the record goes
    out.write_text(yaml.safe_dump({"arm_calibration": record}))
    calibrate(image=frame, corners="760,460;200,460;200,100;760,100", out=out)
    assert "arm_calibration" not in yaml.safe_load(out.read_text())
