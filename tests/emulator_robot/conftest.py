import os
from pathlib import Path

import pytest


def shared_dir() -> Path | None:
    env = os.environ.get("NEUCF_SHARED")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / ".." / "shared")
    for c in candidates:
        if (c / "reference" / "gen3_lite" / "GEN3-LITE.urdf").is_file():
            return c
    return None


@pytest.fixture(scope="session")
def urdf_path() -> Path:
    d = shared_dir()
    if d is None:
        pytest.skip("shared reference data (GEN3-LITE.urdf) not available")
    return d / "reference" / "gen3_lite" / "GEN3-LITE.urdf"
