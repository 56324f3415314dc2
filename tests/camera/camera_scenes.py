"""Rendered test scenes with known ground truth (helpers shared by the camera tests)."""
from __future__ import annotations

import numpy as np
from kortex_emulator.scene.render import Ball, CameraModel, RenderOptions

HARD = RenderOptions(noise_sigma=6.0, shadows=True, clutter=True, gradient=0.3, seed=11)

# name -> (camera, number of corners used for the calibration)
CAMERAS = {
    "overhead_rotated": (CameraModel(yaw_deg=8.0), 3),
    "overhead_rotated_far": (CameraModel(yaw_deg=-25.0, height_cm=125.0, fx=1500.0, fy=1500.0), 3),
    "tilted": (CameraModel(yaw_deg=12.0, tilt_deg=15.0), 4),
    "tilted_oblique": (CameraModel(yaw_deg=-30.0, height_cm=130.0, tilt_deg=-20.0, tilt_azimuth_deg=40.0), 4),
}


def random_balls(rng: np.random.Generator, n: int = 3, table=(52.0, 47.0), sep: float = 9.0,
                 margin: float = 2.5, avoid=((26.0, -14.0), (26.0, 4.0)), avoid_r: float = 8.0) -> list[Ball]:
    """n non-overlapping balls on the table, clear of the arm silhouette (base -> end-effector)."""
    out: list[Ball] = []
    a, b = np.array(avoid[0]), np.array(avoid[1])
    while len(out) < n:
        p = np.array([rng.uniform(margin, table[0] - margin), rng.uniform(margin, table[1] - margin)])
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        if np.linalg.norm(a + t * (b - a) - p) < avoid_r:
            continue
        if all(np.hypot(p[0] - o.x_cm, p[1] - o.y_cm) >= sep for o in out):
            out.append(Ball("target" if len(out) % 2 == 0 else "stop", float(p[0]), float(p[1])))
    return out
