"""The four 32-bit header words of a Kortex frame and their bit fields.

Bit layout (bit 31 most significant), as on the arm:

    frame_info    31-28 header version | 27-24 frame type | 23-16 device id
                  15-12 error code     | 11-0 sub-error code
    message_info  31-16 session id     | 15-0 message id (notifications: handle identifier)
    service_info  31-28 service version| 27-16 service id | 15-0 function id
    payload_info  31-24 reserved (0)   | 23-0 payload length

The words travel as protobuf ``fixed32`` fields of ``Kinova.Api.Header``.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

HEADER_VERSION = 1
SERVICE_VERSION = 1
MAX_PAYLOAD_LENGTH = (1 << 24) - 1  # what the 24-bit payload-length field can hold


class FrameType(enum.IntEnum):
    RESERVED = 0
    REQUEST = 1
    RAW = 2
    RESPONSE = 3
    NOTIFICATION = 5
    PING = 7
    PONG = 8


def function_uid(service_id: int, function_id: int) -> int:
    """UID = service id << 16 | function id (28 bits)."""
    if not 0 <= service_id <= 0xFFF:
        raise ValueError(f"service id {service_id} does not fit in 12 bits")
    if not 0 <= function_id <= 0xFFFF:
        raise ValueError(f"function id {function_id} does not fit in 16 bits")
    return (service_id << 16) | function_id


def split_uid(uid: int) -> tuple[int, int]:
    """Inverse of function_uid: (service id, function id)."""
    if not 0 <= uid <= 0x0FFFFFFF:
        raise ValueError(f"function UID 0x{uid:x} does not fit in 28 bits")
    return uid >> 16, uid & 0xFFFF


def _check(name: str, value: int, bits: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ValueError(f"{name} must be an int, got {type(value).__name__}")
    if not 0 <= value < (1 << bits):
        raise ValueError(f"{name} {value} does not fit in {bits} bits")
    return value


@dataclass(frozen=True)
class HeaderFields:
    """Decoded header. ``encode()`` validates every field; ``decode()`` accepts any words."""

    frame_type: int = FrameType.REQUEST
    session_id: int = 0
    message_id: int = 0
    service_id: int = 0
    function_id: int = 0
    payload_length: int = 0
    device_id: int = 0
    error_code: int = 0
    error_sub_code: int = 0
    header_version: int = HEADER_VERSION
    service_version: int = SERVICE_VERSION
    payload_reserved: int = 0

    @property
    def uid(self) -> int:
        return (self.service_id << 16) | self.function_id

    def encode(self) -> tuple[int, int, int, int]:
        """The four words (frame_info, message_info, service_info, payload_info)."""
        frame_info = (
            _check("header version", self.header_version, 4) << 28
            | _check("frame type", int(self.frame_type), 4) << 24
            | _check("device id", self.device_id, 8) << 16
            | _check("error code", self.error_code, 4) << 12
            | _check("sub-error code", self.error_sub_code, 12)
        )
        message_info = (
            _check("session id", self.session_id, 16) << 16
            | _check("message id", self.message_id, 16)
        )
        service_info = (
            _check("service version", self.service_version, 4) << 28
            | _check("service id", self.service_id, 12) << 16
            | _check("function id", self.function_id, 16)
        )
        payload_info = (
            _check("payload reserved bits", self.payload_reserved, 8) << 24
            | _check("payload length", self.payload_length, 24)
        )
        return frame_info, message_info, service_info, payload_info

    @classmethod
    def decode(
        cls, frame_info: int, message_info: int, service_info: int, payload_info: int
    ) -> "HeaderFields":
        if not (type(frame_info) is type(message_info) is type(service_info) is type(payload_info) is int
                and 0 <= frame_info <= _WORD and 0 <= message_info <= _WORD and 0 <= service_info <= _WORD
                and 0 <= payload_info <= _WORD):
            words = (frame_info, message_info, service_info, payload_info)
            for name, word in zip(("frame_info", "message_info", "service_info", "payload_info"), words):
                _check(name, word, 32)
        return cls.from_words(frame_info, message_info, service_info, payload_info)

    @classmethod
    def from_words(cls, frame_info: int, message_info: int, service_info: int, payload_info: int) -> "HeaderFields":
        """``decode`` for four words already known to be 32-bit unsigned ints (read by struct)."""
        # Every frame on the wire passes here: fill the frozen instance's fields in one step
        # instead of the dataclass __init__'s twelve guarded assignments (2x faster).
        h = _new(cls)
        h.__dict__.update(
            frame_type=(frame_info >> 24) & 0xF,
            session_id=message_info >> 16,
            message_id=message_info & 0xFFFF,
            service_id=(service_info >> 16) & 0xFFF,
            function_id=service_info & 0xFFFF,
            payload_length=payload_info & 0xFFFFFF,
            device_id=(frame_info >> 16) & 0xFF,
            error_code=(frame_info >> 12) & 0xF,
            error_sub_code=frame_info & 0xFFF,
            header_version=frame_info >> 28,
            service_version=service_info >> 28,
            payload_reserved=payload_info >> 24,
        )
        return h


_WORD = 0xFFFFFFFF
_new = object.__new__
