"""The embedded world: a lockstep kortex_emulator on free loopback ports, with its virtual camera,
driven through the real sockets (what `neucf run` / `neucf experiments` use without an arm)."""
from __future__ import annotations

import contextlib
from typing import Iterator

from .world import EmulatorWorld

CAMERA_SIZE = (960, 540)  # keeps batches fast; detection is the same code at any size
CAMERA_FPS = 15.0


@contextlib.contextmanager
def embedded_world() -> Iterator[EmulatorWorld]:
    """A fresh emulator and the world on it; both stopped on exit (also on an error or Ctrl-C)."""
    from kortex_emulator.config import CameraConfig
    from kortex_emulator.emulator import Emulator, loopback_config

    cfg = loopback_config(camera=CameraConfig(width=CAMERA_SIZE[0], height=CAMERA_SIZE[1], fps=CAMERA_FPS))
    with Emulator(cfg) as emu:
        world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=CAMERA_FPS)
        try:
            yield world
        finally:
            world.close()
