"""Test helper: a KortexServer on loopback with only the Session service and a few test handlers.

No robot model is involved. Besides the real Session service (through ``EmulatorDispatcher``, so
the session gate is the emulator's), these handlers sit on real Base UIDs:

- ``Base.GetArmState``: a fixed ``ArmStateInformation`` (ARMSTATE_SERVOING_READY).
- ``Base.ReadAction``: echoes the request's handle and names the action after its identifier,
  so concurrent callers can check that they got their own answer.
- ``Base.OnNotificationActionTopic`` / ``Base.Unsubscribe``: subscriptions through the Notifier;
  ``publish_action()`` sends an ActionNotification to every subscriber.
- ``Base.Reboot``: raises RuntimeError (a handler bug; the server must answer ERROR_INTERNAL).

Every request that reaches the dispatcher is recorded in ``received`` (header fields), so tests
can see what the client put on the wire.
"""
from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

from kortex_emulator.dispatcher import EmulatorDispatcher
from kortex_emulator.notifications import Notifier
from kortex_emulator.services import session_service
from kortex_emulator.sessions import SessionRegistry
from kortex_emulator.users import UserStore
from neucf_hw.kortex import codec
from neucf_hw.kortex.framing import TcpFrameReader, encode_tcp
from neucf_hw.kortex.header import HeaderFields
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.router import Router
from neucf_hw.kortex.server import Connection, KortexServer, ServiceTable
from neucf_hw.kortex.session import SessionManager
from neucf_hw.kortex.transport import TcpTransport, UdpTransport
from neucf_hw.pb import Base_pb2, Common_pb2, Session_pb2

GET_ARM_STATE = uid("Base.GetArmState")
READ_ACTION = uid("Base.ReadAction")
ACTION_TOPIC = uid("Base.OnNotificationActionTopic")
UNSUBSCRIBE = uid("Base.Unsubscribe")
REBOOT = uid("Base.Reboot")
CREATE_SESSION = uid("Session.CreateSession")
KEEP_ALIVE = uid("Session.KeepAlive")
CLOSE_SESSION = uid("Session.CloseSession")
ARM_STATE = Base_pb2.ArmStateInformation(active_state=Common_pb2.ARMSTATE_SERVOING_READY)


@dataclass
class CoreStub:
    """What the Session service and the emulator dispatcher need from the core."""

    sessions: SessionRegistry
    notifier: Notifier
    users: UserStore

    def run_session_hooks(self, event: str, session) -> None:
        """No user topic here (the emulator's users service publishes it)."""


class RecordingDispatcher(EmulatorDispatcher):
    def __init__(self, table: ServiceTable, core: CoreStub) -> None:
        super().__init__(table, core)
        self.received: list[tuple[float, HeaderFields]] = []
        self._lock = threading.Lock()

    def dispatch(self, conn: Connection, msg: codec.Message) -> Optional[bytes]:
        with self._lock:
            self.received.append((time.monotonic(), msg.header))
        return super().dispatch(conn, msg)


