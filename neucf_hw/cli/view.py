"""``neucf view`` and ``--view``: the live page, the Stop path (Ctrl-C or the page's Stop button)
and lockstep pacing.

    neucf view                         play by hand: NeuCF on the emulator's empty table, placed balls
    neucf run --view                   static_1, watched live (also neucf experiments --view, and --arm ...)

Both Ctrl-C and the page's Stop button end a run the same way: a KeyboardInterrupt in the main
thread, whose handler (``watch``) stops the arm through the driver and waits until the driver's
feedback shows it at rest. With ``--view`` the page stays up until Ctrl-C after a run that ended
or was stopped from the page (a Ctrl-C in the terminal ends it all at once).
"""
from __future__ import annotations

import argparse
import contextlib
import itertools
import sys
import time
from dataclasses import dataclass
from typing import Any, Iterator, Optional

from ..experiments.scenarios import DEFAULT_START_CM, BeaconEvent, Expected, Scenario, Setup
from .lab import non_negative_float, port_number

PLAY_TIME_LIMIT_S = 3600.0
# A trial ends once the controller has reached or stopped and every scripted event is done; one
# event at the time limit (removing a beacon that is not there, which the live world skips) keeps
# a round of play open for the hour, so a person can reach, move, stop and switch at will.
PLAY = Scenario("play", [Setup("by_hand", [BeaconEvent(PLAY_TIME_LIMIT_S, "remove", 0)], PLAY_TIME_LIMIT_S,
                               Expected(), DEFAULT_START_CM)],
                "an empty table: place, move and remove balls from the page or with neucf scene")


def add_view_options(p: argparse.ArgumentParser, default_view: bool = False) -> None:
    if not default_view:
        p.add_argument("--view", action="store_true", help="serve the live page while the run plays")
    p.add_argument("--view-host", default="127.0.0.1",
                   help="address the page is served on (default 127.0.0.1; any other needs a token)")
    p.add_argument("--view-port", type=port_number, default=8765,
                   help="port of the page (default 8765; 0: any free port)")
    p.add_argument("--view-token", help="token the page asks for (default: none on loopback, a random one elsewhere)")
    p.add_argument("--view-wait", action="store_true", help="start the run only once a page is open")
    p.add_argument("--pace", type=non_negative_float, default=None,
                   help="emulated seconds per wall second in lockstep (default 1 with the view, else as fast as "
                        "possible; 0: as fast as possible)")


def add_arguments(sub: Any) -> None:
    p = sub.add_parser("view", help="the live page: play by hand with NeuCF on the emulator (or the lab)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", choices=("neucf", "polynomial"), default="neucf")
    p.add_argument("--arm", help="arm URL for a real arm (default: an embedded emulator in lockstep)")
    p.add_argument("--camera", help="camera source URL with --arm, e.g. v4l2:///dev/video0")
    p.add_argument("--calib", help="calibration file with --arm")
    add_view_options(p, default_view=True)
    p.set_defaults(func=cmd_view, view=True)


def cmd_view(args: argparse.Namespace) -> int:
    from ..experiments.runner import record_of, run_trial
    from .lab import open_world

    say = (lambda msg: print(msg, file=sys.stderr, flush=True))
    with open_world(args, say) as world, watch(args, world, stopped_code=0) as live:
        for n in itertools.count(1):
            result = run_trial(live.world, PLAY, PLAY.setups[0], n, args.controller, seed=n, observer=live.observer)
            live.observer.run_recorded(record_of(result, ""))
    return 0


@dataclass
class Live:
    world: Any  # the world the runner should use (paced and watched when viewing)
    observer: Any  # RunObserver, or None without the view
    server: Any  # ViewServer, or None
    stop: Any = None  # the page's StopAction, or None


