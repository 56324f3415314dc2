"""Client-side router: request/response matching, timeouts, notifications, session id.

Thread-safe: any number of threads may ``call`` concurrently. Responses are matched to requests
by message id (16 bits, wrapping at 65536, never reusing an id still pending). The session id is
copied from every response, as the official client does. Notifications are dispatched by service
id and handle identifier on a separate thread, so a callback may itself make calls.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, TypeVar

from google.protobuf.message import Message as PbMessage

from . import codec
from .errors import FrameError, KortexConnectionError, KortexTimeoutError
from .header import FrameType
from .ids import describe_uid
from .transport import Transport

log = logging.getLogger(__name__)

T = TypeVar("T", bound=PbMessage)
NotificationCallback = Callable[[bytes], None]
DEFAULT_TIMEOUT_S = 10.0


@dataclass
class _Pending:
    uid: int
    event: threading.Event = field(default_factory=threading.Event)
    message: Optional[codec.Message] = None
    error: Optional[BaseException] = None


class Router:
    def __init__(self, transport: Transport, name: str = "") -> None:
        self.transport = transport
        self.name = name or f"{transport.kind}://{transport.peer[0]}:{transport.peer[1]}"
        self.session_id = 0
        self._lock = threading.Lock()
        self._next_id = 0
        self._pending: dict[int, _Pending] = {}
        self._subscriptions: dict[tuple[int, int], NotificationCallback] = {}
        self._notify_queue: "queue.Queue[Optional[tuple[NotificationCallback, bytes]]]" = queue.Queue()
        self._notify_thread = threading.Thread(target=self._notify_loop, name="kortex-notify", daemon=True)
        self.last_tx = time.monotonic()
        self.last_rx = time.monotonic()
        self.closed_reason: Optional[BaseException] = None
        self.on_error: Callable[[BaseException], None] = lambda exc: log.warning("%s: %s", self.name, exc)
        self.on_connection_lost: Callable[[BaseException], None] = lambda exc: None
        transport.on_frame = self._on_frame
        transport.on_close = self._on_close
        self._notify_thread.start()
        transport.start()

    # ------------------------------------------------------------------ calls
    def call(
        self,
        uid: int,
        request: PbMessage | bytes | None = None,
        response_type: type[T] | None = None,
        timeout: float = DEFAULT_TIMEOUT_S,
        device_id: int = 0,
    ) -> T | bytes:
        """Send a request and wait for its response. Errors raise KortexError subclasses."""
        pending = _Pending(uid)
        with self._lock:
            if self.closed_reason is not None:
                raise KortexConnectionError(f"{self.name}: not connected ({self.closed_reason})")
            message_id = self._allocate_id()
            self._pending[message_id] = pending
            session_id = self.session_id
        payload = request if request is not None else b""
        try:
            self.transport.send(codec.request(uid, session_id, message_id, payload, device_id))
        except BaseException:
            with self._lock:
                self._pending.pop(message_id, None)
            raise
        self.last_tx = time.monotonic()
        if not pending.event.wait(timeout):
            with self._lock:
                self._pending.pop(message_id, None)
            raise KortexTimeoutError(f"no response to {describe_uid(uid)} within {timeout:.3g} s from {self.name}")
        if pending.error is not None:
            raise pending.error
        msg = pending.message
        assert msg is not None
        codec.raise_for_error(msg)
        if response_type is None:
            return msg.payload
        return msg.parse(response_type)

    def send_only(self, uid: int, request: PbMessage | bytes | None = None, device_id: int = 0) -> None:
        """Send a request without waiting; its response (if any) is dropped quietly."""
        with self._lock:
            if self.closed_reason is not None:
                raise KortexConnectionError(f"{self.name}: not connected ({self.closed_reason})")
            message_id = self._allocate_id()
            session_id = self.session_id
        self.transport.send(codec.request(uid, session_id, message_id, request or b"", device_id))
        self.last_tx = time.monotonic()

    def _allocate_id(self) -> int:
        for _ in range(65536):
            self._next_id = (self._next_id + 1) & 0xFFFF
            if self._next_id not in self._pending:
                return self._next_id
        raise KortexConnectionError(f"{self.name}: 65536 requests outstanding")

    # ---------------------------------------------------------- notifications
    def subscribe(self, service_id: int, handle_id: int, callback: NotificationCallback) -> None:
        with self._lock:
            self._subscriptions[(service_id, handle_id & 0xFFFF)] = callback

    def unsubscribe(self, service_id: int, handle_id: int) -> None:
        with self._lock:
            self._subscriptions.pop((service_id, handle_id & 0xFFFF), None)

    def notifications_handled(self, timeout: float) -> bool:
        """Wait until the callbacks of every notification received so far have run."""
        done = threading.Event()
        self._notify_queue.put((lambda _payload: done.set(), b""))
        return done.wait(timeout)

    def _notify_loop(self) -> None:
        while True:
            item = self._notify_queue.get()
            if item is None:
                return
            callback, payload = item
            try:
                callback(payload)
            except Exception:  # a user callback must not kill dispatch
                log.exception("%s: notification callback failed", self.name)

    # ---------------------------------------------------------------- receive
    def _on_frame(self, data: bytes) -> None:
        self.last_rx = time.monotonic()
        try:
            msg = codec.decode(data)
        except FrameError as exc:
            self.on_error(exc)
            return
        h = msg.header
        if h.frame_type == FrameType.RESPONSE:
            with self._lock:
                self.session_id = h.session_id
                pending = self._pending.pop(h.message_id, None)
            if pending is None:
                log.debug("%s: response to message %d that nobody waits for (late or unknown)", self.name, h.message_id)
                return
            pending.message = msg
            pending.event.set()
        elif h.frame_type == FrameType.NOTIFICATION:
            with self._lock:
                callback = self._subscriptions.get((h.service_id, h.message_id))
            if callback is None:
                log.debug("%s: notification for unknown handle %d of service %d", self.name, h.message_id, h.service_id)
                return
            self._notify_queue.put((callback, msg.payload))
        else:
            self.on_error(FrameError(f"unexpected frame type {h.frame_type} from {self.name}"))

    def _on_close(self, exc: Optional[BaseException]) -> None:
        reason = exc or KortexConnectionError(f"{self.name} closed")
        self._fail_all(reason)
        if exc is not None:
            self.on_connection_lost(reason)

    def _fail_all(self, reason: BaseException) -> None:
        with self._lock:
            if self.closed_reason is None:
                self.closed_reason = reason
            pending, self._pending = self._pending, {}
        for p in pending.values():
            p.error = KortexConnectionError(f"{describe_uid(p.uid)} aborted: {reason}")
            p.event.set()

    @property
    def connected(self) -> bool:
        return self.closed_reason is None

    def close(self) -> None:
        self.transport.close()
        self._fail_all(KortexConnectionError(f"{self.name} closed by the client"))
        self._notify_queue.put(None)
