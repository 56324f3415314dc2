"""Shared fixtures: locating ../shared, free ports, an emulator started per test module."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path | None:
    """The reference material beside the repo (../shared), or $NEUCF_SHARED; None if absent."""
    env = os.environ.get("NEUCF_SHARED")
    for candidate in ([Path(env)] if env else []) + [REPO.parent / "shared"]:
        if candidate.is_dir():
            return candidate
    return None


@pytest.fixture
def shared() -> Path:
    path = shared_dir()
    if path is None:
        pytest.skip("../shared reference material is not present")
    return path
