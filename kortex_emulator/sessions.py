"""Sessions as the arm keeps them: credentials, ids, inactivity timeouts, the motion watchdog.

Rules (documented in the README, "Emulator behaviour"):
- ``CreateSession`` checks the user name and password (default admin/admin). A wrong password
  answers INVALID_PASSWORD, an unknown user USER_NOT_FOUND.
- Each session gets a nonzero 16-bit id, written into every response on its connection.
- A request on a connection without a session answers INVALID_SESSION (the arm is documented
  to stay silent; an explicit error is kinder and the official client never hits it).
- ``session_inactivity_timeout``: a session that received nothing for that long is closed.
- ``connection_inactivity_timeout``: when a connection is silent that long, the motion its
  session started is stopped (the arm's watchdog); the session stays open.
- Liveness is judged on wall-clock time in both clock modes: it is about the client process
  being alive, not about emulated physics.
"""
from __future__ import annotations

import logging
import math
import random
import threading
import time
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Callable, Optional

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.server import Connection
from neucf_hw.pb import Errors_pb2, Session_pb2

MAX_SESSIONS = 1024  # open at once (ids are 16 bits; each session is watched on every wake)
MAX_SHOWN_NAME = 64  # characters of a user name an error message repeats

log = logging.getLogger(__name__)

WATCH_MAX_S = 1.0  # the watchdog looks at least this often, whatever the deadlines say


@dataclass
class Session:
    id: int
    username: str
    conn: Connection
    session_timeout_s: float
    connection_timeout_s: float
    created: float = field(default_factory=time.monotonic)
    last_request: float = field(default_factory=time.monotonic)
    watchdog_fired: bool = False

    @property
    def silent_since(self) -> float:
        """When its connection last received anything (a frame or a request)."""
        return max(self.conn.last_rx, self.last_request)

    @property
    def connection_deadline(self) -> float:
        """When its connection's silence stops its motion (the arm's watchdog)."""
        return self.silent_since + self.connection_timeout_s

    @property
    def session_deadline(self) -> float:
        """When it is closed for receiving no request."""
        return self.last_request + self.session_timeout_s

    @property
    def label(self) -> str:
        return f"session {self.id} ({self.username}@{self.conn.label})"


