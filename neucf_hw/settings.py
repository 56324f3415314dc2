"""Layered settings, in one place: a command-line value, then the environment, then the config
file (``$NEUCF_CONFIG`` or ``./neucf.yaml``). The config file may hold ``arm_url``, ``camera``
(a frame source URL) and ``calib`` (a calibration file), each a string.

``./neucf.yaml`` is optional; a file named by ``$NEUCF_CONFIG`` must exist (a typo there must not
quietly run on the embedded emulator instead of the lab's arm). A config file that cannot be
used raises ``SettingsError`` (a ValueError: bad input), one line naming the file and the key."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Optional

from .datafile import read_data_file

ENV_URL = "NEUCF_ARM_URL"
ENV_CONFIG = "NEUCF_CONFIG"
DEFAULT_CONFIG = "neucf.yaml"
#: The keys a config file may hold, each a string, and what it is (for the messages).
CONFIG_KEYS: dict[str, str] = {
    "arm_url": "an arm URL (kortex://USER:PASSWORD@HOST)",
    "camera": "a frame source URL (e.g. v4l2:///dev/video0)",
    "calib": "a calibration file's path (e.g. calib/lab.yaml)",
}
SECRET_KEYS = frozenset({"arm_url"})  # a message never shows their values (a URL holds a password)


class SettingsError(ValueError):
    """A config file that cannot be used: named but missing, unreadable, or a bad key or value."""


def _named_config() -> Optional[str]:
    """The config file ``$NEUCF_CONFIG`` names, or None when it is unset or empty."""
    return os.environ.get(ENV_CONFIG) or None


def config_path() -> Path:
    return Path(_named_config() or DEFAULT_CONFIG)


def load_config() -> dict[str, str]:
    """The config file's settings, every value checked (empty ones left out); {} where there is no
    ``./neucf.yaml``. SettingsError when ``$NEUCF_CONFIG`` names no file, or the file is unusable."""
    path, named = config_path(), _named_config()
    if not path.is_file():
        if named is None:
            return {}
        problem = "no such file" if not path.exists() else "not a file"
        raise SettingsError(f"{ENV_CONFIG}={named}: {problem} (fix the path, or unset {ENV_CONFIG} "
                            f"to use ./{DEFAULT_CONFIG})")
    data = read_data_file(path, "config file", SettingsError) or {}
    if not isinstance(data, dict):
        raise SettingsError(f"config file {path}: expected a mapping at the top level")
    unknown = set(data) - set(CONFIG_KEYS)
    if unknown:
        raise SettingsError(f"config file {path}: unknown key(s) {sorted(map(str, unknown))}; "
                            f"known: {', '.join(CONFIG_KEYS)}")
    return {key: _checked(path, key, value) for key, value in data.items() if value not in (None, "")}


def _checked(path: Path, key: str, value: Any) -> str:
    if not isinstance(value, str):
        shown = f"a value of type {type(value).__name__}" if key in SECRET_KEYS else repr(value)
        raise SettingsError(f"config file {path}: {key} must be {CONFIG_KEYS[key]} as a string, "
                            f"got {shown}")
    return value


def config_value(key: str) -> Optional[str]:
    """``key`` from the config file, or None where there is no file or no such key."""
    return load_config().get(key)


def configured_arm_url(url: Optional[str] = None) -> Optional[str]:
    """The arm URL by the layers above, or None when none of them gives one."""
    if url:
        return url
    if os.environ.get(ENV_URL):
        return os.environ[ENV_URL]
    return config_value("arm_url")
