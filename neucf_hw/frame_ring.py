"""Camera frames handed to loopback clients through shared memory instead of the gRPC stream
(the writer, used by kortex_emulator's scene service, and the reader, used by the camera's
emulator source: the slot layout is defined here once).

A 960x540 raw frame is 1.5 MB; over gRPC its copies and HTTP/2 flow control cost more than
rendering it. With encoding SHARED_MEMORY the emulator writes the pixels into the next slot of a
ring kept in one file (under /dev/shm where there is one, i.e. in memory) and answers with the
file, the slot and the frame index; the client copies the slot out (or, in lockstep, uses it in
place) and checks that the index at the slot's head is still the one it was promised (a reader
more than ``slots`` frames late gets an error, never another frame's pixels).

Slot layout: 8-byte little-endian frame index, then height*width*3 bytes. The file is removed
when the scene service stops; files of emulator processes that no longer exist are removed when
a new ring is made.
"""
from __future__ import annotations

import logging
import mmap
import os
import secrets
import struct
import tempfile
import threading
from pathlib import Path
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)

SLOTS = 4
HEADER = struct.Struct("<Q")
PREFIX = "neucf-frames-"


def ring_dir() -> Path:
    shm = Path("/dev/shm")
    return shm if shm.is_dir() and os.access(shm, os.W_OK) else Path(tempfile.gettempdir())


def _remove_orphans(folder: Path) -> None:
    """Rings left by emulator processes that died without stopping their scene service."""
    for f in folder.glob(f"{PREFIX}*"):
        try:
            pid = int(f.name[len(PREFIX):].split("-")[0])
            os.kill(pid, 0)
        except ProcessLookupError:
            f.unlink(missing_ok=True)
        except (ValueError, PermissionError, OSError):
            continue


class FrameRing:
    """``slots`` frames of ``nbytes`` pixels each in one memory-mapped file."""

    def __init__(self, nbytes: int, slots: int = SLOTS, folder: Path | None = None) -> None:
        folder = folder or ring_dir()
        _remove_orphans(folder)
        self.nbytes, self.slots = nbytes, slots
        self.slot_size = HEADER.size + nbytes
        self.path = folder / f"{PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.ftruncate(fd, self.slot_size * slots)
            self._map = mmap.mmap(fd, self.slot_size * slots)
        finally:
            os.close(fd)
        self._next = 0
        self._lock = threading.Lock()

    def put(self, image: np.ndarray, index: int) -> tuple[str, int, int]:
        """Write one frame; returns (path, slot offset, pixel bytes) for the answer."""
        data = np.ascontiguousarray(image)
        if data.nbytes != self.nbytes:
            raise ValueError(f"frame of {data.nbytes} bytes does not fit slots of {self.nbytes}")

        def fill(pixels: np.ndarray) -> int:
            pixels[:] = data.reshape(-1)
            return index

        path, offset, nbytes, _ = self.write(fill)
        return path, offset, nbytes

    def write(self, fill: Callable[[np.ndarray], int]) -> tuple[str, int, int, int]:
        """Let ``fill`` write a frame's pixels straight into the next slot (a flat writable uint8
        array of ``nbytes``; no copy) and return its index. Returns (path, slot offset, pixel
        bytes, index) for the answer."""
        with self._lock:
            offset = self._next * self.slot_size
            self._next = (self._next + 1) % self.slots
            HEADER.pack_into(self._map, offset, 0)  # invalid while the pixels are written
            index = fill(np.frombuffer(self._map, np.uint8, self.nbytes, offset + HEADER.size))
            HEADER.pack_into(self._map, offset, index)
        return str(self.path), offset, self.nbytes, index

    def close(self) -> None:
        try:
            self._map.close()
        finally:
            self.path.unlink(missing_ok=True)


class RingReader:
    """Copies frames out of the rings named in CameraFrame.shared_memory (maps each file once)."""

    def __init__(self) -> None:
        self._maps: dict[str, mmap.mmap] = {}

    def _map(self, path: str) -> mmap.mmap:
        m = self._maps.get(path)
        if m is None:
            with open(path, "rb") as f:
                m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            self._maps[path] = m
        return m

    def read(self, path: str, offset: int, size: int, index: int) -> np.ndarray:
        """The pixels of frame ``index`` (a flat uint8 copy); OSError when the file cannot be
        opened (not on this host), LookupError when the slot already holds a later frame."""
        pixels = self.view(path, offset, size, index).copy()
        self.check(path, offset, index)
        return pixels

    def view(self, path: str, offset: int, size: int, index: int) -> np.ndarray:
        """The pixels of frame ``index`` in place (a flat read-only view, no copy): they stay the
        frame's until the writer comes round to the slot again, so whoever uses them must
        :meth:`check` afterwards (or :meth:`holds`). Errors as :meth:`read`."""
        m = self._map(path)
        if offset + HEADER.size + size > len(m):
            raise LookupError(f"slot at {offset} (+{size} bytes) is outside the ring {path}")
        self.check(path, offset, index)
        return np.frombuffer(m, np.uint8, size, offset + HEADER.size)

    def holds(self, path: str, offset: int, index: int) -> bool:
        """Whether the slot at ``offset`` still holds frame ``index``."""
        return HEADER.unpack_from(self._map(path), offset)[0] == index

    def check(self, path: str, offset: int, index: int) -> None:
        """LookupError unless the slot still holds frame ``index``."""
        held = HEADER.unpack_from(self._map(path), offset)[0]
        if held != index:
            raise LookupError(f"frame {index} was overwritten in the ring before it was read "
                              f"(the slot holds frame {held})")

    def close(self) -> None:
        for m in self._maps.values():
            try:
                m.close()
            except BufferError:  # a borrowed view is still held: the map closes when the last one goes
                pass
        self._maps.clear()