class SessionRegistry:
    def __init__(self, credentials: Mapping[str, str] | None = None,
                 on_connection_timeout: Callable[[Session], None] = lambda s: None,
                 on_session_closed: Callable[[Session, str], None] = lambda s, why: None,
                 rng_seed: Optional[int] = None) -> None:
        # a live mapping (kortex_emulator.users.UserStore): users created over the API can log in
        self.credentials = credentials if credentials is not None else {"admin": "admin"}
        self.on_connection_timeout = on_connection_timeout
        self.on_session_closed = on_session_closed
        self._sessions: dict[int, Session] = {}
        self._lock = threading.Lock()
        self._rng = random.Random(rng_seed)
        self._stop = threading.Event()
        self._wake = threading.Event()  # a deadline came sooner (a new session, a fired one alive again)
        self._thread: Optional[threading.Thread] = None

    # ------------------------------------------------------------ lifecycle
    def start_watchdog(self, period_s: float = 0.01) -> None:
        self._thread = threading.Thread(target=self._watch, args=(period_s,), name="kortex-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread:
            self._thread.join(timeout=1.0)

    def sessions(self) -> list[Session]:
        with self._lock:
            return list(self._sessions.values())

    def get(self, session_id: int) -> Optional[Session]:
        with self._lock:
            return self._sessions.get(session_id)

    # -------------------------------------------------------------- service
    def create(self, conn: Connection, info: Session_pb2.CreateSessionInfo) -> Session:
        shown = repr(info.username[:MAX_SHOWN_NAME]) + ("..." if len(info.username) > MAX_SHOWN_NAME else "")
        if info.username not in self.credentials:  # the name is not echoed whole: a reply must fit a datagram
            raise KortexError(f"user {shown} does not exist", Errors_pb2.ERROR_PROTOCOL_SERVER,
                              Errors_pb2.USER_NOT_FOUND)
        if self.credentials[info.username] != info.password:
            raise KortexError(f"wrong password for user {shown}", Errors_pb2.ERROR_PROTOCOL_SERVER,
                              Errors_pb2.INVALID_PASSWORD)
        if len(self._sessions) >= MAX_SESSIONS:  # a free id was looked for forever once all were taken
            raise KortexError(f"too many sessions open (at most {MAX_SESSIONS}); close one first",
                              Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.VALUE_IS_ABOVE_MAXIMUM)
        old = self.session_of(conn)
        if old is not None:  # a second CreateSession on one connection replaces the first
            self.close(old, "replaced by a new CreateSession")
        with self._lock:
            sid = 0
            while sid == 0 or sid in self._sessions:
                sid = self._rng.randint(1, 0xFFFF)
            session = Session(
                id=sid, username=info.username, conn=conn,
                session_timeout_s=(info.session_inactivity_timeout or 60000) / 1000.0,
                connection_timeout_s=(info.connection_inactivity_timeout or 2000) / 1000.0,
            )
            self._sessions[sid] = session
        self._wake.set()
        conn.state["session_id"] = sid
        conn.state["session"] = session
        log.info("%s opened (session timeout %.1f s, connection timeout %.1f s)", session.label,
                 session.session_timeout_s, session.connection_timeout_s)
        return session

    def session_of(self, conn: Connection) -> Optional[Session]:
        session = conn.state.get("session")
        if session is not None and self.get(session.id) is session:
            return session
        return None

    def require(self, conn: Connection) -> Session:
        """The connection's live session, or INVALID_SESSION."""
        session = self.session_of(conn)
        if session is None:
            expired = conn.state.get("session_closed_reason")
            detail = f" (the previous one was closed: {expired})" if expired else ""
            raise KortexError(
                "no session on this connection: call Session.CreateSession first" + detail,
                Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.INVALID_SESSION,
            )
        session.last_request = time.monotonic()
        if session.watchdog_fired:  # its connection deadline is back: the watchdog must see it
            session.watchdog_fired = False
            self._wake.set()
        return session

    def close(self, session: Session, reason: str) -> None:
        with self._lock:
            if self._sessions.get(session.id) is not session:
                return
            del self._sessions[session.id]
        session.conn.state.pop("session", None)
        session.conn.state["session_closed_reason"] = reason
        log.info("%s closed: %s", session.label, reason)
        self.on_session_closed(session, reason)

    def connection_closed(self, conn: Connection) -> None:
        session = self.session_of(conn)
        if session is not None:
            self.close(session, "connection closed")

    # ------------------------------------------------------------- watchdog
    def check(self, now: Optional[float] = None) -> None:
        """Apply both inactivity timeouts (called by the watchdog thread; tests may call it)."""
        now = time.monotonic() if now is None else now
        for session in self.sessions():
            if not session.watchdog_fired and now > session.connection_deadline:
                session.watchdog_fired = True
                log.warning("%s: connection silent for %.2f s: stopping its motion", session.label,
                            now - session.silent_since)
                self.on_connection_timeout(session)
            if now > session.session_deadline:
                self.close(session, f"inactive for more than {session.session_timeout_s:.1f} s")

    def next_deadline(self) -> float:
        """The earliest monotonic time at which a timeout can fire, on what the sessions have
        received so far (inf without sessions): activity only moves it later."""
        soonest = math.inf
        for session in self.sessions():
            if not session.watchdog_fired:
                soonest = min(soonest, session.connection_deadline)
            soonest = min(soonest, session.session_deadline)
        return soonest

    def _watch(self, period_s: float) -> None:
        """Sleep until the next deadline (at least ``period_s``, at most ``WATCH_MAX_S``), then
        check: a polling watchdog would wake a busy client's emulator a hundred times a second
        for nothing. A deadline that comes sooner (a new session, a fired one alive again)
        wakes it at once."""
        while not self._stop.is_set():
            wait = min(max(self.next_deadline() - time.monotonic() + 1e-3, period_s), WATCH_MAX_S)
            self._wake.wait(wait)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                self.check()
            except Exception:
                log.exception("session watchdog failed")
