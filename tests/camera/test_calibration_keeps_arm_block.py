"""`neucf calibrate` writes the camera part of a calibration file and keeps its table_to_base block."""
from __future__ import annotations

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
