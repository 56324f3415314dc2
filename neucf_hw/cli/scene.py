"""``neucf scene``: put balls on the emulator's table from the shell (the scene gRPC service).

    neucf scene list [--json]                   the beacons on the table
    neucf scene place target|stop X Y [--id N]  a ball at W (X, Y) cm
    neucf scene move ID X Y
    neucf scene remove ID

Every action takes ``--scene HOST:PORT`` (default $NEUCF_SCENE, else 127.0.0.1:10010, the
emulator's default scene port).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from ..scene.client import DEFAULT_SCENE_TARGET, KINDS, SceneClient, SceneClientError
from .lab import beacon_id, host_port


def add_arguments(sub: Any) -> None:
    p = sub.add_parser("scene", help="place, move, remove or list balls on the emulator's table",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--scene", type=host_port, default=os.environ.get("NEUCF_SCENE", DEFAULT_SCENE_TARGET),
                        help=f"scene service HOST:PORT (default $NEUCF_SCENE or {DEFAULT_SCENE_TARGET})")
    actions = p.add_subparsers(dest="scene_action", required=True, metavar="{list,place,move,remove}")
    ls = actions.add_parser("list", parents=[common], help="the beacons on the table")
    ls.add_argument("--json", action="store_true")
    place = actions.add_parser("place", parents=[common], help="place a ball at W (X, Y) cm")
    place.add_argument("kind", choices=sorted(KINDS))
    place.add_argument("x", type=float, help="x in the table frame W, cm")
    place.add_argument("y", type=float, help="y in the table frame W, cm")
    place.add_argument("--id", type=beacon_id, default=0, help="beacon id (default 0: the scene picks one)")
    move = actions.add_parser("move", parents=[common], help="move ball ID to W (X, Y) cm")
    move.add_argument("id", type=beacon_id)
    move.add_argument("x", type=float)
    move.add_argument("y", type=float)
    remove = actions.add_parser("remove", parents=[common], help="remove ball ID")
    remove.add_argument("id", type=beacon_id)
    p.set_defaults(func=cmd_scene)


def cmd_scene(args: argparse.Namespace) -> int:
    try:
        with SceneClient(args.scene) as scene:
            return _run(scene, args)
    except SceneClientError as exc:
        print(f"neucf scene: {exc}", file=sys.stderr)
        return 2 if exc.code == "INVALID_ARGUMENT" else 1


def _run(scene: SceneClient, args: argparse.Namespace) -> int:
    action = args.scene_action
    if action == "list":
        balls = scene.list()
        if args.json:
            print(json.dumps([b.as_dict() for b in balls]))
        elif not balls:
            print("the table is empty")
        for b in balls if not args.json else ():
            print(f"#{b.id} {b.kind} ({b.x_cm:.2f}, {b.y_cm:.2f}) cm")
    elif action == "place":
        b = scene.place(args.kind, args.x, args.y, args.id)
        print(f"placed #{b.id} {b.kind} at ({b.x_cm:.2f}, {b.y_cm:.2f}) cm")
    elif action == "move":
        b = scene.move(args.id, args.x, args.y)
        print(f"moved #{b.id} {b.kind} to ({b.x_cm:.2f}, {b.y_cm:.2f}) cm")
    else:
        scene.remove(args.id)
        print(f"removed #{args.id}")
    return 0
