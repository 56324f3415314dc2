"""Client transports: TCP (framed stream) and UDP (one frame per datagram).

A transport moves serialized Frames; it knows nothing of headers. It has no thread of its own:
whoever reads (the Router's leading caller, or its idle reader) calls ``receive``, so a response
is read by the thread that waits for it instead of being handed over from a receive thread.
One thread at a time may call ``receive``; ``wait_readable`` may run alongside it; ``send`` may
be called from any thread. A lost connection raises KortexConnectionError from ``receive`` and
``send``, and ``lost`` then holds the reason (None when the client closed it).
"""
from __future__ import annotations

import logging
import os
import select
import socket
import struct
import threading
import time
from typing import Optional

from . import interrupts
from .errors import KortexConnectionError
from .framing import MAX_UDP_DATAGRAM, TcpFrameReader, check_udp, encode_tcp

log = logging.getLogger(__name__)

_RECV_BYTES = 1 << 16
_yield_cpu = getattr(os, "sched_yield", lambda: None)
_WAIT_SLICE_S = interrupts.SLICE_S  # longest a blocking read waits before the deadline (or a Ctrl-C) is looked at again


def _timeval(seconds: float) -> bytes:
    return struct.pack("ll", int(seconds), int(seconds % 1 * 1e6))
_POLL_IN = select.POLLIN | select.POLLPRI | select.POLLERR | select.POLLHUP


class Transport:
    """Common surface of TcpTransport and UdpTransport."""

    kind = "?"
    _recv_bytes = _RECV_BYTES

    def __init__(self) -> None:
        self._send_lock = threading.Lock()
        self._closed = threading.Event()
        self._closing = False  # close() was called: the end is not a loss
        self._sock: socket.socket | None = None
        self._reader_poll: Optional[select.poll] = None  # the reading thread's
        self._watch_poll: Optional[select.poll] = None  # wait_readable's (poll objects are single-thread)
        self.lost: Optional[BaseException] = None
        self.peer: tuple[str, int] = ("", 0)
        self._wait_slice = 0.0  # > 0: blocking reads time out after this long (see _adopt)

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def wait_closed(self, timeout: float) -> bool:
        return self._closed.wait(timeout)

    def _adopt(self, sock: socket.socket) -> None:
        self._sock = sock
        try:  # a blocking recv gives up after this long (EAGAIN)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, _timeval(_WAIT_SLICE_S))
            self._wait_slice = _WAIT_SLICE_S
        except (OSError, AttributeError, struct.error):
            self._wait_slice = 0.0  # poll + non-blocking recv instead
        self._reader_poll, self._watch_poll = select.poll(), select.poll()
        self._reader_poll.register(sock, _POLL_IN)
        self._watch_poll.register(sock, _POLL_IN)

    def send(self, frame: bytes) -> None:
        raise NotImplementedError

    def receive(self, timeout: float, spin: float = 0.0) -> list[bytes]:
        """Frames that arrive within ``timeout`` s (0: only those already here); maybe none.

        With ``spin`` > 0 the socket is polled without sleeping for up to that long first: on an
        idle machine a thread woken from sleep costs tens of microseconds, more than a reply over
        loopback takes to arrive. Between polls the CPU is yielded to any thread waiting for it:
        the kernel often wakes the peer's thread on the CPU of the thread that sent to it, and it
        would otherwise wait for the spin to end (its reply then comes after the spin budget).
        """
        sock = self._sock
        if sock is None or self._closed.is_set():
            raise self._closed_error()
        data = None
        if spin > 0 or timeout <= 0:
            data = self._recv_now(sock)
        if data is None and spin > 0:
            end = time.perf_counter() + min(spin, timeout)
            while data is None and time.perf_counter() < end:
                _yield_cpu()  # a thread the kernel woke on this CPU (a local server's, say) runs now, not after the spin
                data = self._recv_now(sock)
        if data is None and timeout > self._wait_slice > 0:
            # one syscall that waits and reads (the socket's SO_RCVTIMEO bounds it); the answer
            # is rarely there yet right after a send, so no non-blocking try first
            data = self._recv(sock, 0)
        elif data is None and timeout > 0:
            try:
                ready = self._reader_poll.poll(max(0, int(min(timeout, _WAIT_SLICE_S) * 1000 + 0.999)))
            except (OSError, ValueError) as exc:
                self._lost(exc)
                raise self._closed_error() from None
            if ready:
                data = self._recv(sock, socket.MSG_DONTWAIT)
        if data is None:
            return []
        return self._frames(data)

    def wait_readable(self, timeout: float) -> bool:
        """True when data (or the end of the connection) is waiting to be read."""
        if self._watch_poll is None or self._closed.is_set():
            self._closed.wait(timeout)
            return self._closed.is_set()
        try:
            return bool(self._watch_poll.poll(max(0, int(timeout * 1000))))
        except (OSError, ValueError):
            return True  # the socket is gone: the next receive reports it

    def _recv_now(self, sock: socket.socket) -> Optional[bytes]:
        return self._recv(sock, socket.MSG_DONTWAIT)

    def _recv(self, sock: socket.socket, flags: int) -> Optional[bytes]:
        """What the socket holds (waiting up to ``_wait_slice`` unless MSG_DONTWAIT), None if
        nothing; raises when the connection is over."""
        try:
            data = sock.recv(self._recv_bytes, flags)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:
            if self.kind == "udp":  # ICMP port unreachable after an earlier datagram: peer not (yet) there
                log.debug("UDP %s:%s refused a datagram", *self.peer)
                return None
            self._lost(KortexConnectionError(f"connection to {self.peer[0]}:{self.peer[1]} refused"))
            raise self._closed_error() from None
        except OSError as exc:
            self._lost(KortexConnectionError(f"connection to {self.peer[0]}:{self.peer[1]} lost: {exc}"))
            raise self._closed_error() from None
        if not data and self.kind == "tcp":
            self._lost(KortexConnectionError(f"{self.peer[0]}:{self.peer[1]} closed the connection"))
            raise self._closed_error()
        return data

    def _frames(self, data: bytes) -> list[bytes]:
        raise NotImplementedError

    def _closed_error(self) -> KortexConnectionError:
        if self.lost is not None:
            return KortexConnectionError(str(self.lost))
        return KortexConnectionError(f"{self.kind} connection to {self.peer[0]}:{self.peer[1]} is closed")

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closing = True
        self._closed.set()
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)  # wakes a thread waiting in poll
            except OSError:
                pass
            sock.close()

    def _lost(self, exc: BaseException) -> None:
        if self._closed.is_set():
            return
        if not self._closing:
            self.lost = exc
        self._closed.set()
        if self._sock is not None:
            self._sock.close()


