#!/usr/bin/env python3
"""Emulator benchmarks (run as a script; prints numbers):

1. lockstep real-time factor at 1 kHz physics: emulated seconds per wall second while a twist is
   streamed through the real sockets at 40 Hz and time is advanced through the scene service
   (the experiment runner's loop without camera and controller), and with physics alone;
2. p50/p99 latency of Base.GetMeasuredCartesianPose over TCP (real-time emulator);
3. 1 kHz UDP BaseCyclic.RefreshFeedback sustained for 10 s: cycles missed, p50/p99 latency.

    python tests/bench/bench_emulator.py [--udp-seconds 10]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import grpc  # noqa: E402

from kortex_emulator.emulator import Emulator, loopback_config  # noqa: E402
from neucf_hw.kortex.ids import uid  # noqa: E402
from neucf_hw.kortex.router import Router  # noqa: E402
from neucf_hw.kortex.session import SessionManager  # noqa: E402
from neucf_hw.kortex.transport import TcpTransport, UdpTransport  # noqa: E402
from neucf_hw.pb import Base_pb2, BaseCyclic_pb2, Common_pb2  # noqa: E402
from neucf_hw.pb import neucf_scene_pb2 as spb, neucf_scene_pb2_grpc as sgrpc  # noqa: E402


def pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q / 100 * len(values)))]


def connect(emu, udp=False):
    transport = UdpTransport("127.0.0.1", emu.udp_port) if udp else TcpTransport("127.0.0.1", emu.port)
    router = Router(transport)
    session = SessionManager(router)
    session.create("admin", "admin", 60000, 5000)
    return router, session


def bench_lockstep(seconds: float = 10.0) -> None:
    with Emulator(loopback_config()) as emu:
        router, session = connect(emu)
        scene = sgrpc.SceneStub(grpc.insecure_channel(f"127.0.0.1:{emu.scene_port}"))
        twist = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
        period = 0.025
        n = int(seconds / period)
        t0 = time.perf_counter()
        for k in range(n):
            # a slow circle in the table plane, so the arm keeps moving for the whole run
            import math

            twist.twist.linear_x = 0.05 * math.cos(2 * math.pi * k * period / 4.0)
            twist.twist.linear_y = 0.05 * math.sin(2 * math.pi * k * period / 4.0)
            router.call(uid("Base.SendTwistCommand"), twist)
            router.call(uid("BaseCyclic.RefreshFeedback"), None, BaseCyclic_pb2.Feedback)
            scene.Advance(spb.AdvanceRequest(seconds=period))
        wall = time.perf_counter() - t0
        print(f"lockstep, twist streamed at 40 Hz through TCP + Advance over gRPC: {seconds:.0f} s emulated "
              f"in {wall:.2f} s wall -> real-time factor {seconds / wall:.1f}x")
        router.call(uid("Base.Stop"))
        t0 = time.perf_counter()
        emu.core.clock.advance(seconds)
        wall = time.perf_counter() - t0
        print(f"lockstep, arm at rest, physics only (in-process advance): real-time factor {seconds / wall:.1f}x")
        router.call(uid("Base.SendTwistCommand"), twist)
        t0 = time.perf_counter()
        emu.core.clock.advance(seconds)
        wall = time.perf_counter() - t0
        print(f"lockstep, one twist running, physics only (in-process advance): real-time factor {seconds / wall:.1f}x")
        twist.twist.linear_x, twist.twist.linear_y = -twist.twist.linear_x, -twist.twist.linear_y
        router.call(uid("Base.SendTwistCommand"), twist)
        t0 = time.perf_counter()
        for _ in range(int(seconds / 0.5)):
            scene.Advance(spb.AdvanceRequest(seconds=0.5))
        wall = time.perf_counter() - t0
        print(f"lockstep, one twist running, Advance(0.5 s) over gRPC: real-time factor {seconds / wall:.1f}x")
        session.close()
        router.close()


def bench_pose_latency(calls: int = 3000) -> None:
    with Emulator(loopback_config(lockstep=False, scene_port=None)) as emu:
        router, session = connect(emu)
        lat = []
        for _ in range(calls):
            t0 = time.perf_counter()
            router.call(uid("Base.GetMeasuredCartesianPose"), None, Base_pb2.Pose)
            lat.append((time.perf_counter() - t0) * 1e3)
        print(f"GetMeasuredCartesianPose over TCP (real-time emulator, {calls} calls): "
              f"p50 {statistics.median(lat):.3f} ms, p99 {pct(lat, 99):.3f} ms")
        session.close()
        router.close()


def bench_udp_1khz(seconds: float) -> None:
    with Emulator(loopback_config(lockstep=False, scene_port=None)) as emu:
        router, session = connect(emu, udp=True)
        period = 0.001
        n = int(seconds / period)
        lat, missed, late = [], 0, 0
        start = time.perf_counter()
        for k in range(n):
            due = start + k * period
            now = time.perf_counter()
            if now < due:
                while time.perf_counter() < due:  # spin the last fraction: sleep is too coarse at 1 kHz
                    if due - time.perf_counter() > 0.0003:
                        time.sleep(0.0002)
            elif now - due > period:
                missed += 1  # we are a whole cycle behind: this cycle's slot is lost
                continue
            t0 = time.perf_counter()
            try:
                router.call(uid("BaseCyclic.RefreshFeedback"), None, BaseCyclic_pb2.Feedback, timeout=0.05)
            except Exception:
                missed += 1
                continue
            dt = time.perf_counter() - t0
            lat.append(dt * 1e3)
            if dt > period:
                late += 1
        wall = time.perf_counter() - start
        print(f"UDP RefreshFeedback at 1 kHz for {seconds:.0f} s: {len(lat)} answered of {n} cycles "
              f"({missed} missed, {late} answered later than 1 ms), achieved {len(lat) / wall:.0f} Hz, "
              f"latency p50 {statistics.median(lat):.3f} ms, p99 {pct(lat, 99):.3f} ms")
        session.close()
        router.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--udp-seconds", type=float, default=10.0)
    ap.add_argument("--lockstep-seconds", type=float, default=10.0)
    args = ap.parse_args()
    bench_lockstep(args.lockstep_seconds)
    bench_pose_latency()
    bench_udp_1khz(args.udp_seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
