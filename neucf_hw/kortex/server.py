"""Server side of the wire layer (used by kortex_emulator).

``KortexServer`` accepts TCP connections (one reader thread each) and serves a UDP socket. It
decodes frames, answers malformed requests with the arm's protocol errors, and hands well-formed
requests to a ``Dispatcher``. Every response goes out in one write. Nothing a peer sends can
crash a server thread: undecodable frames are counted and logged, handler exceptions become
ERROR_INTERNAL responses.
"""
from __future__ import annotations

import itertools
import logging
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Protocol

from google.protobuf.message import Message as PbMessage

from ..pb import Errors_pb2
from . import codec
from .errors import FrameError, KortexError
from .framing import MAX_UDP_DATAGRAM, TcpFrameReader, encode_tcp
from .header import HEADER_VERSION, FrameType
from .ids import RPCS_BY_UID, SERVICE_NAMES, describe_uid

log = logging.getLogger(__name__)
_conn_ids = itertools.count(1)


@dataclass
class Connection:
    """One peer: a TCP connection, or a UDP source address."""

    kind: str  # "tcp" | "udp"
    peer: tuple[str, int]
    _send: Callable[[bytes], None]
    id: int = field(default_factory=lambda: next(_conn_ids))
    state: dict[str, Any] = field(default_factory=dict)  # for the dispatcher (session, ...)
    closed: bool = False
    last_rx: float = field(default_factory=time.monotonic)
    frames_in: int = 0
    bad_frames: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def send(self, frame: bytes) -> bool:
        """Send one serialized Frame; False if the connection is gone."""
        if self.closed:
            return False
        with self._lock:
            try:
                self._send(frame)
                return True
            except OSError as exc:
                log.debug("send to %s %s:%s failed: %s", self.kind, *self.peer, exc)
                self.closed = True
                return False

    @property
    def label(self) -> str:
        return f"{self.kind}://{self.peer[0]}:{self.peer[1]}#{self.id}"


class Dispatcher(Protocol):
    def dispatch(self, conn: Connection, msg: codec.Message) -> Optional[bytes]:
        """Return a serialized response Frame (or None to stay silent)."""

    def connection_opened(self, conn: Connection) -> None: ...

    def connection_closed(self, conn: Connection) -> None: ...


Handler = Callable[[Connection, codec.Message], "PbMessage | bytes | None"]


class ServiceTable:
    """Function UID -> handler, with the arm's answers for what is not served.

    Unknown service -> UNSUPPORTED_SERVICE; unknown function of a known service ->
    UNSUPPORTED_METHOD; a real Kortex RPC that is not served -> UNIMPLEMENTED.
    """

    def __init__(self) -> None:
        self.handlers: dict[int, Handler] = {}

    def register(self, uid: int, handler: Handler) -> None:
        if uid in self.handlers:
            raise ValueError(f"{describe_uid(uid)} already has a handler")
        self.handlers[uid] = handler

    def lookup(self, uid: int) -> Handler:
        handler = self.handlers.get(uid)
        if handler is not None:
            return handler
        service_id = uid >> 16
        if service_id not in SERVICE_NAMES:
            raise KortexError(
                f"service {service_id} is not a Kortex service", Errors_pb2.ERROR_PROTOCOL_SERVER,
                Errors_pb2.UNSUPPORTED_SERVICE,
            )
        if uid not in RPCS_BY_UID:
            raise KortexError(
                f"{SERVICE_NAMES[service_id]} has no function {uid & 0xFFFF}",
                Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.UNSUPPORTED_METHOD,
            )
        raise KortexError(
            f"{RPCS_BY_UID[uid].qualified_name} is not implemented by this device",
            Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.UNIMPLEMENTED,
        )


def validate_request(msg: codec.Message) -> None:
    """Protocol checks every request passes before it reaches a handler."""
    h = msg.header
    if h.header_version != HEADER_VERSION:
        raise KortexError(
            f"header version {h.header_version} is not supported (expected {HEADER_VERSION})",
            Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.INCOMPATIBLE_HEADER_VERSION,
        )
    if h.frame_type != FrameType.REQUEST:
        raise KortexError(
            f"frame type {h.frame_type} is not accepted from a client (only requests)",
            Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.UNSUPPORTED_FRAME_TYPE,
        )


#: ``udp_timing(arrived, received, sent)``: wall-clock (time.time) seconds of a datagram's kernel
#: arrival, of its receipt by the UDP thread and of the reply's send (the stall log's seam).
UdpTiming = Callable[[float, float, float], None]
SEND_TIMEOUT_S = 2  # a peer that takes nothing for this long is dropped, not waited for


