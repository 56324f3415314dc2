"""``neucf``: the command line. The only place that configures logging and prints.

    neucf run                      emulator embedded, static_1 for both controllers, table + plots
    neucf experiments [--scenario static_1,stop,...] [--repeats N] [--out DIR]
    neucf calibrate / detect / camera serve     (camera tools)
    neucf bringup --arm URL ...    the lab checklist for a real arm
    neucf emulator ...             same as kortex-emulator
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
from pathlib import Path
from typing import Iterator, Optional

DEFAULT_OUT = Path("neucf_out")


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.WARNING),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@contextlib.contextmanager
def _world(args) -> Iterator[object]:
    """An embedded lockstep emulator (default) or the lab (--arm/--camera/--calib)."""
    from ..experiments.world import EmulatorWorld, LabWorld

    if args.arm:
        if not (args.camera and args.calib):
            raise SystemExit("neucf: with --arm, also give --camera SOURCE and --calib FILE")
        world = LabWorld(args.arm, args.camera, args.calib)
        try:
            yield world
        finally:
            world.close()
        return
    from kortex_emulator.config import CameraConfig
    from kortex_emulator.emulator import Emulator, loopback_config

    # a 960x540 virtual camera keeps batches fast; detection is the same code at any size
    cfg = loopback_config(camera=CameraConfig(width=960, height=540, fps=15.0))
    with Emulator(cfg) as emu:
        world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
        try:
            yield world
        finally:
            world.close()


def _progress(total: int, enabled: bool):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="trial", file=sys.stderr)

    def step(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    return step, bar.close


def cmd_experiments(args, default_scenarios: str) -> int:
    from ..experiments.report import tables_markdown
    from ..experiments.runner import ExperimentPlan, run_experiments
    from ..experiments.scenarios import ScenarioError, load_builtin, load_scenario

    names = [n.strip() for n in (args.scenario or default_scenarios).split(",") if n.strip()]
    try:
        scenarios = [load_scenario(n) if n.endswith((".yaml", ".yml", ".json")) else load_builtin(n) for n in names]
    except (ScenarioError, OSError, KeyError, ValueError) as exc:
        print(f"neucf: {exc}", file=sys.stderr)
        return 2
    plan = ExperimentPlan(scenarios, repeats=args.repeats,
                          setups=set(args.setups.split(",")) if args.setups else None)
    out = Path(args.out)
    t0 = time.perf_counter()
    step, close = _progress(plan.trials(), not args.no_progress)
    try:
        with _world(args) as world:
            records = run_experiments(world, plan, out, progress=step)
    finally:
        close()
    wall = time.perf_counter() - t0
    print(tables_markdown(records))
    print()
    peak = max((r["peak_speed_cm_s"] for r in records), default=0.0)
    print(f"{len(records)} runs in {wall:.1f} s wall; peak tool speed {peak:.2f} cm/s; results in {out}/results.json, "
          f"tables in {out}/tables.md, plots in {out}/plots/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="neucf", description="NeuCF reaching on a Kinova Gen3-lite (real or emulated)")
    p.add_argument("--log-level", default="WARNING")
    sub = p.add_subparsers(dest="command")

    def world_args(sp):
        sp.add_argument("--out", default=str(DEFAULT_OUT), help=f"output folder (default ./{DEFAULT_OUT})")
        sp.add_argument("--arm", help="arm URL for a real arm, e.g. kortex://admin:admin@192.168.1.10 "
                                      "(default: an embedded emulator in lockstep)")
        sp.add_argument("--camera", help="camera source URL with --arm, e.g. v4l2:///dev/video0")
        sp.add_argument("--calib", help="calibration file with --arm (calib/NAME.yaml)")
        sp.add_argument("--no-progress", action="store_true", help="no progress bar")
        sp.add_argument("--setups", help="only these setup names, comma-separated (e.g. A,B)")

    run = sub.add_parser("run", help="the main job: static_1 with both controllers on the emulator")
    world_args(run)
    run.add_argument("--scenario", help="scenario names or files (default static_1)")
    run.add_argument("--repeats", type=int, default=1)
    exp = sub.add_parser("experiments", help="the paper's scenarios x setups x repeats x controllers")
    world_args(exp)
    exp.add_argument("--scenario", help="comma-separated: static_1,static_2,stop,switch_1,switch_2 (default all) "
                                        "or scenario files")
    exp.add_argument("--repeats", type=int, default=3)

    from ..camera.cli import add_arguments as camera_arguments

    camera_arguments(sub)
    try:
        from .bringup import add_arguments as bringup_arguments

        bringup_arguments(sub)
    except ImportError:  # pragma: no cover - during development only
        pass
    from .calibrate_arm import add_arguments as calibrate_arm_arguments
    calibrate_arm_arguments(sub)
    emu = sub.add_parser("emulator", help="run the Gen3-lite emulator (same as kortex-emulator)", add_help=False)
    emu.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def main(argv: Optional[list[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "emulator":
        from kortex_emulator.cli import main as emulator_main

        return emulator_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.log_level)
    if args.command is None:
        args = parser.parse_args(["run", *argv])
    if args.command == "run":
        return cmd_experiments(args, "static_1")
    if args.command == "experiments":
        return cmd_experiments(args, "static_1,static_2,stop,switch_1,switch_2")
    func = getattr(args, "handler", None) or getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    return int(func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
