#!/usr/bin/env python3
"""Camera benchmark: 1920x1080 frame -> beacon states on one core, plus renderer and corner timings.

    python tests/bench/bench_camera.py [--frames 200]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, RenderOptions, Scene  # noqa: E402
from neucf_hw.camera.calibration import calibrate_from_corners  # noqa: E402
from neucf_hw.camera.corners import find_table_corners  # noqa: E402
from neucf_hw.camera.pipeline import BeaconPipeline  # noqa: E402
from neucf_hw.camera.sources import Frame  # noqa: E402


def _ms(samples: list[float]) -> str:
    s = sorted(samples)
    return (f"median {statistics.median(s) * 1e3:.2f} ms, p90 {s[int(0.9 * (len(s) - 1))] * 1e3:.2f} ms, "
            f"max {s[-1] * 1e3:.2f} ms")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    for name, cam, n in (("overhead, affine", CameraModel(yaw_deg=8), 3),
                         ("tilted 15 deg, homography", CameraModel(yaw_deg=12, tilt_deg=15), 4)):
        r = Renderer(cam, options=RenderOptions(noise_sigma=6, shadows=True, clutter=True, gradient=0.3, seed=1))
        empty = r.render(Scene()).image
        t0 = time.perf_counter()
        corners = find_table_corners(empty)
        t_corners = time.perf_counter() - t0
        cal = calibrate_from_corners(corners[:n], resolution=(cam.width, cam.height), focal_px=cam.fx)
        pipe = BeaconPipeline(cal)
        render_t, proc = [], []
        for k in range(args.frames):
            balls = [Ball("target", 10 + 30 * rng.random(), 20 + 20 * rng.random()),
                     Ball("stop", 42 + 5 * rng.random(), 5 + 10 * rng.random())]
            t0 = time.perf_counter()
            img = r.render(Scene(beacons=balls, end_effector_cm=(26.0, 4.0))).image
            t1 = time.perf_counter()
            obs = pipe.process(Frame(img, k / 30.0, k))
            proc.append(time.perf_counter() - t1)
            render_t.append(t1 - t0)
            assert len(obs.beacons) >= 2
        print(f"[{name}] frame -> beacon states (1920x1080, 1 thread): {_ms(proc)}")
        print(f"[{name}] render 1920x1080 (noise, shadows, clutter, arm): {_ms(render_t)}")
        print(f"[{name}] automatic corners: {t_corners * 1e3:.1f} ms; detection downscale x{pipe.detector.factor}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
