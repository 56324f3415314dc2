"""One driver for the real Gen3-lite and the emulator, chosen by URL.

    from neucf_hw.arm import open_arm
    with open_arm("kortex://admin:admin@192.168.1.10", calib="calib/lab.yaml") as arm:
        arm.home()
        arm.move_to(27, 35, speed_cm_s=10)

Configuration is layered (``resolve_arm_url``): the ``url`` argument, then the ``NEUCF_ARM_URL``
environment variable, then the ``arm_url`` key of the config file (``$NEUCF_CONFIG`` or
``./neucf.yaml``). Backends are registered by scheme and imported lazily.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Optional

from .driver import ArmDriver, ArmInfo, ArmLimits, FeedbackSample, MotionResult, MAX_SPEED_CM_S
from .errors import (ArmCommandError, ArmConnectionError, ArmError, ArmFaultError, ArmMotionAborted,
                     ArmSessionError, ArmTimeoutError)
from .table import TableFrame, TableFrameError, load_table_frame
from .url import ArmUrl, parse_arm_url
from ..settings import ENV_CONFIG, ENV_URL, config_path, configured_arm_url

BACKENDS: dict[str, str] = {"kortex": "neucf_hw.arm.kortex_arm:KortexArm"}


def resolve_arm_url(url: Optional[str] = None) -> str:
    """The arm URL by the layers of ``neucf_hw.settings``; ValueError when none gives one."""
    resolved = configured_arm_url(url)
    if resolved is None:
        raise ValueError(f"no arm URL: pass one, set {ENV_URL}, or put arm_url in {config_path()}")
    return resolved


def check_arm_url(url: Optional[str] = None) -> ArmUrl:
    """The resolved arm URL, parsed and checked against the known backends (nothing connects);
    errors never show the password."""
    parsed = parse_arm_url(resolve_arm_url(url))
    if parsed.scheme not in BACKENDS:
        raise ValueError(f"arm URL {parsed.redacted()!r}: unknown scheme {parsed.scheme!r}; known: "
                         f"{', '.join(s + '://' for s in sorted(BACKENDS))}")
    return parsed


def open_arm(url: Optional[str] = None, calib: str | Path | TableFrame | None = None, **kwargs) -> ArmDriver:
    """Connect to the arm at ``url`` (see module docstring); ``calib`` gives the table frame."""
    parsed = check_arm_url(url)
    module_name, cls_name = BACKENDS[parsed.scheme].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    table = calib if isinstance(calib, TableFrame) or calib is None else load_table_frame(calib)
    return cls(parsed, table=table, **kwargs)


__all__ = [
    "open_arm", "check_arm_url", "resolve_arm_url", "ArmDriver", "ArmInfo", "ArmLimits", "FeedbackSample", "MotionResult",
    "MAX_SPEED_CM_S", "ArmError", "ArmCommandError", "ArmConnectionError", "ArmFaultError", "ArmMotionAborted",
    "ArmSessionError", "ArmTimeoutError", "TableFrame", "TableFrameError", "load_table_frame", "ArmUrl",
    "parse_arm_url", "BACKENDS",
]