class WireServer:
    """``with WireServer() as ws:`` serves on 127.0.0.1 free TCP and UDP ports."""

    def __init__(self, credentials: dict[str, str] | None = None, rng_seed: int = 1234) -> None:
        self.connection_timeouts: list[int] = []
        users = UserStore(credentials or {"admin": "admin", "operator": "secret"})
        self.sessions = SessionRegistry(users, on_connection_timeout=lambda s: self.connection_timeouts.append(s.id),
                                        rng_seed=rng_seed)
        self.notifier = Notifier()
        self.core = CoreStub(self.sessions, self.notifier, users)
        self.table = ServiceTable()
        session_service.register(self.table, self.core)
        self._register_test_handlers()
        self.dispatcher = RecordingDispatcher(self.table, self.core)
        self.server = KortexServer(self.dispatcher, "127.0.0.1", 0, 0)

    def _register_test_handlers(self) -> None:
        notifier = self.notifier

        def arm_state(conn, msg):
            return ARM_STATE

        def read_action(conn, msg):
            handle = msg.parse(Base_pb2.ActionHandle)
            out = Base_pb2.Action(name=f"action {handle.identifier}")
            out.handle.CopyFrom(handle)
            return out

        def subscribe(conn, msg):
            msg.parse(Common_pb2.NotificationOptions)
            return Common_pb2.NotificationHandle(identifier=notifier.subscribe(conn, ACTION_TOPIC))

        def unsubscribe(conn, msg):
            notifier.unsubscribe(conn, msg.parse(Common_pb2.NotificationHandle).identifier)
            return Common_pb2.Empty()

        def broken(conn, msg):
            raise RuntimeError("test handler bug")

        for key, handler in ((GET_ARM_STATE, arm_state), (READ_ACTION, read_action), (ACTION_TOPIC, subscribe),
                             (UNSUBSCRIBE, unsubscribe), (REBOOT, broken)):
            self.table.register(key, handler)

    # ---------------------------------------------------------------- control
    def start(self) -> "WireServer":
        self.server.start()
        return self

    def stop(self) -> None:
        self.server.stop()
        self.notifier.close()
        self.sessions.stop()

    def __enter__(self) -> "WireServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def tcp_port(self) -> int:
        return self.server.tcp_port

    @property
    def udp_port(self) -> int:
        port = self.server.udp_port
        assert port is not None
        return port

    @property
    def received(self) -> list[tuple[float, HeaderFields]]:
        with self.dispatcher._lock:
            return list(self.dispatcher.received)

    def publish_action(self, event: int = Base_pb2.ACTION_END) -> int:
        n = self.notifier.publish(ACTION_TOPIC, Base_pb2.ActionNotification(action_event=event))
        self.notifier.flush()
        return n

    def connect(self, kind: str = "tcp", keepalive_interval: float = 0.150) -> "Client":
        """Our client (transport + Router + SessionManager), not yet logged in."""
        transport = TcpTransport("127.0.0.1", self.tcp_port) if kind == "tcp" else UdpTransport("127.0.0.1", self.udp_port)
        router = Router(transport)
        return Client(router, SessionManager(router, keepalive_interval=keepalive_interval))

    def login(self, kind: str = "tcp", user: str = "admin", password: str = "admin",
              keepalive_interval: float = 0.150, **timeouts: int) -> "Client":
        client = self.connect(kind, keepalive_interval)
        client.session.create(user, password, **timeouts)
        return client


@dataclass
class Client:
    router: Router
    session: SessionManager

    def close(self) -> None:
        self.session.close()
        self.router.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------ raw sockets
@dataclass
class RawTcp:
    """A bare TCP socket speaking frames by hand, for malformed input."""

    port: int
    timeout: float = 3.0
    sock: socket.socket = field(init=False)
    reader: TcpFrameReader = field(default_factory=TcpFrameReader)
    _frames: list[bytes] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.sock = socket.create_connection(("127.0.0.1", self.port), timeout=self.timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def send_frame(self, frame: bytes) -> None:
        self.sock.sendall(encode_tcp(frame))

    def recv_message(self, timeout: Optional[float] = None) -> codec.Message:
        """The next frame from the server; socket.timeout if none comes."""
        self.sock.settimeout(self.timeout if timeout is None else timeout)
        while not self._frames:
            data = self.sock.recv(1 << 16)
            if not data:
                raise ConnectionError("server closed the connection")
            self._frames += self.reader.feed(data)
        return codec.decode(self._frames.pop(0))

    def recv_until_eof(self, timeout: Optional[float] = None) -> list[codec.Message]:
        """Every frame until the server closes; socket.timeout if it does not."""
        self.sock.settimeout(self.timeout if timeout is None else timeout)
        while True:
            data = self.sock.recv(1 << 16)
            if not data:
                break
            self._frames += self.reader.feed(data)
        out = [codec.decode(f) for f in self._frames]
        self._frames = []
        return out

    def call(self, uid_: int, session_id: int = 0, message_id: int = 1, payload: bytes = b"") -> codec.Message:
        self.send_frame(codec.request(uid_, session_id, message_id, payload))
        return self.recv_message()

    def login(self, message_id: int = 1) -> int:
        info = Session_pb2.CreateSessionInfo(username="admin", password="admin",
                                             session_inactivity_timeout=60000, connection_inactivity_timeout=60000)
        reply = self.call(CREATE_SESSION, 0, message_id, info.SerializeToString())
        assert reply.header.error_code == 0, reply
        return reply.header.session_id

    def expect_silence(self, seconds: float = 0.2) -> None:
        """Assert that nothing arrives for ``seconds``."""
        try:
            msg = self.recv_message(timeout=seconds)
        except socket.timeout:
            return
        raise AssertionError(f"unexpected frame from the server: {msg.header}")

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> "RawTcp":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_for(predicate, timeout: float = 2.0, step: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())
