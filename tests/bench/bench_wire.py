"""Benchmark of the Kortex wire layer. Run: ``python tests/bench/bench_wire.py [--calls 5000] [--rounds 3]``.

Prints:
1. codec throughput: frames encoded + TCP-framed + read back + decoded per second;
2. round-trip latency (p50 / p99 / mean) of ``Base.GetArmState`` over loopback TCP and UDP against
   the test wire server (tests/kortex/wire_server.py: Session service + fixed GetArmState, no robot
   model), which runs in this process; every client runs in its own process:
   - the floors: a bare Python TCP echo (this machine's cost of a round trip between two Python
     processes) and a minimal client (encode, send, one ``recv``, decode: the least any client
     can take against this server);
   - our client (Transport + Router + SessionManager) as it is by default, and with a 250 us
     spin-wait (``Router(spin_s=...)``, ``spin_us`` in an arm URL);
   - if KORTEX_API_PATH (a folder holding the official ``kortex_api`` package) and
     KORTEX_API_PYTHON (a Python with protobuf 3.20.x) are set, the official client;
   the clients take turns over ``--rounds`` rounds, so drifting machine load hits all alike;
3. the ratios ours / official (below 1: ours is faster), and minimal / official (about the best
   ratio any client could reach against this server without spinning);
   sections 2 and 3 run twice where the kernel lets this process (root) hold a PM QoS request for
   0 us of CPU wake-up latency (``/dev/cpu_dma_latency``, what cyclictest and tuned's
   latency-performance profile hold on real-time hosts): once as the host is, once with the
   request held. On an idle VM a process woken from sleep costs tens of microseconds (the bare
   echo's floor is then 0.4 of the official client's time); with the request held idle CPUs poll
   instead, and the ratios show the clients' own costs (``--host`` picks one);
4. where our client's time goes: the top lines of a cProfile of its calling thread, which now
   does all the client's work (the reading too).
"""
from __future__ import annotations

import argparse
import contextlib
import cProfile
import json
import os
import pstats
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO), str(REPO / "tests" / "kortex")]

from neucf_hw.kortex import codec  # noqa: E402
from neucf_hw.kortex.framing import TcpFrameReader, encode_tcp  # noqa: E402
from neucf_hw.kortex.header import HeaderFields  # noqa: E402
from neucf_hw.pb import Base_pb2, Session_pb2  # noqa: E402
from wire_server import ARM_STATE, CREATE_SESSION, GET_ARM_STATE, KEEP_ALIVE, WireServer  # noqa: E402

SPIN_S = 250e-6
KINDS = ("tcp", "udp")
PM_QOS = "/dev/cpu_dma_latency"  # the kernel's CPU wake-up latency request (microseconds, int32)
HOSTS = {"as-is": "the host as it is", "low-latency": f"a 0 us wake-up latency request held on {PM_QOS}"}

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
    out[kind] = lat
    out["active_state"] = int(state.active_state)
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
    results["one RPC (request + reply, both ends)"] = n / codec_round_trip(n)
    return results


def codec_round_trip(n: int) -> float:
    """The codec work of one RPC as client and server do it: request, its decode, the response
    (an ArmStateInformation), its decode and parse, all through TCP framing."""
    client, server = TcpFrameReader(), TcpFrameReader()
    t0 = time.perf_counter()
    for i in range(n):
        for frame in server.feed(encode_tcp(codec.request(GET_ARM_STATE, 0x1234, i & 0xFFFF))):
            reply = codec.response(codec.decode(frame).header, 0x1234, ARM_STATE)
            for back in client.feed(encode_tcp(reply)):
                state = codec.decode(back).parse(Base_pb2.ArmStateInformation)
    assert state == ARM_STATE
    return time.perf_counter() - t0


def bench_in_process(ws: WireServer, kind: str, calls: int, warmup: int) -> list[float]:
    """Our client in the server's process (one GIL for both)."""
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
    return lat


