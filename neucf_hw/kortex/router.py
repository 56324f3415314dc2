"""Client-side router: request/response matching, timeouts, notifications, session id.

Thread-safe: any number of threads may ``call`` concurrently. Responses are matched to requests
by message id (16 bits, wrapping at 65536, never reusing an id still pending). The session id is
copied from every response, as the official client does. Notifications are dispatched by service
id and handle identifier on a separate thread, so a callback may itself make calls.

Reading is leader/follower: a caller waiting for its response reads the socket itself while no
other thread does (the leader); responses it reads for other callers (followers) and
notifications are handed to them, and when it has its own it passes the lead to a follower. No
thread switch stands between the response and its caller. While no call has been made for a
grace (``IDLE_GRACE_S``, longer while calls come often: see there), an idle reader thread watches
the socket instead, so notifications and a lost connection are still seen; it never blocks while
holding the lead.

A call is one held section for Ctrl-C (see ``interrupts``): a KeyboardInterrupt in the main thread
surfaces between reads, once the lead, the pending table and the TCP stream are in order, so the
calls that follow (a Stop, say) are answered. The lead belongs to a call (or to ``pump``) and is
given back by whoever holds it, however its call ends.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Callable, Optional, TypeVar

from google.protobuf.message import Message as PbMessage

from . import codec, interrupts
from .errors import FrameError, KortexConnectionError, KortexTimeoutError
from .header import FrameType
from .ids import describe_uid
from .transport import Transport

log = logging.getLogger(__name__)

T = TypeVar("T", bound=PbMessage)
NotificationCallback = Callable[[bytes], None]
DEFAULT_TIMEOUT_S = 10.0
# The idle reader watches the socket once no call has run for a grace of IDLE_GRACE_S; while
# calls run it looks again after IDLE_RECHECK_S or the grace, whichever is longer. Watching
# sooner would wake it on every response of a busy loop. Each time it looked and calls had come
# since, or a caller's response woke its watch all the same (the calls come a little further
# apart than the grace), the grace doubles, up to IDLE_GRACE_MAX_S: calls back to back wake it
# about 50 times a second, not 500 (each wake-up may hold a caller's response up in the GIL).
# A watch that finds no caller about brings the grace back to IDLE_GRACE_S. So a
# notification that comes while the caller is between calls may wait up to the grace unread,
# unless someone calls ``pump()`` (the driver does before waiting for a motion's notification)
# or the next call reads it.
IDLE_GRACE_S = 0.002
IDLE_GRACE_MAX_S = 0.02
IDLE_RECHECK_S = 0.005
# How long the leading caller polls for its response without sleeping (see Transport.receive).
DEFAULT_SPIN_S = 0.0
_IDLE_POLL_S = 1.0


def _longer(grace: float) -> float:
    """The idle reader's next grace while calls keep coming: doubled, up to the cap, never shorter."""
    return max(grace, min(2.0 * grace, IDLE_GRACE_MAX_S))


class _Pending:
    __slots__ = ("uid", "message", "error", "message_id", "counted")

    def __init__(self, uid: int) -> None:
        self.uid = uid
        self.message: Optional[codec.Message] = None
        self.error: Optional[BaseException] = None
        self.message_id: Optional[int] = None  # set once it is in the pending table
        self.counted = False  # counted among the callers


