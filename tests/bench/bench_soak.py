#!/usr/bin/env python3
"""Soak benchmark: cyclic UDP feedback at 1 kHz plus a 40 Hz twist stream for ten minutes.

The emulator runs in real time in its own process (``python -m kortex_emulator`` on free loopback
ports), so its memory (RSS) and CPU are its own. Our driver (``open_arm``) in this process asks for
BaseCyclic.RefreshFeedback over UDP once per slot with a 20 ms timeout per cycle, while another
thread streams ``set_velocity`` at 40 Hz along a slow circle around the table centre. Prints the
cycles requested / answered, timeouts, late (> 5 ms after the slot's due time) and skipped cycles,
round-trip p50 / p99 / worst, the longest gap between answers, the emulator's RSS at the start,
every minute and at the end, its CPU, and its own stall log (``--stall-ms``).

With KORTEX_API_PATH (the folder holding the official ``kortex_api``) and KORTEX_API_PYTHON (a
Python with protobuf 3.20) set, ``--client both`` runs the same load with the official client in
its own process, against a fresh emulator, for a side-by-side line.

    python tests/bench/bench_soak.py                      # 10 minutes, our driver
    python tests/bench/bench_soak.py --duration 30        # smoke run
    python tests/bench/bench_soak.py --client both        # and the official client
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[2]
BENCH = Path(__file__).resolve().parent
sys.path[:0] = [str(REPO), str(BENCH)]

from soak_load import CirclePattern, GcPauses, run_cyclic, run_twist  # noqa: E402

READY = re.compile(r"emulator ready: (kortex://\S+)")
STALL = re.compile(r"kortex_emulator\.stalls")
PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024
TICKS = os.sysconf("SC_CLK_TCK")


@dataclass
class Sample:
    t: float  # s since the load started
    rss_mb: float
    cpu_s: float
    load_1min: float = 0.0  # the machine's load average then (it is shared)
    runq_s: float = 0.0  # time the emulator's threads spent runnable but not running (waiting for a CPU)


class EmulatorProcess:
    """``python -m kortex_emulator`` in real time on free loopback ports; its stderr is kept."""

    def __init__(self, stall_ms: float, source: Path = REPO) -> None:
        cmd = [sys.executable, "-m", "kortex_emulator", "--host", "127.0.0.1", "--port", "0", "--udp-port", "0",
               "--no-scene", "--log-level", "INFO"]
        if stall_ms > 0:
            cmd += ["--stall-ms", f"{stall_ms:g}"]
        env = dict(os.environ, PYTHONPATH=str(source))
        # its own session, as a separately started service has (on Linux with autogroup scheduling,
        # a session is also the unit of CPU fair share, so the emulator is not in the client's group)
        self.proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env,
                                     cwd=str(source), start_new_session=True)
        self.lines: list[str] = []
        self._ready = threading.Event()
        self.url = ""
        threading.Thread(target=self._drain, name="emulator-stderr", daemon=True).start()
        if not self._ready.wait(60.0) or not self.url:
            self.stop()
            raise RuntimeError("the emulator did not start: " + " | ".join(self.lines[-5:]))

    def _drain(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip())
            m = READY.search(line)
            if m and not self.url:
                self.url = m.group(1)
                self._ready.set()
        self._ready.set()

    def sample(self, t: float) -> Sample:
        with open(f"/proc/{self.proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        rss_pages = int(fields[21])
        cpu = (int(fields[11]) + int(fields[12])) / TICKS
        return Sample(t, rss_pages * PAGE_KB / 1024.0, cpu, os.getloadavg()[0], self._run_queue_wait())

    def _run_queue_wait(self) -> float:
        """Seconds the process's threads have waited on a run queue (Linux schedstat), all threads."""
        total = 0
        task_dir = Path(f"/proc/{self.proc.pid}/task")
        for task in task_dir.iterdir():
            try:
                total += int((task / "schedstat").read_text().split()[1])
            except (OSError, IndexError, ValueError):
                pass  # a thread that just ended, or no schedstat on this kernel
        return total / 1e9

    def stall_lines(self) -> list[str]:
        return [line for line in self.lines if STALL.search(line)]

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        time.sleep(0.2)  # let the drain thread read the last lines
        return self.proc.returncode


