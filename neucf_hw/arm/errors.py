"""Errors of the arm driver. Each carries the Kortex error and sub-error codes and says, in a
sentence a lab user understands, what went wrong and what to do."""
from __future__ import annotations

import math
import numbers

from ..kortex.errors import (KortexConnectionError, KortexError, KortexServerError, KortexSessionError,
                             KortexTimeoutError)


class ArmError(KortexError):
    """Root of driver errors; ``hint`` is what to try."""

    def __init__(self, message: str, error_code=None, sub_code=None, hint: str = "") -> None:
        self.hint = hint
        super().__init__(message, error_code, sub_code)

    def __str__(self) -> str:
        base = super().__str__()
        return f"{base}. {self.hint}" if self.hint else base


class ArmConnectionError(ArmError, KortexConnectionError):
    """The arm cannot be reached or the connection was lost."""


class ArmSessionError(ArmError, KortexSessionError):
    """The arm refused the session (credentials) or the session expired."""


class ArmTimeoutError(ArmError, KortexTimeoutError):
    """The arm did not answer, or a motion did not finish, in time."""


class ArmCommandError(ArmError):
    """The arm (or the driver's own safety checks) refused a command."""


class ArmFaultError(ArmCommandError):
    """The arm is in fault (e.g. after an emergency stop) and needs clear_faults()."""


class ArmMotionAborted(ArmCommandError):
    """A motion ended with ACTION_ABORT; ``sub_code`` holds the arm's abort details."""


def translate(exc: KortexError, doing: str) -> ArmError:
    """Wrap a wire-layer error into the driver's vocabulary, keeping its codes."""
    if isinstance(exc, ArmError):
        return exc
    if isinstance(exc, KortexSessionError):
        return ArmSessionError(f"{doing}: {exc.message}", exc.error_code, exc.sub_code,
                               hint="Check the user name and password in the arm URL (factory default admin:admin)")
    if isinstance(exc, KortexTimeoutError):
        return ArmTimeoutError(f"{doing}: {exc.message}", exc.error_code, exc.sub_code,
                               hint="Is the arm powered and on the network? Check the cable and the IP address")
    if isinstance(exc, KortexConnectionError):
        return ArmConnectionError(f"{doing}: {exc.message}", exc.error_code, exc.sub_code,
                                  hint="Check that the arm (or emulator) is running and reachable at that address")
    if isinstance(exc, KortexServerError):
        name = exc.sub_code_name
        if name in ("ROBOT_IN_FAULT", "ROBOT_IN_EMERGENCY_STOP"):
            return ArmFaultError(f"{doing}: {exc.message}", exc.error_code, exc.sub_code,
                                 hint="The arm is in fault: find the cause, then call clear_faults()")
        hints = {
            "CONTROL_OUTSIDE_WORKSPACE": "The target is outside the reachable workspace",
            "CONTROL_JOINT_POSITION_LIMIT": "The target needs a joint beyond its limits",
            "CONTROL_LARGE_SPEED": "Ask for a lower speed (the Gen3-lite moves at most 25 cm/s)",
            "WRONG_SERVOING_MODE": "Switch the servoing mode first (set_servoing_mode)",
            "INVALID_SESSION": "The session expired; reconnect",
            "SESSION_NOT_IN_CONTROL": "Another client holds control of the arm",
        }
        return ArmCommandError(f"{doing}: {exc}", exc.error_code, exc.sub_code, hint=hints.get(name, ""))
    return ArmError(f"{doing}: {exc.message}", exc.error_code, exc.sub_code)


def check_timeout(timeout_s: float) -> None:
    """A wait's timeout: a finite number of seconds >= 0 (a NaN one never expired)."""
    if isinstance(timeout_s, bool) or not isinstance(timeout_s, (int, float)) or not 0.0 <= timeout_s < float("inf"):
        raise ArmCommandError(f"timeout_s {timeout_s!r} must be a finite number of seconds >= 0",
                              sub_code="INVALID_PARAM")


def finite(value: object) -> bool:
    """A real, finite number (numpy's too; not a bool, not a string): what every command argument
    must be (``math.isfinite('1')`` raised a TypeError that named no argument)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
