"""Transport framing. TCP: 8-byte magic, 4-byte big-endian length, one serialized Frame.
UDP: one bare Frame per datagram.

``TcpFrameReader`` is a push parser: feed it whatever ``recv`` returned and take complete frames
out. Unlike the official Python client it resynchronises by scanning for the magic after
garbage, and it rejects a length above ``MAX_FRAME_LENGTH`` without allocating it.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

MAGIC = b"\x07xEtRoK\x07"  # 07 78 45 74 52 6F 4B 07
PREFIX_LENGTH = len(MAGIC) + 4
MAX_FRAME_LENGTH = 16 * 1024 * 1024  # 16 MiB: the largest frame a peer may announce
MAX_UDP_DATAGRAM = 65507  # 65535 - 20 (IP) - 8 (UDP)
_LENGTH = struct.Struct(">I")


def encode_tcp(frame: bytes) -> bytes:
    """Prefix one serialized Frame for the TCP stream (send the result in one write)."""
    if len(frame) > MAX_FRAME_LENGTH:
        raise ValueError(f"frame of {len(frame)} bytes exceeds the {MAX_FRAME_LENGTH}-byte limit")
    return b"".join((MAGIC, _LENGTH.pack(len(frame)), frame))  # one copy of the frame, not two


def check_udp(frame: bytes) -> bytes:
    if len(frame) > MAX_UDP_DATAGRAM:
        raise ValueError(f"frame of {len(frame)} bytes exceeds the UDP datagram limit {MAX_UDP_DATAGRAM}")
    return frame


@dataclass
class StreamProblem:
    """Something the reader skipped; reported so the server can log it and count it."""

    kind: str  # "garbage" | "oversize" | "empty" | "truncated"
    detail: str
    skipped: int = 0


def _bad_prefix_skip(buf: bytearray) -> int:
    """Bytes to drop after a rejected prefix: stop where a real magic may begin inside it
    (garbage ending in MAGIC[:-1] completes a false magic with the real magic's first byte)."""
    for k in range(1, PREFIX_LENGTH):
        if MAGIC.startswith(bytes(buf[k:k + len(MAGIC)])):
            return k
    return PREFIX_LENGTH


@dataclass
class TcpFrameReader:
    max_length: int = MAX_FRAME_LENGTH
    _buf: bytearray = field(default_factory=bytearray)
    problems: list[StreamProblem] = field(default_factory=list)

    @property
    def pending(self) -> int:
        """Bytes held that do not yet form a complete frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete frames now available, in order."""
        if self._buf or type(data) is not bytes:
            self._buf += data
            return self._drain([])
        # Fast path, the usual case: nothing held back and ``data`` starts with whole frames.
        # Slice them straight out of ``data`` (one copy each); only a remainder is buffered.
        frames: list[bytes] = []
        pos, n = 0, len(data)
        while n - pos >= PREFIX_LENGTH and data.startswith(MAGIC, pos):
            (length,) = _LENGTH.unpack_from(data, pos + len(MAGIC))
            end = pos + PREFIX_LENGTH + length
            if length == 0 or length > self.max_length or end > n:
                break
            frames.append(data[pos + PREFIX_LENGTH:end])
            pos = end
        if pos < n:
            self._buf += memoryview(data)[pos:]
            self._drain(frames)
        return frames

    def _drain(self, frames: list[bytes]) -> list[bytes]:
        """Take the complete frames out of the buffer, skipping (and reporting) what is not one."""
        buf = self._buf
        while True:
            start = buf.find(MAGIC)
            if start < 0:
                # keep a tail that could be the beginning of a magic
                keep = len(MAGIC) - 1
                if len(buf) > keep:
                    junk = len(buf) - keep
                    self._problem("garbage", f"{junk} bytes without a frame magic", junk)
                    del buf[:junk]
                return frames
            if start > 0:
                self._problem("garbage", f"{start} bytes before a frame magic", start)
                del buf[:start]
            if len(buf) < PREFIX_LENGTH:
                return frames
            (length,) = _LENGTH.unpack_from(buf, len(MAGIC))
            if length > self.max_length:
                skip = _bad_prefix_skip(buf)
                self._problem(
                    "oversize",
                    f"announced frame length {length} exceeds the {self.max_length}-byte limit",
                    skip,
                )
                del buf[:skip]
                continue
            if length == 0:
                skip = _bad_prefix_skip(buf)
                self._problem("empty", "frame of length 0", skip)
                del buf[:skip]
                continue
            end = PREFIX_LENGTH + length
            if len(buf) < end:
                return frames
            with memoryview(buf) as view:
                frames.append(bytes(view[PREFIX_LENGTH:end]))  # one copy (a bytearray slice would be two)
            del buf[:end]

    def close(self) -> None:
        """The stream ended: report a partial frame, if any, and drop it."""
        if self._buf:
            self._problem("truncated", f"stream closed with {len(self._buf)} bytes of an incomplete frame", len(self._buf))
            self._buf.clear()

    def take_problems(self) -> list[StreamProblem]:
        out, self.problems = self.problems, []
        return out

    def _problem(self, kind: str, detail: str, skipped: int) -> None:
        self.problems.append(StreamProblem(kind, detail, skipped))