class TcpTransport(Transport):
    kind = "tcp"

    def __init__(self, host: str, port: int, connect_timeout: float = 5.0) -> None:
        super().__init__()
        self.peer = (host, port)
        try:
            sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as exc:
            raise KortexConnectionError(f"cannot reach {host}:{port} over TCP: {exc}") from None
        sock.settimeout(None)  # blocking sendall; reads never block (MSG_DONTWAIT + poll)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._adopt(sock)
        self._reader = TcpFrameReader()

    def send(self, frame: bytes) -> None:
        data = encode_tcp(frame)
        with self._send_lock:
            if self._closed.is_set():
                raise KortexConnectionError(f"connection to {self.peer[0]}:{self.peer[1]} is closed")
            try:
                self._sock.sendall(data)  # one write per frame
            except OSError as exc:
                self._lost(exc)
                raise KortexConnectionError(f"sending to {self.peer[0]}:{self.peer[1]} failed: {exc}") from None

    def _frames(self, data: bytes) -> list[bytes]:
        frames = self._reader.feed(data)
        if self._reader.problems:
            for problem in self._reader.take_problems():
                log.warning("TCP stream from %s:%s: %s", *self.peer, problem.detail)
        return frames


class UdpTransport(Transport):
    kind = "udp"
    _recv_bytes = MAX_UDP_DATAGRAM + 1

    def __init__(self, host: str, port: int) -> None:
        super().__init__()
        self.peer = (host, port)
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.connect((host, port))
        except OSError as exc:
            raise KortexConnectionError(f"cannot open UDP to {host}:{port}: {exc}") from None
        self._adopt(sock)

    def send(self, frame: bytes) -> None:
        check_udp(frame)
        with self._send_lock:
            if self._closed.is_set():
                raise KortexConnectionError(f"UDP transport to {self.peer[0]}:{self.peer[1]} is closed")
            try:
                self._sock.send(frame)
            except OSError as exc:
                raise KortexConnectionError(f"UDP send to {self.peer[0]}:{self.peer[1]} failed: {exc}") from None

    def _frames(self, data: bytes) -> list[bytes]:
        return [data] if data else []  # one frame per datagram