def _sender(sock: socket.socket) -> Callable[[bytes], None]:
    """How a TCP peer is sent to. One that does not read fills its socket's buffer; a send then
    waits SEND_TIMEOUT_S at most (SO_SNDTIMEO), and the connection is shut down: notifications go
    out on one thread for every client, and one peer that did not read froze them for all."""
    def send(frame: bytes) -> None:
        try:
            sock.sendall(frame)
        except OSError:
            try:
                sock.shutdown(socket.SHUT_RDWR)  # its reader sees the end: the session closes, its motion stops
            except OSError:
                pass
            raise
    return send


_SO_TIMESTAMPNS = 35  # Linux: kernel receive timestamps (struct timespec) as ancillary data


def _enable_rx_timestamps(udp: socket.socket) -> None:
    if sys.platform.startswith("linux"):
        try:
            udp.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        except OSError:
            pass


def _rx_timestamp(ancdata: list, default: float) -> float:
    for level, kind, data in ancdata:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
            sec, nsec = struct.unpack_from("qq", data)
            return sec + nsec * 1e-9
    return default


def _bound(kind: int, host: str, port: int) -> socket.socket:
    """A socket bound to (host, port); a failure names the address (OSError, errno kept)."""
    sock = socket.socket(socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        what = "tcp" if kind == socket.SOCK_STREAM else "udp"
        raise OSError(exc.errno, f"cannot bind {what} {host}:{port}: {exc.strerror or exc}") from None
    return sock


class KortexServer:
    """TCP + UDP front end. ``start()`` binds; ports of 0 pick free ones."""

    def __init__(self, dispatcher: Dispatcher, host: str = "127.0.0.1", tcp_port: int = 10000,
                 udp_port: Optional[int] = 10001, udp_timing: Optional[UdpTiming] = None) -> None:
        self.dispatcher = dispatcher
        self.udp_timing = udp_timing
        self.host = host
        self._tcp_port = tcp_port
        self._udp_port = udp_port
        self._tcp: Optional[socket.socket] = None
        self._udp: Optional[socket.socket] = None
        self._threads: list[threading.Thread] = []
        self._stopping = threading.Event()
        self._conns: dict[int, tuple[Connection, socket.socket]] = {}
        self._udp_conns: dict[tuple[str, int], Connection] = {}
        self._lock = threading.Lock()
        self.stats = {"frames": 0, "bad_frames": 0, "garbage_bytes": 0, "connections": 0}

    # ----------------------------------------------------------------- control
    def start(self) -> "KortexServer":
        tcp = _bound(socket.SOCK_STREAM, self.host, self._tcp_port)
        udp = None
        try:
            tcp.listen(16)
            if self._udp_port is not None:
                udp = _bound(socket.SOCK_DGRAM, self.host, self._udp_port)
        except OSError:
            tcp.close()  # a port in use leaves nothing half-started behind
            raise
        self._tcp, self._udp = tcp, udp
        self._spawn(self._accept_loop, "kortex-accept")
        if udp is not None:
            self._spawn(self._udp_loop, "kortex-udp")
        log.info("serving Kortex on tcp://%s:%d%s", self.host, self.tcp_port,
                 f" and udp://{self.host}:{self.udp_port}" if self._udp else "")
        return self

    @property
    def tcp_port(self) -> int:
        return self._tcp.getsockname()[1] if self._tcp else self._tcp_port

    @property
    def udp_port(self) -> Optional[int]:
        return self._udp.getsockname()[1] if self._udp else None

    def connections(self) -> list[Connection]:
        with self._lock:
            return [c for c, _ in self._conns.values()] + list(self._udp_conns.values())

    def drop_connection(self, conn: Connection) -> None:
        """Close a TCP connection from the server side (e.g. session expired)."""
        with self._lock:
            entry = self._conns.get(conn.id)
        if entry:
            try:
                entry[1].shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def forget_udp_peer(self, conn: Connection) -> None:
        with self._lock:
            if self._udp_conns.get(conn.peer) is conn:
                del self._udp_conns[conn.peer]

    def stop(self) -> None:
        self._stopping.set()
        for sock in (self._tcp, self._udp):
            if sock is not None:
                try:
                    sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                sock.close()
        with self._lock:
            conns = list(self._conns.values())
        for _, sock in conns:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)

    def __enter__(self) -> "KortexServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _spawn(self, target: Callable[..., None], name: str, *args: Any) -> None:
        t = threading.Thread(target=target, args=args, name=name, daemon=True)
        t.start()
        self._threads = [x for x in self._threads if x.is_alive()] + [t]

    # -------------------------------------------------------------------- TCP
    def _accept_loop(self) -> None:
        while not self._stopping.is_set():
            try:
                sock, addr = self._tcp.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, struct.pack("ll", int(SEND_TIMEOUT_S), 0))
            conn = Connection("tcp", (addr[0], addr[1]), _sender(sock))
            with self._lock:
                self._conns[conn.id] = (conn, sock)
                self.stats["connections"] += 1
            self._spawn(self._tcp_loop, f"kortex-conn-{conn.id}", conn, sock)

    def _tcp_loop(self, conn: Connection, sock: socket.socket) -> None:
        reader = TcpFrameReader()
        log.info("connection from %s", conn.label)
        try:
            self.dispatcher.connection_opened(conn)
            while not self._stopping.is_set():
                try:
                    data = sock.recv(1 << 16)
                except OSError:
                    break
                if not data:
                    break
                for frame in reader.feed(data):
                    reply = self._handle(conn, frame)
                    if reply is not None:
                        conn.send(encode_tcp(reply))
                for problem in reader.take_problems():
                    self.stats["garbage_bytes"] += problem.skipped
                    log.warning("%s: %s", conn.label, problem.detail)
            reader.close()
            for problem in reader.take_problems():
                log.warning("%s: %s", conn.label, problem.detail)
        finally:
            conn.closed = True
            with self._lock:
                self._conns.pop(conn.id, None)
            try:
                sock.close()
            except OSError:
                pass
            try:
                self.dispatcher.connection_closed(conn)
            except Exception:
                log.exception("connection_closed handler failed for %s", conn.label)
            log.info("connection %s closed", conn.label)

    # -------------------------------------------------------------------- UDP
    def _udp_loop(self) -> None:
        udp = self._udp
        timing = self.udp_timing
        if timing is not None:
            _enable_rx_timestamps(udp)  # without them, arrival = receipt
        while not self._stopping.is_set():
            try:
                if timing is None:
                    data, addr = udp.recvfrom(MAX_UDP_DATAGRAM + 1)
                else:
                    data, ancdata, _, addr = udp.recvmsg(MAX_UDP_DATAGRAM + 1, 64)
                    received = time.time()
                    arrived = _rx_timestamp(ancdata, received)
            except OSError:
                return
            if not addr:  # the socket was shut down
                return
            peer = (addr[0], addr[1])
            with self._lock:
                conn = self._udp_conns.get(peer)
                if conn is None:
                    conn = Connection("udp", peer, lambda b, a=peer: udp.sendto(b, a))
                    self._udp_conns[peer] = conn
                    new = True
                else:
                    new = False
            if new:
                self.dispatcher.connection_opened(conn)
            if len(data) > MAX_UDP_DATAGRAM:
                self.stats["bad_frames"] += 1
                log.warning("%s: datagram over %d bytes dropped", conn.label, MAX_UDP_DATAGRAM)
                continue
            reply = self._handle(conn, data)
            if reply is not None:
                conn.send(reply)
            if timing is not None:
                timing(arrived, received, time.time())

    # --------------------------------------------------------------- dispatch
    def _handle(self, conn: Connection, frame: bytes) -> Optional[bytes]:
        conn.last_rx = time.monotonic()
        conn.frames_in += 1
        self.stats["frames"] += 1
        try:
            msg = codec.decode(frame)
        except FrameError as exc:
            conn.bad_frames += 1
            self.stats["bad_frames"] += 1
            log.warning("%s: dropped undecodable frame: %s", conn.label, exc.message)
            return None
        session_id = conn.state.get("session_id", 0)
        try:
            validate_request(msg)
            return self.dispatcher.dispatch(conn, msg)
        except KortexError as exc:
            if msg.header.frame_type in (FrameType.RESPONSE, FrameType.NOTIFICATION):
                log.warning("%s: ignored a %s frame from a client", conn.label, FrameType(msg.header.frame_type).name)
                return None
            log.info("%s: %s -> %s", conn.label, describe_uid(msg.header.uid), exc)
            return codec.error_response(msg.header, session_id, exc.error_code, exc.sub_code, exc.message)
        except Exception as exc:  # a bug in a handler must not kill the connection
            log.exception("%s: handler for %s failed", conn.label, describe_uid(msg.header.uid))
            return codec.error_response(
                msg.header, session_id, Errors_pb2.ERROR_INTERNAL, Errors_pb2.METHOD_FAILED,
                f"internal error in {describe_uid(msg.header.uid)}: {exc}",
            )


class TableDispatcher:
    """Dispatch through a ServiceTable; responses carry the connection's session id."""

    def __init__(self, table: ServiceTable) -> None:
        self.table = table

    def session_id_for(self, conn: Connection) -> int:
        return conn.state.get("session_id", 0)

    def dispatch(self, conn: Connection, msg: codec.Message) -> Optional[bytes]:
        handler = self.table.lookup(msg.header.uid)
        result = handler(conn, msg)
        return codec.response(msg.header, self.session_id_for(conn), b"" if result is None else result)

    def connection_opened(self, conn: Connection) -> None:
        pass

    def connection_closed(self, conn: Connection) -> None:
        pass