# ------------------------------------------------------------- client processes
def timed(fn, calls: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        fn()
    lat = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        lat.append(time.perf_counter() - t0)
    return lat


def ours_process(tcp_port: int, udp_port: int, calls: int, warmup: int, spin_s: float, profile: int) -> dict:
    """Our client alone in its own process; with ``profile``, also a cProfile of that many calls."""
    from neucf_hw.kortex.router import Router
    from neucf_hw.kortex.session import SessionManager
    from neucf_hw.kortex.transport import TcpTransport, UdpTransport

    out: dict = {}
    for kind in KINDS:
        transport = TcpTransport("127.0.0.1", tcp_port) if kind == "tcp" else UdpTransport("127.0.0.1", udp_port)
        router = Router(transport, spin_s=spin_s)
        session = SessionManager(router)
        session.create("admin", "admin")

        def call() -> None:
            assert router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE

        out[kind] = timed(call, calls, warmup)
        if profile and kind == "tcp":
            prof = cProfile.Profile()
            prof.runcall(lambda: [call() for _ in range(profile)])
            out["profile"] = profile_rows(prof, profile)
        session.close()
        router.close()
    return out


def profile_rows(prof: cProfile.Profile, calls: int, top: int = 14) -> list[str]:
    """The functions with the most own time, in microseconds per round trip."""
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (primitive calls, calls, own, cumulative, callers)
    rows = sorted(stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    total = sum(v[2] for v in stats.values())
    out = [f"{'us/call':>8s} {'cum us':>8s} {'n/call':>6s}  function   (total {total / calls * 1e6:.1f} us/call)"]
    for (file, line, name), (_, n, own, cum, _) in rows:
        where = name if file == "~" else f"{Path(file).parent.name}/{Path(file).name}:{line}({name})"
        out.append(f"{own / calls * 1e6:8.1f} {cum / calls * 1e6:8.1f} {n / calls:6.1f}  {where}")
    return out


def minimal_process(tcp_port: int, udp_port: int, calls: int, warmup: int) -> dict:
    """The least a client must do: encode a request, send it, one recv, decode the frame and the
    payload. No threads, no id matching, no timeouts."""
    info = Session_pb2.CreateSessionInfo(username="admin", password="admin", session_inactivity_timeout=60000,
                                         connection_inactivity_timeout=60000)
    out = {}
    for kind in KINDS:
        if kind == "tcp":
            sock = socket.create_connection(("127.0.0.1", tcp_port))
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            wrap, skip = encode_tcp, 12
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.connect(("127.0.0.1", udp_port))
            wrap, skip = (lambda frame: frame), 0
        sock.sendall(wrap(codec.request(CREATE_SESSION, 0, 1, info)))
        session_id = codec.decode(sock.recv(1 << 16)[skip:]).header.session_id
        ids = iter(range(2, 1 << 30))

        def call() -> None:
            sock.sendall(wrap(codec.request(GET_ARM_STATE, session_id, next(ids) & 0xFFFF)))
            reply = codec.decode(sock.recv(1 << 16)[skip:])  # one response per recv on loopback
            assert reply.parse(Base_pb2.ArmStateInformation) == ARM_STATE

        out[kind] = timed(call, calls, warmup)
        sock.close()
    return out


def echo_process(port: int, calls: int, warmup: int) -> dict:
    """A bare Python TCP echo: 40 bytes (a Kortex request's size) there and back."""
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    data = b"x" * 40

    def call() -> None:
        sock.sendall(data)
        assert len(sock.recv(1 << 16)) == len(data)

    lat = timed(call, calls, warmup)
    sock.close()
    return {"tcp": lat}


# --------------------------------------------------------------- orchestration
@contextlib.contextmanager
def host_latency(host: str):
    """For ``low-latency``, hold a PM QoS request for 0 us of wake-up latency while the block runs
    (the kernel keeps idle CPUs polling until the file is closed)."""
    if host != "low-latency":
        yield
        return
    fd = os.open(PM_QOS, os.O_WRONLY)
    try:
        os.write(fd, struct.pack("i", 0))
        yield
    finally:
        os.close(fd)


def hosts_to_run(choice: str) -> list[str]:
    can_hold = os.access(PM_QOS, os.W_OK)
    if choice == "both":
        return list(HOSTS) if can_hold else ["as-is"]
    if choice == "low-latency" and not can_hold:
        raise SystemExit(f"bench_wire: cannot write {PM_QOS} (needs root): no low-latency host here")
    return [choice]


def run_json(cmd: list[str], env: dict | None = None) -> dict:
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[1:3]} failed (exit {proc.returncode}): {proc.stderr.strip()[-800:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def client_cmd(mode: str, *args: object) -> list[str]:
    return [sys.executable, __file__, "--client", mode, *map(str, args)]


class EchoServer:
    """One-connection-at-a-time echo on a free loopback port, in a thread of this process."""

    def __init__(self) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with conn:
                while data := conn.recv(1 << 16):
                    conn.sendall(data)


def official_setup(tmp: Path) -> tuple[Path, dict] | str:
    api_path, python = os.environ.get("KORTEX_API_PATH"), os.environ.get("KORTEX_API_PYTHON")
    if not api_path or not python:
        return "skipped: set KORTEX_API_PATH and KORTEX_API_PYTHON to compare with the official client"
    if not (Path(api_path) / "kortex_api").is_dir() or not Path(python).exists():
        return f"skipped: no kortex_api under {api_path} or no Python at {python}"
    script = tmp / "official_roundtrip.py"
    script.write_text(OFFICIAL_SCRIPT)
    return script, dict(os.environ, PYTHONPATH=api_path)


def run_rounds(ws: WireServer, echo: EchoServer, args: argparse.Namespace, tmp: Path,
               profile: bool) -> tuple[dict, dict]:
    """Each client in its own process, taking turns; returns latencies per row and extras."""
    official = official_setup(tmp)
    n, warm = max(1, args.calls // args.rounds), args.warmup
    ports = (ws.tcp_port, ws.udp_port)
    runs: dict[str, tuple[list[str], dict | None]] = {
        "bare Python echo": (client_cmd("echo", *ports, n, warm, echo.port), None),
        "minimal client": (client_cmd("minimal", *ports, n, warm), None),
        "ours": (client_cmd("ours", *ports, n, warm, 0.0, 0), None),
        "ours, spin 250 us": (client_cmd("ours", *ports, n, warm, SPIN_S, 0), None),
    }
    if not isinstance(official, str):
        script, env = official
        runs["official"] = ([env["KORTEX_API_PYTHON"], str(script), "127.0.0.1", *map(str, ports), str(n), str(warm)],
                            env)
    rows: dict[str, list[float]] = {}
    extras: dict = {"official": official if isinstance(official, str) else ""}
    for _ in range(args.rounds):
        for name, (cmd, env) in runs.items():
            data = run_json(cmd, env)
            assert data.get("active_state", ARM_STATE.active_state) == ARM_STATE.active_state, data["active_state"]
            for kind in KINDS:
                if kind in data:
                    rows.setdefault(f"{name} {kind}", []).extend(data[kind])
            extras["errors"] = data.get("errors") or extras.get("errors")
            extras["protobuf"] = data.get("protobuf") or extras.get("protobuf")
    if profile:
        extras["profile"] = run_json(client_cmd("ours", *ports, 10, warm, 0.0, args.profile_calls), None)["profile"]
    return rows, extras


def client_main(mode: str, rest: list[str]) -> int:
    import logging

    logging.disable(logging.WARNING)
    tcp_port, udp_port, calls, warmup = map(int, rest[:4])
    if mode == "ours":
        out = ours_process(tcp_port, udp_port, calls, warmup, float(rest[4]), int(rest[5]))
    elif mode == "minimal":
        out = minimal_process(tcp_port, udp_port, calls, warmup)
    else:
        out = echo_process(int(rest[4]), calls, warmup)
    print(json.dumps(out))
    return 0


def print_ratios(stats: dict[str, dict[str, float]], extras: dict, host: str) -> None:
    print(f"\n3. ratios, each client in its own process (below 1: faster than the official client), {HOSTS[host]}")
    for name in ("ours", "ours, spin 250 us", "minimal client"):
        for kind in KINDS:
            o, r = stats.get(f"{name} {kind}"), stats.get(f"official {kind}")
            if o and r:
                print(f"   {name + ' / official ' + kind:<34s} p50 {o['p50'] / r['p50']:.2f}   "
                      f"p99 {o['p99'] / r['p99']:.2f}   mean {o['mean'] / r['mean']:.2f}")
    print(f"   (official client ran with {extras['protobuf']})")
    if extras.get("errors"):
        print(f"   official client reported errors: {extras['errors']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=5000, help="timed round trips per client and transport")
    ap.add_argument("--rounds", type=int, default=3, help="turns the clients take (calls are split over them)")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--codec-frames", type=int, default=50000)
    ap.add_argument("--profile-calls", type=int, default=2000)
    ap.add_argument("--host", choices=("both", *HOSTS), default="both",
                    help=f"round trips on the host as it is, with a wake-up latency request held on {PM_QOS}, or "
                         "both where it is writable (default)")
    ap.add_argument("--client", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.client:
        return client_main(args.client[0], args.client[1:])
    import logging

    logging.disable(logging.WARNING)
    import google.protobuf
    from google.protobuf.internal import api_implementation

    print(f"Kortex wire benchmark  (python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}, protobuf {google.protobuf.__version__} ({api_implementation.Type()}))")
    print("   (on an idle VM a woken process costs tens of microseconds, under load little: compare within a run)")
    print("\n1. codec: encode + TCP framing + reader + decode")
    for label, rate in bench_codec(args.codec_frames).items():
        unit = "RPCs" if label.startswith("one RPC") else "frames"
        print(f"   {label:<32s} {rate:>10,.0f} {unit}/s  ({1e6 / rate:.1f} us each)")

    hosts = hosts_to_run(args.host)
    if args.host == "both" and hosts == ["as-is"]:
        print(f"   ({PM_QOS} is not writable here: the round trips run on the host as it is only)")
    echo = EchoServer()
    with WireServer() as ws, tempfile.TemporaryDirectory() as tmp:
        for number, host in enumerate(hosts):
            with host_latency(host):
                rows = {f"ours {kind}, in the server's process": bench_in_process(ws, kind, args.calls, args.warmup)
                        for kind in KINDS}
                more, extras = run_rounds(ws, echo, args, Path(tmp), profile=number == 0)
            rows.update(more)
            print_round_trips(args, host, {name: summary(lat) for name, lat in rows.items()}, extras)
            if number == 0:
                profile = extras["profile"]
    print(f"\n4. profile of our client's calling thread, TCP, {args.profile_calls} calls, {HOSTS[hosts[0]]} "
          "(cProfile adds its own cost; poll/recv = waiting for the server)")
    for line in profile:
        print(f"   {line}")
    return 0


def print_round_trips(args: argparse.Namespace, host: str, stats: dict[str, dict[str, float]], extras: dict) -> None:
    print(f"\n2. round trip of Base.GetArmState, {args.calls} calls in {args.rounds} rounds after {args.warmup} "
          f"warm-up each (microseconds), {HOSTS[host]}")
    print(f"   {'client':<38s} {'p50':>8s} {'p99':>8s} {'mean':>8s}")
    for name, s in stats.items():
        print(f"   {name:<38s} {s['p50']:8.1f} {s['p99']:8.1f} {s['mean']:8.1f}")
    if extras["official"]:
        print(f"\n3. official client: {extras['official']}")
    else:
        print_ratios(stats, extras, host)


if __name__ == "__main__":
    sys.exit(main())