@contextlib.contextmanager
def watch(args: argparse.Namespace, world: Any, trials_total: Optional[int] = None,
          stopped_code: int = 130) -> Iterator[Live]:
    """Set up the view (with ``--view``) and pacing around a run, and handle its stop."""
    from ..experiments.world import EmulatorWorld

    viewing = bool(getattr(args, "view", False))
    pace = getattr(args, "pace", None)
    pace = (1.0 if viewing else None) if pace is None else pace  # >= 0: lab.non_negative_float
    if not isinstance(world, EmulatorWorld):
        pace = None  # the lab runs in real time anyway
    live = Live(world, None, None)
    if viewing or pace:
        live = _start(args, world, pace, trials_total, viewing)
    try:
        yield live
    except KeyboardInterrupt:
        _stopped(live)
        if live.stop is not None and live.stop.requested:  # from the page: keep showing it
            _linger(live.server)
        raise SystemExit(stopped_code)
    else:
        if live.observer is not None:
            live.observer.status("over", "the run is over")
        _linger(live.server)
    finally:
        if live.server is not None:
            live.server.stop()


def _start(args: argparse.Namespace, world: Any, pace: Optional[float], trials_total: Optional[int],
           viewing: bool) -> Live:
    from ..view.hub import Hub
    from ..view.live_world import LiveWorld
    from ..view.actions import StopAction
    from ..view.observer import RunObserver

    hub = Hub()
    live = Live(LiveWorld(world, hub, pace), None, None)
    if not viewing:
        return live
    live.observer = RunObserver(hub, trials_total)
    live.stop = StopAction(world.arm, live.observer)
    live.server = _serve(args, hub, world, live.stop, pace)
    if getattr(args, "view_wait", False):
        live.observer.status("starting", "the run starts when a page is open")
        _wait_for_page(live.server, hub)
    live.observer.status("running", "")
    return live


def _wait_for_page(server: Any, hub: Any) -> None:
    print(f"view: waiting for a page to open {server.url}", file=sys.stderr, flush=True)
    try:
        while hub.readers == 0:
            time.sleep(0.05)
    except KeyboardInterrupt:
        server.stop()
        raise SystemExit(130) from None


def _serve(args: argparse.Namespace, hub: Any, world: Any, stop: Any, pace: Optional[float]) -> Any:
    from ..scene.client import SceneClient
    from ..view.actions import SceneActions
    from ..view.auth import is_loopback, new_token
    from ..view.server import ViewControls, ViewSettings, serve_view

    token = args.view_token or (None if is_loopback(args.view_host) else new_token())
    scene_target = getattr(world, "scene_target", None)
    info = {"world": "emulator, lockstep" + (f", paced x{pace:g}" if pace else ", not paced") if scene_target
            else "lab (real arm and camera)"}
    scene = None
    if scene_target is not None:
        info["scene service"] = scene_target
        scene = SceneActions(SceneClient(scene_target, stub=world.scene))
    table = world.arm.table
    controls = ViewControls(stop=stop, scene=scene, table_size_cm=table.table_size_cm,
                            arm_base_cm=tuple(float(v) for v in table.to_table(0.0, 0.0)), info=info)
    try:
        settings = ViewSettings(host=args.view_host, port=args.view_port, token=token)
        server = serve_view(hub, controls, settings)
    except (ValueError, OSError) as exc:
        raise SystemExit(f"neucf: {exc}") from None
    print(f"view: {server.url}  (Stop on the page or Ctrl-C here stops the arm)", file=sys.stderr, flush=True)
    if scene_target is not None:
        print(f"view: scene service {scene_target}  (neucf scene list --scene {scene_target})", file=sys.stderr,
              flush=True)
    return server


def _stopped(live: Live) -> None:
    from ..experiments.stopping import stop_at_rest

    try:
        report = stop_at_rest(live.world)
    except KeyboardInterrupt:
        print("neucf: interrupted again while stopping; closing the connection (the arm's watchdog stops it)",
              file=sys.stderr)
        return
    except Exception as exc:  # noqa: BLE001 - say what happened, then close as usual
        message = f"stopped, but the arm could not be confirmed at rest: {exc}"
        rest = None
    else:
        x, y = report.position_cm
        state = "at rest" if report.at_rest else "NOT at rest"
        message = (f"stopped: the arm is {state} ({report.speed_cm_s:.3f} cm/s at ({x:.2f}, {y:.2f}) cm, "
                   "driver feedback)")
        rest = report.as_dict()
    print(f"neucf: {message}", file=sys.stderr, flush=True)
    if live.observer is not None:
        live.observer.status("stopped", message, rest=rest)


def _linger(server: Any) -> None:
    if server is None:
        return
    print(f"view: the run is over; the page stays at {server.url} until Ctrl-C", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
