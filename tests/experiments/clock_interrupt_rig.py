"""Ctrl-C at random instants during lockstep clock exchanges (run as a script; prints one JSON line).

A ClockSocket whose advance answers with the seconds it was asked for (after a short sleep, so a
SIGINT often lands while a reply is on its way). After each KeyboardInterrupt the next exchange
must get its own reply, not the one an interrupted exchange left unread.

    python clock_interrupt_rig.py INTERRUPTS
"""
from __future__ import annotations

import json
import os
import random
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from kortex_emulator.scene.clock_socket import ClockSocket  # noqa: E402
from neucf_hw.experiments.lockstep import ClockLink  # noqa: E402
from neucf_hw.pb import neucf_scene_pb2 as pb  # noqa: E402


def slow_echo(request: pb.AdvanceRequest) -> pb.SceneState:
    time.sleep(0.0005)
    return pb.SceneState(time_s=request.seconds)


def main(interrupts: int) -> dict:
    signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGINT))
    rng = random.Random(11)
    out = {"exchanges": 0, "interrupted": 0, "wrong_reply": 0}
    server = ClockSocket(slow_echo, "127.0.0.1")
    link = ClockLink("127.0.0.1", server.port, timeout_s=5.0)
    try:
        for i in range(interrupts):
            try:
                signal.setitimer(signal.ITIMER_REAL, rng.uniform(0.0002, 0.003))
                while True:
                    link.exchange(pb.AdvanceRequest(seconds=0.25))
                    out["exchanges"] += 1
            except KeyboardInterrupt:
                out["interrupted"] += 1
            asked = 1000.0 + i
            if link.exchange(pb.AdvanceRequest(seconds=asked)).time_s != asked:
                out["wrong_reply"] += 1
    finally:
        link.close()
        server.stop()
    return out


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]))))
