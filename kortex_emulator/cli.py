"""``kortex-emulator``: serve an emulated Gen3-lite on the Kortex ports until Ctrl-C / SIGTERM."""
from __future__ import annotations

import argparse
import errno
import gc
import logging
import signal
import sys
import threading
from dataclasses import replace

from .config import DEFAULT_HOST, EmulatorConfig


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="kortex-emulator", description="Kinova Gen3-lite emulator (Kortex API 2.x wire protocol)")
    p.add_argument("--config", help="YAML or JSON file with emulator settings (command-line options override it)")
    p.add_argument("--host", help=f"address to bind (default {DEFAULT_HOST}: this machine only; "
                                  "0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, help="TCP port for RPCs (default 10000; 0 picks a free port)")
    p.add_argument("--udp-port", type=int, help="UDP port for cyclic data (default 10001)")
    p.add_argument("--scene-port", type=int, help="gRPC port of the scene service (default 10010)")
    p.add_argument("--no-scene", action="store_true", help="do not serve the scene service")
    p.add_argument("--lockstep", action="store_true", help="emulator time advances only through Scene.Advance")
    p.add_argument("--speed-limit", type=float, help="tool linear speed limit in m/s (default and maximum 0.25)")
    p.add_argument("--marker", action="store_true",
                   help="fit the tool with the calibration marker (a magenta cap) for neucf calibrate-arm")
    p.add_argument("--user", action="append", metavar="NAME:PASSWORD", help="accepted credentials (default admin:admin)")
    p.add_argument("--stall-ms", type=float,
                   help="log UDP replies, physics batches and GC pauses longer than this many ms (default 0: off)")
    p.add_argument("--log-level", default="INFO", type=str.upper, choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="DEBUG, INFO (default), WARNING or ERROR")
    return p


def config_from_args(args: argparse.Namespace) -> EmulatorConfig:
    cfg = EmulatorConfig.from_file(args.config) if args.config else EmulatorConfig()
    changes = {}
    for name in ("host", "port", "udp_port", "scene_port", "speed_limit", "stall_ms"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.no_scene:
        changes["scene_port"] = None
    if args.lockstep:
        changes["lockstep"] = True
    if args.marker:
        changes["marker"] = replace(cfg.marker, enabled=True)
    if args.user:
        creds = {}
        for item in args.user:
            if ":" not in item:
                raise ValueError(f"--user {item!r}: expected NAME:PASSWORD")
            name, password = item.split(":", 1)
            creds[name] = password
        changes["credentials"] = creds
    cfg = replace(cfg, **changes)
    cfg.validate("command line")
    return cfg


def settle_gc() -> None:
    """After start-up, in the emulator's own process: collect once, then freeze what is left, so
    later collections never walk the ~40k long-lived objects of the loaded libraries (a full
    collection over them holds every thread, the UDP replies too, for tens of ms). Not done for
    an emulator embedded in another process, whose objects are not ours to freeze."""
    gc.collect()
    gc.freeze()


def release_gc() -> None:
    """Before exit, undo ``settle_gc``. The arm, frozen at start-up, sits in reference cycles that
    no collection looks at while it is frozen, and holds its last motion generator: unfrozen, they
    are collected at exit before Ruckig's module is torn down (else nanobind prints its objects as
    leaks)."""
    gc.unfreeze()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    log = logging.getLogger("kortex-emulator")
    from neucf_hw.grpc_server import grpc_core_speaks_at

    from .emulator import Emulator

    grpc_core_speaks_at(getattr(logging, args.log_level))

    try:
        cfg = config_from_args(args)
        emulator = Emulator(cfg)  # preloads the configured zones, sequences and users, or refuses them
    except ValueError as exc:
        print(f"kortex-emulator: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()  # handlers first: a SIGTERM right after "serving" must stop it cleanly
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    settle_gc()
    try:
        emulator.start()
    except ValueError as exc:  # a setting the parts refuse as they start: bad input too
        print(f"kortex-emulator: cannot start: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        hint = ("another emulator there? pick free ports with --port, --udp-port, --scene-port (0: any free one)"
                if exc.errno == errno.EADDRINUSE else "check --host")
        print(f"kortex-emulator: cannot start: {exc.strerror or exc}; {hint}", file=sys.stderr)
        return 1
    scene = f", scene gRPC on {cfg.host}:{emulator.scene_port}" if emulator.scene_port else ""
    log.info("serving %s%s; Ctrl-C to stop", emulator.url, scene)
    stop.wait()
    log.info("stopping")
    emulator.stop()
    release_gc()
    return 0


if __name__ == "__main__":
    sys.exit(main())
