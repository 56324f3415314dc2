"""Client session: CreateSession, KeepAlive after 150 ms without traffic, CloseSession.

The arm ignores every request on a connection without a session, and stops the motion a
session started when the connection has been silent for ``connection_inactivity_timeout``.
The keep-alive thread sends ``Session.KeepAlive`` whenever no request has gone out for
``keepalive_interval`` seconds, like the official client.
"""
from __future__ import annotations

import logging
import threading
import time

from ..pb import Session_pb2
from .errors import KortexError, KortexServerError, KortexSessionError, KortexTimeoutError
from .ids import uid
from .router import Router

log = logging.getLogger(__name__)

CREATE_SESSION = uid("Session.CreateSession")
CLOSE_SESSION = uid("Session.CloseSession")
KEEP_ALIVE = uid("Session.KeepAlive")
KEEPALIVE_INTERVAL_S = 0.150


class SessionManager:
    def __init__(self, router: Router, keepalive_interval: float = KEEPALIVE_INTERVAL_S) -> None:
        self.router = router
        self.keepalive_interval = keepalive_interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.active = False
        self.keepalives_sent = 0

    def create(
        self,
        username: str,
        password: str,
        session_inactivity_timeout_ms: int = 60000,
        connection_inactivity_timeout_ms: int = 2000,
        timeout: float = 5.0,
    ) -> int:
        """Open the session; returns the session id the peer assigned."""
        info = Session_pb2.CreateSessionInfo(
            username=username,
            password=password,
            session_inactivity_timeout=session_inactivity_timeout_ms,
            connection_inactivity_timeout=connection_inactivity_timeout_ms,
        )
        try:
            self.router.call(CREATE_SESSION, info, timeout=timeout)
        except KortexServerError as exc:
            raise KortexSessionError(
                f"{self.router.name} refused the session for user {username[:64]!r}"
                f"{'...' if len(username) > 64 else ''}: {exc.message}",
                exc.error_code,
                exc.sub_code,
            ) from None
        except KortexTimeoutError:
            raise KortexSessionError(
                f"no answer to CreateSession from {self.router.name} within {timeout} s "
                "(is it a Kortex device? is the port right?)",
                sub_code="METHOD_TIMEOUT",
            ) from None
        self.active = True
        self._stop.clear()
        self._thread = threading.Thread(target=self._keepalive_loop, name="kortex-keepalive", daemon=True)
        self._thread.start()
        log.info("session %d open on %s", self.router.session_id, self.router.name)
        return self.router.session_id

    def _keepalive_loop(self) -> None:
        while not self._stop.is_set():
            due = self.router.last_tx + self.keepalive_interval
            wait = due - time.monotonic()
            if wait > 0:
                self._stop.wait(min(wait, self.keepalive_interval))
                continue
            if not self.router.connected:
                return
            try:
                self.router.call(KEEP_ALIVE, timeout=0.8 * self.keepalive_interval)
                self.keepalives_sent += 1
            except KortexTimeoutError:
                log.debug("keep-alive timed out on %s", self.router.name)
            except KortexError as exc:
                log.warning("keep-alive failed on %s: %s", self.router.name, exc)
                if not self.router.connected:
                    return
                self._stop.wait(self.keepalive_interval)

    def close(self, timeout: float = 1.0) -> None:
        """Stop keep-alives and close the session; a timeout or lost connection is ignored."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        if self.active and self.router.connected:
            try:
                self.router.call(CLOSE_SESSION, timeout=timeout)
            except KortexError as exc:
                log.debug("CloseSession on %s: %s", self.router.name, exc)
        self.active = False