class Sampler:
    """The emulator's RSS and CPU at the start, every ``every_s`` and at the end."""

    def __init__(self, emu: EmulatorProcess, every_s: float = 60.0) -> None:
        self.emu, self.every_s = emu, every_s
        self.samples: list[Sample] = []
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self.samples.append(emu.sample(0.0))
        self._thread = threading.Thread(target=self._run, name="soak-sampler", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.samples.append(self.emu.sample(time.perf_counter() - self._t0))

    def finish(self) -> list[Sample]:
        self._stop.set()
        self._thread.join()
        self.samples.append(self.emu.sample(time.perf_counter() - self._t0))
        return self.samples


# ------------------------------------------------------------------------------ our driver
def run_ours(url: str, args: argparse.Namespace, pattern: CirclePattern) -> dict:
    from neucf_hw.arm import ArmTimeoutError, open_arm

    with open_arm(url) as arm:
        arm.move_to(*pattern.start_cm(), speed_cm_s=10.0)
        latest = [arm.feedback().position_cm]

        def cycle(timeout_s: float) -> None:
            latest[0] = arm.feedback(deadline_s=timeout_s).position_cm

        stop = threading.Event()
        twist_out: dict = {}

        def twist() -> None:
            twist_out["stats"] = run_twist(arm.set_velocity, lambda: latest[0], pattern, args.twist_hz, stop)

        thread = threading.Thread(target=twist, name="soak-twist", daemon=True)
        gc_pauses = GcPauses(args.client_gc == "freeze")
        thread.start()
        try:
            stats = run_cyclic(cycle, lambda exc: isinstance(exc, ArmTimeoutError), args.rate, args.duration,
                               args.timeout_ms / 1e3, args.late_ms / 1e3)
        finally:
            stop.set()
            thread.join(5.0)
        client_gc = gc_pauses.finish()
        arm.stop()
    tw = twist_out.get("stats")
    return {"cyclic": stats.summary(), "twist": vars(tw) if tw else {}, "client_gc": client_gc}


# ------------------------------------------------------------------------ official client
OFFICIAL_SCRIPT = r'''
import json, sys, threading
from kortex_api.TCPTransport import TCPTransport
from kortex_api.UDPTransport import UDPTransport
from kortex_api.RouterClient import RouterClient, RouterClientSendOptions
from kortex_api.SessionManager import SessionManager
from kortex_api.autogen.client_stubs.BaseClientRpc import BaseClient
from kortex_api.autogen.client_stubs.BaseCyclicClientRpc import BaseCyclicClient
from kortex_api.autogen.messages import Base_pb2, Session_pb2
from soak_load import CirclePattern, GcPauses, run_cyclic, run_twist

a = json.loads(sys.argv[1])
errors = []

def connect(transport, port):
    transport.connect("127.0.0.1", port)
    router = RouterClient(transport, lambda exc: errors.append(str(exc)))
    session = SessionManager(router)
    session.CreateSession(Session_pb2.CreateSessionInfo(username="admin", password="admin",
                          session_inactivity_timeout=60000, connection_inactivity_timeout=2000))
    return transport, router, session

tcp = connect(TCPTransport(), a["tcp_port"])
udp = connect(UDPTransport(), a["udp_port"])
base, cyclic = BaseClient(tcp[1]), BaseCyclicClient(udp[1])
pattern = CirclePattern(tuple(a["centre_cm"]), a["radius_cm"], a["speed_cm_s"])
fb = cyclic.RefreshFeedback()
latest = [(fb.base.tool_pose_x * 100.0, fb.base.tool_pose_y * 100.0)]
options = RouterClientSendOptions()

def cycle(timeout_s):
    options.timeout_ms = timeout_s * 1000.0
    fb = cyclic.RefreshFeedback(0, options)
    latest[0] = (fb.base.tool_pose_x * 100.0, fb.base.tool_pose_y * 100.0)

def send(vx_cm_s, vy_cm_s):
    cmd = Base_pb2.TwistCommand(reference_frame=Base_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    cmd.twist.linear_x, cmd.twist.linear_y = vx_cm_s / 100.0, vy_cm_s / 100.0
    base.SendTwistCommand(cmd)

def is_timeout(exc):
    return "timeout" in (type(exc).__name__ + str(exc)).lower()

stop = threading.Event()
out = {}
thread = threading.Thread(target=lambda: out.setdefault("twist", run_twist(send, lambda: latest[0], pattern,
                          a["twist_hz"], stop)), daemon=True)
gc_pauses = GcPauses(a["client_gc"] == "freeze")
thread.start()
stats = run_cyclic(cycle, is_timeout, a["rate"], a["duration"], a["timeout_s"], a["late_s"])
stop.set()
thread.join(5.0)
client_gc = gc_pauses.finish()
base.Stop()
for transport, router, session in (udp, tcp):
    session.CloseSession()
    transport.disconnect()
tw = out.get("twist")
print(json.dumps({"cyclic": stats.summary(), "twist": vars(tw) if tw else {}, "client_gc": client_gc,
                  "errors": errors[:5]}))
'''


def official_paths() -> Optional[tuple[str, str]]:
    api, python = os.environ.get("KORTEX_API_PATH"), os.environ.get("KORTEX_API_PYTHON")
    if api and python and (Path(api) / "kortex_api").is_dir() and Path(python).exists():
        return api, python
    return None


def run_official(url: str, args: argparse.Namespace, pattern: CirclePattern) -> dict:
    from neucf_hw.arm import open_arm
    from neucf_hw.arm.url import parse_arm_url

    api, python = official_paths()
    with open_arm(url) as arm:  # the same start point as our run; the circle in base-frame cm
        arm.move_to(*pattern.start_cm(), speed_cm_s=10.0)
        centre = arm.table.to_base(*pattern.centre_cm)
    parsed = parse_arm_url(url)
    params = {"tcp_port": parsed.port, "udp_port": parsed.options.udp_port, "rate": args.rate,
              "duration": args.duration, "timeout_s": args.timeout_ms / 1e3, "late_s": args.late_ms / 1e3,
              "twist_hz": args.twist_hz, "centre_cm": [centre[0] * 100.0, centre[1] * 100.0],
              "radius_cm": pattern.radius_cm, "speed_cm_s": pattern.speed_cm_s, "client_gc": args.client_gc}
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "official_soak.py"
        script.write_text(OFFICIAL_SCRIPT)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([api, str(BENCH)]))
        proc = subprocess.run([python, str(script), json.dumps(params)], capture_output=True, text=True, env=env,
                              timeout=args.duration + 120)
    if proc.returncode != 0:
        raise RuntimeError(f"the official client failed (exit {proc.returncode}): {proc.stderr.strip()[-800:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------- report
@dataclass
class RunResult:
    client: str
    load: dict
    samples: list[Sample]
    stalls: list[str] = field(default_factory=list)
    load_avg: tuple = ()


def soak(client: str, args: argparse.Namespace) -> RunResult:
    pattern = CirclePattern(radius_cm=args.radius_cm, speed_cm_s=args.speed_cm_s)
    emu = EmulatorProcess(args.stall_ms, args.emulator_source)
    try:
        sampler = Sampler(emu, args.sample_every)
        run = run_ours if client == "ours" else run_official
        load = run(emu.url, args, pattern)
        samples = sampler.finish()
    finally:
        emu.stop()
    return RunResult(client, load, samples, emu.stall_lines(), os.getloadavg())


def print_result(r: RunResult, args: argparse.Namespace) -> None:
    c = r.load["cyclic"]
    print(f"\n{r.client}: {c['answered']:,} of {c['slots']:,} cycles answered ({c['answered_pct']:.3f} %), "
          f"{c['timeouts']} timeouts at {args.timeout_ms:g} ms, {c['late']} late (> {args.late_ms:g} ms) + "
          f"{c['skipped']} skipped = {c['late_or_skipped']} ({c['late_or_skipped_pct']:.3f} %), {c['errors']} errors")
    print(f"  of the skipped, {c['skipped_woke_late']} were the client loop waking late (its previous reply was in time)")
    print(f"  round trip p50 {c['rtt_p50_ms']:.2f} ms, p99 {c['rtt_p99_ms']:.2f} ms, p99.9 {c['rtt_p999_ms']:.2f} ms, "
          f"worst {c['rtt_worst_ms']:.1f} ms; longest gap between answers {c['worst_gap_ms']:.1f} ms; "
          f"{c['achieved_hz']:.0f} Hz; client process CPU {c['client_cpu_pct']:.0f} % of one core")
    tw = r.load.get("twist") or {}
    if tw:
        print(f"  twist stream: {tw['sent']:,} sent, {tw['errors']} errors, slowest call {tw['worst_call'] * 1e3:.1f} ms, "
              f"off the circle by at most {tw['max_radius_error_cm']:.2f} cm{'; last error: ' + tw['last_error'] if tw['errors'] else ''}")
    cg = r.load.get("client_gc") or {}
    if cg:
        print(f"  client GC ({args.client_gc}): {cg['collections']} collections, worst {cg['worst_ms']:.1f} ms, "
              f"total {cg['total_ms']:.0f} ms")
    if r.load.get("errors"):
        print(f"  client reported: {r.load['errors']}")
    s0, s1 = r.samples[0], r.samples[-1]
    per_min = ", ".join(f"{s.t / 60:.0f} min {s.rss_mb:.1f} MB (load {s.load_1min:.1f})" for s in r.samples[1:-1])
    cpu = 100.0 * (s1.cpu_s - s0.cpu_s) / max(s1.t - s0.t, 1e-9)
    print(f"  emulator RSS start {s0.rss_mb:.1f} MB, end {s1.rss_mb:.1f} MB ({s1.rss_mb - s0.rss_mb:+.1f} MB)"
          f"{'; ' + per_min if per_min else ''}; emulator CPU {cpu:.0f} % of one core")
    print(f"  the emulator's threads waited {s1.runq_s - s0.runq_s:.1f} s in all for a CPU (runnable, not running: "
          f"the machine's other load)")
    print(f"  load average at the end (1/5/15 min): {' '.join(f'{v:.2f}' for v in r.load_avg)}")
    if args.stall_ms > 0:
        events = [line for line in r.stalls if "stall summary" not in line]
        summary = [line.split("stall summary: ", 1)[1] for line in r.stalls if "stall summary" in line]
        print(f"  emulator stall log: {len(events)} events over {args.stall_ms:g} ms")
        for line in events[-args.show_stalls:] if args.show_stalls > 0 else []:
            print(f"    {line}")
        for part in (summary[-1].split("; ") if summary else ["no summary (did the emulator stop cleanly?)"]):
            print(f"    {part}")


def parse_args(argv: Optional[list[str]]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=600.0, help="seconds of load (default 600)")
    p.add_argument("--rate", type=float, default=1000.0, help="cyclic feedback rate, Hz (default 1000)")
    p.add_argument("--timeout-ms", type=float, default=20.0, help="timeout of each cycle (default 20)")
    p.add_argument("--late-ms", type=float, default=5.0, help="a reply later than this after its slot is late")
    p.add_argument("--twist-hz", type=float, default=40.0, help="twist stream rate (default 40)")
    p.add_argument("--radius-cm", type=float, default=5.0, help="circle radius around the table centre")
    p.add_argument("--speed-cm-s", type=float, default=3.0, help="tool speed along the circle")
    p.add_argument("--client", choices=("ours", "official", "both"), default="ours")
    p.add_argument("--client-gc", choices=("freeze", "default"), default="freeze",
                   help="freeze: each client process freezes its start-up objects (gc.freeze) before the load, "
                        "so its own full collections do not count against the emulator (default); default: leave "
                        "Python's collector as it is")
    p.add_argument("--stall-ms", type=float, default=5.0,
                   help="the emulator logs UDP replies, lock holds and GC pauses longer than this (0: off)")
    p.add_argument("--show-stalls", type=int, default=10, help="stall-log lines to print (the last ones)")
    p.add_argument("--sample-every", type=float, default=60.0, help="seconds between emulator RSS samples")
    p.add_argument("--emulator-source", type=Path, default=REPO,
                   help="run the emulator from this checkout (an A/B comparison; default: this one)")
    p.add_argument("--json", action="store_true", help="print the results as JSON too")
    args = p.parse_args(argv)
    if not 0 < args.rate <= 1000:
        p.error(f"--rate {args.rate:g} must be in (0, 1000] Hz")
    if args.duration <= 0 or args.timeout_ms <= 0 or args.twist_hz <= 0:
        p.error("--duration, --timeout-ms and --twist-hz must be positive")
    return args


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    clients = ["ours", "official"] if args.client == "both" else [args.client]
    if "official" in clients and official_paths() is None:
        print("official client: skipped (set KORTEX_API_PATH and KORTEX_API_PYTHON)")
        clients.remove("official")
    if not clients:
        return 2
    print(f"soak: {args.duration:g} s of BaseCyclic.RefreshFeedback over UDP at {args.rate:g} Hz (timeout "
          f"{args.timeout_ms:g} ms, late > {args.late_ms:g} ms) + a {args.twist_hz:g} Hz twist stream; emulator in "
          f"real time in its own process; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the start")
    results = []
    for client in clients:
        r = soak(client, args)
        print_result(r, args)
        results.append(r)
    if args.json:
        print(json.dumps([{"client": r.client, **r.load, "samples": [vars(s) for s in r.samples],
                           "stalls": r.stalls} for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
