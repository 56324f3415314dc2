"""Client transports: TCP (framed stream) and UDP (one frame per datagram).

A transport moves serialized Frames; it knows nothing of headers. Received frames go to the
``on_frame`` callback from a receive thread; a lost connection goes to ``on_close`` once.
"""
from __future__ import annotations

import logging
import socket
import threading
from typing import Callable, Optional

from .errors import KortexConnectionError
from .framing import MAX_UDP_DATAGRAM, TcpFrameReader, check_udp, encode_tcp

log = logging.getLogger(__name__)

FrameCallback = Callable[[bytes], None]
CloseCallback = Callable[[Optional[BaseException]], None]


class Transport:
    """Common surface of TcpTransport and UdpTransport."""

    kind = "?"

    def __init__(self) -> None:
        self.on_frame: FrameCallback = lambda data: None
        self.on_close: CloseCallback = lambda exc: None
        self._send_lock = threading.Lock()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self.peer: tuple[str, int] = ("", 0)

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"kortex-{self.kind}-rx", daemon=True)
        self._thread.start()

    def send(self, frame: bytes) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def _lost(self, exc: BaseException | None) -> None:
        first = not self._closed.is_set()
        self._closed.set()
        if self._sock is not None:
            self._sock.close()
        if first:
            self.on_close(exc)


class TcpTransport(Transport):
    kind = "tcp"

    def __init__(self, host: str, port: int, connect_timeout: float = 5.0) -> None:
        super().__init__()
        self.peer = (host, port)
        try:
            sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as exc:
            raise KortexConnectionError(f"cannot reach {host}:{port} over TCP: {exc}") from None
        sock.settimeout(None)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._reader = TcpFrameReader()

    def send(self, frame: bytes) -> None:
        data = encode_tcp(frame)
        with self._send_lock:
            if self._closed.is_set():
                raise KortexConnectionError(f"connection to {self.peer[0]}:{self.peer[1]} is closed")
            try:
                self._sock.sendall(data)
            except OSError as exc:
                self._lost(exc)
                raise KortexConnectionError(f"sending to {self.peer[0]}:{self.peer[1]} failed: {exc}") from None

    def _run(self) -> None:
        sock = self._sock
        exc: BaseException | None = None
        try:
            while not self._closed.is_set():
                data = sock.recv(1 << 16)
                if not data:
                    exc = KortexConnectionError(f"{self.peer[0]}:{self.peer[1]} closed the connection")
                    break
                for frame in self._reader.feed(data):
                    self.on_frame(frame)
                for problem in self._reader.take_problems():
                    log.warning("TCP stream from %s:%s: %s", *self.peer, problem.detail)
        except OSError as e:
            if not self._closed.is_set():
                exc = KortexConnectionError(f"connection to {self.peer[0]}:{self.peer[1]} lost: {e}")
        self._lost(exc)


class UdpTransport(Transport):
    kind = "udp"

    def __init__(self, host: str, port: int) -> None:
        super().__init__()
        self.peer = (host, port)
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.connect((host, port))
        except OSError as exc:
            raise KortexConnectionError(f"cannot open UDP to {host}:{port}: {exc}") from None
        self._sock = sock

    def send(self, frame: bytes) -> None:
        check_udp(frame)
        with self._send_lock:
            if self._closed.is_set():
                raise KortexConnectionError(f"UDP transport to {self.peer[0]}:{self.peer[1]} is closed")
            try:
                self._sock.send(frame)
            except OSError as exc:
                raise KortexConnectionError(f"UDP send to {self.peer[0]}:{self.peer[1]} failed: {exc}") from None

    def _run(self) -> None:
        sock = self._sock
        while not self._closed.is_set():
            try:
                data = sock.recv(MAX_UDP_DATAGRAM + 1)
            except ConnectionRefusedError:
                # ICMP port unreachable from an earlier datagram: the peer is not listening (yet)
                log.debug("UDP %s:%s refused a datagram", *self.peer)
                continue
            except OSError as e:
                if not self._closed.is_set():
                    self._lost(KortexConnectionError(f"UDP socket to {self.peer[0]}:{self.peer[1]} failed: {e}"))
                return
            if data:
                self.on_frame(data)
        self._lost(None)
