"""Benchmark of the Kortex wire layer. Run: ``python tests/bench/bench_wire.py [--calls 5000]``.

Prints:
1. codec throughput: frames encoded + TCP-framed + read back + decoded per second;
2. round-trip latency (p50 / p99 / mean) of ``Base.GetArmState`` with our client
   (Transport + Router + SessionManager) over loopback TCP and UDP, against the test wire server
   (tests/kortex/wire_server.py: Session service + fixed GetArmState, no robot model);
3. if KORTEX_API_PATH (a folder holding the official ``kortex_api`` package) and KORTEX_API_PYTHON
   (a Python with protobuf 3.20.x) are set, the same round trips made by the official client in a
   subprocess against the same server, and the ratio ours / official (below 1: ours is faster).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests" / "kortex")]

from neucf_hw.kortex import codec  # noqa: E402
from neucf_hw.kortex.framing import TcpFrameReader, encode_tcp  # noqa: E402
from neucf_hw.kortex.header import HeaderFields  # noqa: E402
from neucf_hw.pb import Base_pb2  # noqa: E402
from wire_server import ARM_STATE, GET_ARM_STATE, KEEP_ALIVE, WireServer  # noqa: E402

# The official client's side, written to a temp dir at run time and run by KORTEX_API_PYTHON.
OFFICIAL_SCRIPT = r'''
import json, sys, time
from kortex_api.TCPTransport import TCPTransport
from kortex_api.UDPTransport import UDPTransport
from kortex_api.RouterClient import RouterClient
from kortex_api.SessionManager import SessionManager
from kortex_api.autogen.client_stubs.BaseClientRpc import BaseClient
from kortex_api.autogen.messages import Session_pb2

host, tcp_port, udp_port, calls, warmup = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
errors = []
out = {}
for kind, port in (("tcp", tcp_port), ("udp", udp_port)):
    transport = TCPTransport() if kind == "tcp" else UDPTransport()
    transport.connect(host, port)
    router = RouterClient(transport, lambda exc: errors.append(str(exc)))
    session = SessionManager(router)
    info = Session_pb2.CreateSessionInfo(username="admin", password="admin",
                                         session_inactivity_timeout=60000, connection_inactivity_timeout=2000)
    session.CreateSession(info)
    base = BaseClient(router)
    for _ in range(warmup):
        base.GetArmState()
    lat = []
    state = None
    for _ in range(calls):
        t0 = time.perf_counter()
        state = base.GetArmState()
        lat.append(time.perf_counter() - t0)
    session.CloseSession()
    transport.disconnect()
    out[kind] = {"latencies": lat, "active_state": int(state.active_state)}
out["errors"] = errors[:5]
import google.protobuf
from google.protobuf.internal import api_implementation
out["protobuf"] = f"protobuf {google.protobuf.__version__} ({api_implementation.Type()})"
print(json.dumps(out))
'''


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def summary(lat: list[float]) -> dict[str, float]:
    return {"p50": pct(lat, 50) * 1e6, "p99": pct(lat, 99) * 1e6, "mean": statistics.fmean(lat) * 1e6}


def bench_codec(n: int) -> dict[str, float]:
    """Encode -> TCP framing -> reader -> decode, for a small request and a response with payload."""
    req = HeaderFields(service_id=KEEP_ALIVE >> 16, function_id=KEEP_ALIVE & 0xFFFF, session_id=0x1234)
    payload = bytes(range(256))  # about a BaseCyclic feedback's size
    results = {}
    for label, body in (("request, empty payload", b""), (f"response, {len(payload)}-byte payload", payload)):
        reader = TcpFrameReader()
        t0 = time.perf_counter()
        for i in range(n):
            data = encode_tcp(codec.encode(HeaderFields(
                frame_type=req.frame_type, session_id=req.session_id, message_id=i & 0xFFFF,
                service_id=req.service_id, function_id=req.function_id), body))
            for frame in reader.feed(data):
                msg = codec.decode(frame)
        dt = time.perf_counter() - t0
        assert msg.header.message_id == (n - 1) & 0xFFFF and msg.payload == body
        results[label] = n / dt
    return results


def bench_ours(ws: WireServer, kind: str, calls: int, warmup: int) -> dict[str, float]:
    client = ws.login(kind)
    try:
        call = client.router.call
        for _ in range(warmup):
            call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation)
        lat = []
        for _ in range(calls):
            t0 = time.perf_counter()
            state = call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation)
            lat.append(time.perf_counter() - t0)
        assert state == ARM_STATE
    finally:
        client.close()
    return summary(lat)


def ours_client_process(host: str, tcp_port: int, udp_port: int, calls: int, warmup: int) -> None:
    """Our client alone in its own process (as the official client runs), printing JSON latencies."""
    from neucf_hw.kortex.router import Router
    from neucf_hw.kortex.session import SessionManager
    from neucf_hw.kortex.transport import TcpTransport, UdpTransport

    out = {}
    for kind in ("tcp", "udp"):
        transport = TcpTransport(host, tcp_port) if kind == "tcp" else UdpTransport(host, udp_port)
        router = Router(transport)
        session = SessionManager(router)
        session.create("admin", "admin")
        for _ in range(warmup):
            router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation)
        lat = []
        for _ in range(calls):
            t0 = time.perf_counter()
            router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation)
            lat.append(time.perf_counter() - t0)
        session.close()
        router.close()
        out[kind] = lat
    print(json.dumps(out))


def bench_ours_process(ws: WireServer, calls: int, warmup: int) -> dict[str, dict[str, float]]:
    proc = subprocess.run([sys.executable, __file__, "--client-process", str(ws.tcp_port), str(ws.udp_port),
                           str(calls), str(warmup)], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"our client process failed: {proc.stderr.strip()[-800:]}")
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    return {kind: summary(data[kind]) for kind in ("tcp", "udp")}


def bench_official(ws: WireServer, calls: int, warmup: int) -> dict | str:
    api_path, python = os.environ.get("KORTEX_API_PATH"), os.environ.get("KORTEX_API_PYTHON")
    if not api_path or not python:
        return "skipped: set KORTEX_API_PATH and KORTEX_API_PYTHON to compare with the official client"
    if not (Path(api_path) / "kortex_api").is_dir() or not Path(python).exists():
        return f"skipped: no kortex_api under {api_path} or no Python at {python}"
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "official_roundtrip.py"
        script.write_text(OFFICIAL_SCRIPT)
        env = dict(os.environ, PYTHONPATH=api_path)
        proc = subprocess.run([python, str(script), "127.0.0.1", str(ws.tcp_port), str(ws.udp_port), str(calls),
                               str(warmup)], capture_output=True, text=True, env=env, timeout=600)
    if proc.returncode != 0:
        return f"failed (exit {proc.returncode}): {proc.stderr.strip()[-800:]}"
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    out = {}
    for kind in ("tcp", "udp"):
        assert data[kind]["active_state"] == ARM_STATE.active_state
        out[kind] = summary(data[kind]["latencies"])
    out["errors"] = data["errors"]
    out["protobuf"] = data["protobuf"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=5000, help="timed round trips per client and transport")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--codec-frames", type=int, default=50000)
    ap.add_argument("--client-process", nargs=4, type=int, metavar=("TCP", "UDP", "CALLS", "WARMUP"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    import logging

    if args.client_process:
        logging.disable(logging.WARNING)
        ours_client_process("127.0.0.1", *args.client_process)
        return 0

    logging.disable(logging.WARNING)
    import google.protobuf
    from google.protobuf.internal import api_implementation

    print(f"Kortex wire benchmark  (python {sys.version.split()[0]}, {os.cpu_count()} CPUs, "
          f"protobuf {google.protobuf.__version__} ({api_implementation.Type()}))")
    print("\n1. codec: encode + TCP framing + reader + decode")
    for label, rate in bench_codec(args.codec_frames).items():
        print(f"   {label:<32s} {rate:>10,.0f} frames/s  ({1e6 / rate:.1f} us/frame)")

    print(f"\n2. round trip of Base.GetArmState, {args.calls} calls after {args.warmup} warm-up (microseconds)")
    rows = {}
    with WireServer() as ws:
        for kind in ("tcp", "udp"):  # client and server share one process (and its GIL)
            rows[f"ours {kind} (in-process)"] = bench_ours(ws, kind, args.calls, args.warmup)
        for kind, row in bench_ours_process(ws, args.calls, args.warmup).items():
            rows[f"ours {kind}"] = row  # own process, like the official client below
        official = bench_official(ws, args.calls, args.warmup)
    if isinstance(official, dict):
        for kind in ("tcp", "udp"):
            rows[f"official {kind}"] = official[kind]
    print(f"   {'client':<26s} {'p50':>8s} {'p99':>8s} {'mean':>8s}")
    for name, s in rows.items():
        print(f"   {name:<26s} {s['p50']:8.1f} {s['p99']:8.1f} {s['mean']:8.1f}")
    if isinstance(official, dict):
        print("\n3. ratio ours / official, each client in its own process (below 1: ours is faster)")
        for kind in ("tcp", "udp"):
            o, r = rows[f"ours {kind}"], rows[f"official {kind}"]
            print(f"   {kind}: p50 {o['p50'] / r['p50']:.2f}   p99 {o['p99'] / r['p99']:.2f}   "
                  f"mean {o['mean'] / r['mean']:.2f}")
        print(f"   (official client ran with {official['protobuf']})")
        if official["errors"]:
            print(f"   official client reported errors: {official['errors']}")
    else:
        print(f"\n3. official client: {official}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