class Router:
    def __init__(self, transport: Transport, name: str = "", spin_s: float = DEFAULT_SPIN_S) -> None:
        self.transport = transport
        self.name = name or f"{transport.kind}://{transport.peer[0]}:{transport.peer[1]}"
        self.session_id = 0
        self.spin_s = spin_s
        self._lock = threading.Lock()
        self._turn = threading.Condition(self._lock)  # followers wait here for a response or the lead
        self._lead_owner: object = None  # the call (or pump) whose thread reads the transport
        self._followers = 0
        self._callers = 0  # calls between send and return
        self._last_active = time.monotonic()
        self._next_id = 0
        self._pending: dict[int, _Pending] = {}
        self._subscriptions: dict[tuple[int, int], NotificationCallback] = {}
        self._notify_queue: "queue.Queue[Optional[tuple[NotificationCallback, bytes]]]" = queue.Queue()
        self._notify_thread = threading.Thread(target=self._notify_loop, name="kortex-notify", daemon=True)
        self._idle_thread = threading.Thread(target=self._idle_loop, name=f"kortex-{transport.kind}-rx", daemon=True)
        self.last_tx = time.monotonic()
        self.last_rx = time.monotonic()
        self.closed_reason: Optional[BaseException] = None
        self._loss_reported = False
        self.on_error: Callable[[BaseException], None] = lambda exc: log.warning("%s: %s", self.name, exc)
        self.on_connection_lost: Callable[[BaseException], None] = lambda exc: None
        self._notify_thread.start()
        self._idle_thread.start()
        interrupts.install()

    @property
    def _leader(self) -> bool:
        return self._lead_owner is not None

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
        held = interrupts.hold()
        try:
            with self._lock:
                if self.closed_reason is not None:
                    raise KortexConnectionError(f"{self.name}: not connected ({self.closed_reason})")
                message_id = self._allocate_id()
                self._pending[message_id] = pending
                pending.message_id = message_id
                self._callers += 1
                pending.counted = True
                session_id = self.session_id
                if self._lead_owner is None:
                    self._lead_owner = pending
            sent = self._send(codec.request(uid, session_id, message_id, b"" if request is None else request,
                                            device_id))
            if not self._await(pending, sent + timeout):
                raise KortexTimeoutError(f"no response to {describe_uid(uid)} within {timeout:.3g} s from {self.name}")
        finally:
            self._end_call(pending)
            interrupts.release(held)
        if pending.error is not None:
            raise pending.error
        msg = pending.message
        if msg.header.error_code:
            codec.raise_for_error(msg)
        if response_type is None:
            return msg.payload
        return msg.parse(response_type)

    def _end_call(self, pending: _Pending) -> None:
        """A call is over, however it ended: its lead, count and table entry are given back."""
        with self._lock:
            self._drop_lead(pending)
            if pending.counted:
                self._callers -= 1
                self._last_active = self.last_rx
            if pending.message_id is not None and self._pending.get(pending.message_id) is pending:
                del self._pending[pending.message_id]

    def _send(self, frame: bytes) -> float:
        """Send a call's request; returns when it went out (the call's end gives up its lead)."""
        self.last_tx = now = time.monotonic()
        try:
            self.transport.send(frame)
        except BaseException:
            if self.transport.closed:
                self._on_close(self.transport.lost)
            raise
        return now

    def send_only(self, uid: int, request: PbMessage | bytes | None = None, device_id: int = 0) -> None:
        """Send a request without waiting; its response (if any) is dropped quietly."""
        with self._lock:
            if self.closed_reason is not None:
                raise KortexConnectionError(f"{self.name}: not connected ({self.closed_reason})")
            message_id = self._allocate_id()
            session_id = self.session_id
        held = interrupts.hold()  # never half a frame on the stream
        try:
            self.transport.send(codec.request(uid, session_id, message_id, request or b"", device_id))
        finally:
            interrupts.release(held)
        self.last_tx = time.monotonic()

    def _allocate_id(self) -> int:
        for _ in range(65536):
            self._next_id = (self._next_id + 1) & 0xFFFF
            if self._next_id not in self._pending:
                return self._next_id
        raise KortexConnectionError(f"{self.name}: 65536 requests outstanding")

    # ------------------------------------------------------- leader / follower
    def _await(self, pending: _Pending, deadline: float) -> bool:
        """Wait for ``pending`` to be answered (or failed) by ``deadline``; False on timeout."""
        while True:
            if self._lead_owner is pending:
                self._lead(pending, deadline)
            if pending.message is not None or pending.error is not None:
                return True
            with self._lock:
                while self._lead_owner is not None and pending.message is None and pending.error is None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return False
                    self._followers += 1
                    try:
                        self._turn.wait(min(remaining, interrupts.SLICE_S))
                    finally:
                        self._followers -= 1
                    interrupts.check()
                if pending.message is not None or pending.error is not None:
                    return True
                if deadline <= time.monotonic():
                    return False
                self._lead_owner = pending  # the lead was free: take it

    def _lead(self, pending: _Pending, deadline: float) -> None:
        """Read and dispatch frames until ``pending`` is answered or ``deadline`` passes; then
        give up the lead. A Ctrl-C is raised between reads, never inside one."""
        transport, spin = self.transport, self.spin_s
        try:
            while pending.message is None and pending.error is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return
                for frame in transport.receive(remaining, spin):
                    self._on_frame(frame)
                interrupts.check()
        except KortexConnectionError:
            self._on_close(transport.lost)
        finally:
            self._release_lead(pending)

    def _release_lead(self, owner: object) -> None:
        with self._lock:
            self._drop_lead(owner)

    def _drop_lead(self, owner: object) -> None:
        """Give up the lead if ``owner`` holds it (the lock held)."""
        if self._lead_owner is owner:
            self._lead_owner = None
            if self._followers:
                self._turn.notify_all()

    def pump(self) -> None:
        """Read and dispatch what has already arrived (notifications, late responses), without
        waiting; nothing to do while another thread reads."""
        held, owner = interrupts.hold(), object()
        try:
            with self._lock:
                if self._lead_owner is not None:
                    return
                self._lead_owner = owner
            for frame in self.transport.receive(0.0):
                self._on_frame(frame)
        except KortexConnectionError:
            self._on_close(self.transport.lost)
        finally:
            self._release_lead(owner)
            interrupts.release(held)

    def _idle_loop(self) -> None:
        """Watch the socket while no caller does: notifications, late responses, a lost connection."""
        transport, grace = self.transport, IDLE_GRACE_S
        seen: Optional[float] = None  # when the last call ended, as the previous look found it
        while not transport.closed and self.closed_reason is None:
            with self._lock:
                busy = self._callers or self._leader
                active = self._last_active
            quiet_for = time.monotonic() - active
            if busy or quiet_for < grace:
                if busy or (seen is not None and active != seen):
                    # calls keep coming, and each reads what arrives: look less often while they
                    # do (a wake-up here can hold a caller's response up in the GIL)
                    grace = _longer(grace)
                seen = active
                transport.wait_closed(max(IDLE_RECHECK_S, grace) if busy else grace - quiet_for)
                continue
            seen = None
            sent_before = self.last_tx
            if not transport.wait_readable(_IDLE_POLL_S):
                grace = IDLE_GRACE_S  # quiet: the calls have stopped
            elif self._callers or self.last_tx != sent_before:
                # most likely the response to a call made meanwhile, which its caller reads (or
                # has read): watch later next time
                grace = _longer(grace)
            else:
                grace = IDLE_GRACE_S
                self.pump()
        if self.closed_reason is None:  # e.g. a failed send closed the transport
            self._on_close(transport.lost)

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
        deadline = time.monotonic() + timeout
        held = interrupts.hold()  # a Ctrl-C comes between waits, never inside Event.wait
        try:
            while not done.wait(max(0.0, min(interrupts.SLICE_S, deadline - time.monotonic()))):
                interrupts.check()
                if time.monotonic() >= deadline:
                    return False
            return True
        finally:
            interrupts.release(held)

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
        """Dispatch one frame read by the leader."""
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
                if pending is not None:
                    pending.message = msg
                    if self._followers:
                        self._turn.notify_all()
            if pending is None:
                log.debug("%s: response to message %d that nobody waits for (late or unknown)", self.name, h.message_id)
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
        """The transport ended: ``exc`` is why, None when the client closed it."""
        reason = exc or KortexConnectionError(f"{self.name} closed")
        self._fail_all(reason)
        with self._lock:
            report = exc is not None and not self._loss_reported
            self._loss_reported = self._loss_reported or report
        if report:
            self.on_connection_lost(reason)

    def _fail_all(self, reason: BaseException) -> None:
        with self._lock:
            if self.closed_reason is None:
                self.closed_reason = reason
            pending, self._pending = self._pending, {}
            for p in pending.values():
                p.error = KortexConnectionError(f"{describe_uid(p.uid)} aborted: {reason}")
            self._turn.notify_all()

    @property
    def connected(self) -> bool:
        return self.closed_reason is None

    def close(self) -> None:
        self.transport.close()
        self._fail_all(KortexConnectionError(f"{self.name} closed by the client"))
        self._notify_queue.put(None)
        if self._idle_thread is not threading.current_thread():
            self._idle_thread.join(timeout=2.0)
