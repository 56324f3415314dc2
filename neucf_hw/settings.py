"""Layered settings, in one place: a command-line value, then the environment, then the config
file (``$NEUCF_CONFIG`` or ``./neucf.yaml``). The config file may hold ``arm_url``, ``camera``
(a frame source URL) and ``calib`` (a calibration file)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Optional

from .datafile import read_data_file

ENV_URL = "NEUCF_ARM_URL"
ENV_CONFIG = "NEUCF_CONFIG"
CONFIG_KEYS = ("arm_url", "camera", "calib")


def config_path() -> Path:
    return Path(os.environ.get(ENV_CONFIG, "neucf.yaml"))


def config_value(key: str) -> Optional[Any]:
    """``key`` from the config file, or None where there is no file or no such key."""
    path = config_path()
    if not path.is_file():
        return None
    data = read_data_file(path, "config file") or {}
    if not isinstance(data, dict):
        raise ValueError(f"config file {path}: expected a mapping at the top level")
    unknown = set(data) - set(CONFIG_KEYS)
    if unknown:
        raise ValueError(f"config file {path}: unknown key(s) {sorted(unknown)}; known: {', '.join(CONFIG_KEYS)}")
    value = data.get(key)
    return None if value in (None, "") else value


def configured_arm_url(url: Optional[str] = None) -> Optional[str]:
    """The arm URL by the layers above, or None when none of them gives one."""
    if url:
        return url
    if os.environ.get(ENV_URL):
        return os.environ[ENV_URL]
    value = config_value("arm_url")
    return None if value is None else str(value)
