"""The lockstep clock on its own TCP socket: one AdvanceRequest in, one AdvanceReply out.

The scene service's gRPC Advance costs about a millisecond per exchange in Python and thread
hand-offs (gRPC's poller thread, then a pool worker, on the server; the channel's machinery on
the client), a control period's largest cost in a lockstep batch. Here each connection has one
thread that reads a request, runs the advance (``SceneServicer.advance``: the same checks, physics,
notifications, feedback and camera frame as the gRPC call) and writes the answer: two socket hops
per exchange. The framing is ``neucf_hw.clock_wire``'s. The port is free-chosen on the scene
service's host and advertised in ``SceneState.clock_port``.
"""
from __future__ import annotations

import logging
import socket
import threading
from typing import Callable

from neucf_hw import clock_wire
from neucf_hw.kortex.framing import TcpFrameReader
from neucf_hw.pb import neucf_scene_pb2 as pb

from .service import AdvanceRefused

log = logging.getLogger(__name__)


def answer(advance: Callable[[pb.AdvanceRequest], pb.SceneState], frame: bytes) -> pb.AdvanceReply:
    """The reply to one request frame."""
    try:
        request = clock_wire.unpack(clock_wire.REQUEST, frame, pb.AdvanceRequest)
        state = advance(request)
    except (ValueError, AdvanceRefused) as exc:
        return pb.AdvanceReply(error=str(exc))
    except Exception as exc:  # a bug must not kill the connection: say what failed
        log.exception("lockstep advance failed")
        return pb.AdvanceReply(error=f"internal error in the advance: {exc}")
    reply = pb.AdvanceReply()
    reply.state.CopyFrom(state)
    return reply


class ClockSocket:
    """Serves ``advance`` on a TCP port of ``host`` (0: a free one) until ``stop``."""

    def __init__(self, advance: Callable[[pb.AdvanceRequest], pb.SceneState], host: str, port: int = 0) -> None:
        self._advance = advance
        self._listener = socket.create_server((host, port))
        self.port: int = self._listener.getsockname()[1]
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._threads = [threading.Thread(target=self._accept_loop, name="lockstep-clock-accept", daemon=True)]
        self._threads[0].start()
        log.info("lockstep clock on tcp://%s:%d", host, self.port)

    def _accept_loop(self) -> None:
        while not self._stopping.is_set():
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                if self._stopping.is_set():
                    conn.close()
                    return
                self._conns.add(conn)
                thread = threading.Thread(target=self._serve, args=(conn,), name="lockstep-clock", daemon=True)
                self._threads = [t for t in self._threads if t.is_alive()] + [thread]
            thread.start()

    def _serve(self, conn: socket.socket) -> None:
        reader = TcpFrameReader()
        try:
            while True:
                data = conn.recv(1 << 16)
                if not data:
                    return
                for frame in reader.feed(data):
                    conn.sendall(clock_wire.pack(clock_wire.REPLY, answer(self._advance, frame)))
                for problem in reader.take_problems():
                    log.warning("lockstep clock connection: %s", problem.detail)
        except OSError:
            return
        finally:
            with self._lock:
                self._conns.discard(conn)
            conn.close()

    def stop(self) -> None:
        self._stopping.set()
        try:
            self._listener.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._listener.close()
        with self._lock:
            conns, threads = list(self._conns), list(self._threads)
        for conn in conns:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for thread in threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
