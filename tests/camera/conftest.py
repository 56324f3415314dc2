"""Fixtures for the camera tests."""
from __future__ import annotations

import pytest

from kortex_emulator.scene.render import CameraModel, Renderer, RenderOptions

from camera_scenes import CAMERAS, HARD


@pytest.fixture(scope="session")
def renderers() -> dict[str, Renderer]:
    return {name: Renderer(cam, options=HARD) for name, (cam, _) in CAMERAS.items()}


@pytest.fixture(scope="session")
def default_renderer() -> Renderer:
    return Renderer(CameraModel(), options=RenderOptions(noise_sigma=3.0, shadows=True, seed=5))
