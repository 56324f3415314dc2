"""How the project's gRPC servers (the emulator's scene service, the camera service) are made and
bound: one place for both.

gRPC binds its listening sockets with SO_REUSEPORT by default on Linux: a second server on a port
already in use then starts without error and the kernel splits new connections between the two (a
second emulator would answer half of the first one's scene requests). Without it the second bind
fails, and ``bind`` says which address is taken.
"""
from __future__ import annotations

import errno
import logging
import os
from concurrent import futures

import grpc

SERVER_OPTIONS: tuple[tuple[str, int], ...] = (("grpc.so_reuseport", 0),)


def grpc_core_speaks_at(level: int) -> None:
    """gRPC's C core writes its own errors to stderr (a port in use gives an 'add_port.cc' line beside
    our one-line error); a command line keeps them for --log-level DEBUG, or GRPC_VERBOSITY set by
    the user. It reads the variable when it starts, at the first server or channel."""
    if level > logging.DEBUG:
        os.environ.setdefault("GRPC_VERBOSITY", "NONE")


def new_server(thread_prefix: str, workers: int = 8) -> grpc.Server:
    return grpc.server(futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix=thread_prefix),
                       options=list(SERVER_OPTIONS))


def bind(server: grpc.Server, host: str, port: int, what: str) -> int:
    """Listen on host:port (0: a free port); returns the port. OSError naming the address when it
    cannot be had (gRPC returns 0 or raises RuntimeError, depending on its version)."""
    try:
        bound = server.add_insecure_port(f"{host}:{port}")
    except RuntimeError:
        bound = 0
    if bound == 0:
        server.stop(None)
        raise OSError(errno.EADDRINUSE, f"cannot bind {what} to {host}:{port} (in use, or not an address of this "
                                        f"machine)")
    return bound
