"""Kortex errors: every exception carries the Kortex error code and sub-error code.

``KortexError`` is the root. ``KortexServerError`` is an error response from the arm (or the
emulator); ``KortexTimeoutError``, ``KortexSessionError`` and ``KortexConnectionError`` are raised
on the client side and are told apart so callers can separate network faults from robot faults.
"""
from __future__ import annotations

from ..pb import Errors_pb2

ErrorCode = Errors_pb2.ErrorCodes
SubErrorCode = Errors_pb2.SubErrorCodes


def error_name(code: int) -> str:
    try:
        return Errors_pb2.ErrorCodes.Name(code)
    except ValueError:
        return f"ERROR_{code}"


def sub_error_name(code: int) -> str:
    try:
        return Errors_pb2.SubErrorCodes.Name(code)
    except ValueError:
        return f"SUB_ERROR_{code}"


def sub_error_value(name_or_code: str | int) -> int:
    if isinstance(name_or_code, int):
        return name_or_code
    try:
        return Errors_pb2.SubErrorCodes.Value(name_or_code)
    except ValueError:
        raise ValueError(f"unknown Kortex sub-error code name {name_or_code!r}") from None


class KortexError(Exception):
    """An error with Kortex codes. ``str()`` names both codes and the text."""

    default_code = Errors_pb2.ERROR_INTERNAL
    default_sub_code = Errors_pb2.METHOD_FAILED

    def __init__(
        self, message: str = "", error_code: int | None = None, sub_code: int | str | None = None
    ) -> None:
        self.error_code = self.default_code if error_code is None else int(error_code)
        self.sub_code = self.default_sub_code if sub_code is None else sub_error_value(sub_code)
        self.message = message
        super().__init__(str(self))

    @property
    def error_name(self) -> str:
        return error_name(self.error_code)

    @property
    def sub_code_name(self) -> str:
        return sub_error_name(self.sub_code)

    def __str__(self) -> str:
        text = f"{self.error_name}/{self.sub_code_name} ({self.error_code}/{self.sub_code})"
        return f"{text}: {self.message}" if self.message else text


class KortexServerError(KortexError):
    """The peer answered with an error response. ``rpc`` names the call when known."""

    default_code = Errors_pb2.ERROR_PROTOCOL_SERVER

    def __init__(self, message="", error_code=None, sub_code=None, rpc: str = "") -> None:
        self.rpc = rpc
        super().__init__(message, error_code, sub_code)

    def __str__(self) -> str:
        base = super().__str__()
        return f"{self.rpc}: {base}" if self.rpc else base


class KortexClientError(KortexError):
    default_code = Errors_pb2.ERROR_PROTOCOL_CLIENT


class KortexTimeoutError(KortexClientError):
    """No response within the call's timeout."""

    default_sub_code = Errors_pb2.METHOD_TIMEOUT


class KortexSessionError(KortexClientError):
    """The session could not be created, was refused, or has expired."""

    default_sub_code = Errors_pb2.INVALID_SESSION


class KortexConnectionError(KortexClientError):
    """The transport failed: unreachable host, refused or lost connection."""

    default_sub_code = Errors_pb2.DEVICE_DISCONNECTED


class FrameError(KortexError):
    """A frame could not be decoded (bad magic, length, protobuf or header)."""

    default_code = Errors_pb2.ERROR_PROTOCOL_CLIENT
    default_sub_code = Errors_pb2.FRAME_DECODING_ERR
