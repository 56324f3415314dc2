"""Ctrl-C at random instants during calls (run as a script; prints one JSON line).

The main thread calls in a loop while a SIGINT lands at a random instant (SIGALRM's handler
sends it, so it arrives wherever the main thread happens to be); a second thread calls too, so
the main thread often reads answers meant for it, and the server publishes notifications. After
each KeyboardInterrupt the next call must be answered at once; the other thread must get every
answer, its own; every notification must arrive.

    python interrupt_rig.py tcp|udp INTERRUPTS
"""
from __future__ import annotations

import json
import os
import random
import signal
import sys
import threading
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[2])]

from neucf_hw.kortex.errors import KortexError  # noqa: E402
from neucf_hw.pb import Base_pb2, Common_pb2  # noqa: E402
from wire_server import ACTION_TOPIC, READ_ACTION, WireServer, wait_for  # noqa: E402

BASE = 2


def read_action(router, ident: int, timeout: float) -> int:
    got = router.call(READ_ACTION, Base_pb2.ActionHandle(identifier=ident), Base_pb2.Action, timeout=timeout)
    return int(got.handle.identifier)


def other_caller(router, stop: threading.Event, out: dict) -> None:
    """Calls from a second thread; each answer must be its own."""
    ident = 10_000
    while not stop.is_set():
        ident += 1
        try:
            out["wrong" if read_action(router, ident, 2.0) != ident else "ok"] += 1
        except KortexError:
            out["failed"] += 1


def interrupted_calls(router, rng: random.Random) -> None:
    try:
        signal.setitimer(signal.ITIMER_REAL, rng.uniform(0.0002, 0.004))
        ident = 0
        while True:
            ident += 1
            read_action(router, ident, 2.0)
    except KeyboardInterrupt:
        pass


def main(kind: str, interrupts: int) -> dict:
    signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGINT))
    rng = random.Random(7)
    out = {"ok": 0, "wrong": 0, "failed": 0, "unanswered_after": 0, "notes_sent": 0, "notes_seen": 0}
    notes: list[bytes] = []
    with WireServer() as ws, ws.login(kind, keepalive_interval=3600.0) as client:
        router = client.router
        handle = router.call(ACTION_TOPIC, Common_pb2.NotificationOptions(), Common_pb2.NotificationHandle)
        router.subscribe(BASE, handle.identifier, notes.append)
        stop = threading.Event()
        other = threading.Thread(target=other_caller, args=(router, stop, out))
        for i in range(interrupts):
            if i == interrupts // 2:  # the first half alone, the second with another caller
                other.start()
            interrupted_calls(router, rng)
            if i % 5 == 0:
                out["notes_sent"] += ws.publish_action()
            try:
                read_action(router, 1, 1.0)
            except KortexError:
                out["unanswered_after"] += 1
                out["broken_at"] = i
                break  # the connection cannot hear its answers any more
        stop.set()
        if other.is_alive():
            other.join(10.0)
        wait_for(lambda: len(notes) >= out["notes_sent"], timeout=2.0)
        out["notes_seen"] = len(notes)
    return out


if __name__ == "__main__":
    t0 = time.monotonic()
    result = main(sys.argv[1], int(sys.argv[2]))
    result["wall_s"] = round(time.monotonic() - t0, 2)
    print(json.dumps(result))
