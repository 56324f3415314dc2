"""Notification topics: subscriptions per connection, publishing to every subscriber.

Frames are queued and sent from one outbound thread, so publishing from the physics loop
(under the robot lock) never blocks on a slow client.
"""
from __future__ import annotations

import itertools
import logging
import queue
import threading
from dataclasses import dataclass
from typing import Optional

from google.protobuf.message import Message as PbMessage

from neucf_hw.kortex import codec
from neucf_hw.kortex.errors import KortexError
from neucf_hw.pb import Errors_pb2
from neucf_hw.kortex.server import Connection

MAX_PER_CONNECTION = 1024  # subscriptions one connection may hold (a client subscribes to a few topics)
MAX_SUBSCRIPTIONS = 0xFFFF - 1  # handles are 16 bits, 0 excluded

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Subscription:
    handle: int
    topic_uid: int  # the subscribe RPC's function UID, e.g. Base.OnNotificationActionTopic
    conn: Connection


class Notifier:
    def __init__(self) -> None:
        self._subs: dict[int, Subscription] = {}
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._out: "queue.Queue[Optional[tuple[Connection, bytes]]]" = queue.Queue()
        self.published = 0  # notifications queued so far (every topic and subscriber)
        self._thread = threading.Thread(target=self._send_loop, name="kortex-notify-out", daemon=True)
        self._thread.start()

    def subscribe(self, conn: Connection, topic_uid: int) -> int:
        """A new subscription's handle (16 bits, never 0). Refused past MAX_PER_CONNECTION for one
        connection, or when every handle is taken: looking for a free one then never ended, holding
        the lock every publish needs (Stop's among them)."""
        with self._lock:
            if sum(1 for s in self._subs.values() if s.conn is conn) >= MAX_PER_CONNECTION or \
                    len(self._subs) >= MAX_SUBSCRIPTIONS:
                raise KortexError(f"too many notification subscriptions (at most {MAX_PER_CONNECTION} per "
                                  f"connection, {MAX_SUBSCRIPTIONS} in all); unsubscribe first",
                                  Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.VALUE_IS_ABOVE_MAXIMUM)
            handle = 0
            while handle == 0 or handle in self._subs:
                handle = next(self._ids) & 0xFFFF
            self._subs[handle] = Subscription(handle, topic_uid, conn)
        return handle

    def unsubscribe(self, conn: Connection, handle: int) -> bool:
        with self._lock:
            sub = self._subs.get(handle)
            if sub is None or sub.conn is not conn:
                return False
            del self._subs[handle]
            return True

    def drop_connection(self, conn: Connection) -> None:
        with self._lock:
            for handle in [h for h, s in self._subs.items() if s.conn is conn]:
                del self._subs[handle]

    def subscribers(self, topic_uid: int) -> list[Subscription]:
        with self._lock:
            return [s for s in self._subs.values() if s.topic_uid == topic_uid]

    def publish(self, topic_uid: int, payload: PbMessage) -> int:
        """Queue ``payload`` for every subscriber of the topic; returns how many."""
        data = payload.SerializeToString()
        subs = self.subscribers(topic_uid)
        for sub in subs:
            frame = codec.notification(topic_uid >> 16, topic_uid & 0xFFFF,
                                       sub.conn.state.get("session_id", 0), sub.handle, data)
            self._out.put((sub.conn, frame))
        with self._lock:
            self.published += len(subs)
        return len(subs)

    def flush(self, timeout: float = 1.0) -> None:
        """Wait until queued notifications have been handed to the sockets (tests, and a lockstep
        Advance before it answers)."""
        done = threading.Event()
        self._out.put((None, done))  # type: ignore[arg-type]
        done.wait(timeout)

    def close(self) -> None:
        self._out.put(None)

    def _send_loop(self) -> None:
        from neucf_hw.kortex.framing import encode_tcp

        while True:
            item = self._out.get()
            if item is None:
                return
            conn, frame = item
            if conn is None:  # flush marker
                frame.set()  # type: ignore[union-attr]
                continue
            conn.send(encode_tcp(frame) if conn.kind == "tcp" else frame)
