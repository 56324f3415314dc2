"""The lockstep clock's socket, defined once for both ends (kortex_emulator/scene/clock_socket.py
serves it, neucf_hw/experiments/lockstep.py calls it): frames as on the Kortex TCP stream
(``neucf_hw.kortex.framing``), each holding one byte that says what it is (``REQUEST``: an
AdvanceRequest, ``REPLY``: an AdvanceReply), then the serialized message. The byte also keeps a
frame from being empty, as an AdvanceRequest of 0 s without options serializes to nothing.
"""
from __future__ import annotations

from typing import TypeVar

from google.protobuf.message import DecodeError, Message

from .kortex.framing import encode_tcp

REQUEST = 1
REPLY = 2
M = TypeVar("M", bound=Message)


def pack(kind: int, message: Message) -> bytes:
    """One framed message, ready for a single write."""
    return encode_tcp(bytes((kind,)) + message.SerializeToString())


def unpack(kind: int, frame: bytes, cls: type[M]) -> M:
    """The message of one frame; ValueError naming the problem when it is not a ``kind`` frame."""
    if not frame or frame[0] != kind:
        raise ValueError(f"expected a lockstep clock frame of kind {kind}, got kind {frame[0] if frame else None}")
    try:
        return cls.FromString(frame[1:])
    except DecodeError as exc:
        raise ValueError(f"the frame is not an {cls.DESCRIPTOR.name}: {exc}") from None
