"""``neucf``: the command line. The only place that configures logging and prints.

    neucf run                      emulator embedded, static_1 for both controllers, table + plots
    neucf experiments [--scenario static_1,stop,...] [--repeats N] [--out DIR]
    neucf calibrate / detect / camera serve     (camera tools)
    neucf bringup --arm URL ...    the lab checklist for a real arm
    neucf view / run --view        the live page (cli/view.py); neucf scene ...: balls on the emulator's table
    neucf sweep GRID.yaml          NeuCF parameter sweeps on Ray (local, or --address a cluster)
    neucf emulator ...             same as kortex-emulator

Errors are one line on stderr: exit 2 for bad input (arguments, files, an output folder that
holds another set), 1 for a failure at run time (the arm refused, a lost connection), 130 for
Ctrl-C (completed runs are kept).
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import time
from pathlib import Path
from typing import Iterator, Optional

from .errors import CliError, guarded
from .lab import (add_world_arguments, check_world_arguments, interrupted, open_world, output_folder,
                  positive_int, progress_bar)

DEFAULT_SCENARIOS = "static_1,static_2,stop,switch_1,switch_2"
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
log = logging.getLogger("neucf_hw.cli")


def _setup_logging(level: str) -> None:
    numeric = getattr(logging, str(level).upper(), None)
    if not isinstance(numeric, int):
        raise CliError(f"--log-level {level!r} is not one of DEBUG, INFO, WARNING, ERROR", 2)
    logging.basicConfig(level=numeric, format=LOG_FORMAT)
    _opencv_speaks_at(numeric)
    from ..grpc_server import grpc_core_speaks_at

    grpc_core_speaks_at(numeric)
    for h in logging.getLogger().handlers:  # the console shows the level asked for, even when
        if h.level == logging.NOTSET:  # a run folder's log takes more
            h.setLevel(numeric)


def _opencv_speaks_at(level: int) -> None:
    """OpenCV writes its own warnings to stderr (a camera that will not open gives one beside our
    one-line error): they show at --log-level DEBUG only, here and in the worker processes."""
    quiet = level > logging.DEBUG
    os.environ["OPENCV_LOG_LEVEL"] = "ERROR" if quiet else "INFO"  # for processes started from here
    try:
        import cv2

        logs = cv2.utils.logging
        logs.setLogLevel(logs.LOG_LEVEL_ERROR if quiet else logs.LOG_LEVEL_INFO)
    except (ImportError, AttributeError):  # pragma: no cover - an OpenCV without its logging module
        pass


@contextlib.contextmanager
def _log_to_folder(out: Path) -> Iterator[None]:
    """Every run folder keeps its own log (INFO and above, whatever the console shows)."""
    handler = logging.FileHandler(out / "neucf.log")
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    handler.setLevel(logging.INFO)
    root = logging.getLogger()
    level = root.level
    root.addHandler(handler)
    root.setLevel(min(level, logging.INFO))
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
        handler.close()


def _plan(args, default_scenarios: str):
    from ..experiments.runner import ExperimentPlan
    from ..experiments.scenarios import load_builtin, load_scenario

    names = [n.strip() for n in (args.scenario or default_scenarios).split(",") if n.strip()]
    if not names:
        raise CliError(f"--scenario {args.scenario!r} names no scenario", 2)
    scenarios = [load_scenario(n) if n.endswith((".yaml", ".yml", ".json")) else load_builtin(n) for n in names]
    twice = sorted({sc.name for sc in scenarios if [o.name for o in scenarios].count(sc.name) > 1})
    if twice:  # runs are kept by scenario name: the second would overwrite the first's trajectories
        raise CliError(f"--scenario: scenario {', '.join(twice)} is given twice (a scenario file's name counts)", 2)
    setups = None
    if args.setups:
        setups = {s.strip() for s in args.setups.split(",") if s.strip()}
        known = {su.name for sc in scenarios for su in sc.setups}
        if not setups <= known:
            raise CliError(f"--setups: unknown setup(s) {', '.join(sorted(setups - known))}; "
                           f"the scenarios have {', '.join(sorted(known))}", 2)
    return ExperimentPlan(scenarios, repeats=args.repeats, setups=setups, command=args.command_path)


def cmd_experiments(args, default_scenarios: str) -> int:
    from ..experiments.parallel import default_jobs, run_parallel
    from ..experiments.report import tables_markdown
    from ..experiments.runner import run_experiments
    from .view import watch

    plan = _plan(args, default_scenarios)
    paced = bool(getattr(args, "pace", None))  # paced (or watched) runs share one world, in order
    if (args.arm or paced) and (args.jobs or 1) > 1:
        raise CliError("--jobs runs several embedded emulators as fast as they go; with a real arm or --pace, "
                       "trials run one at a time", 2)
    check_world_arguments(args)  # bad input is refused before the output folder is made
    t0, out = time.perf_counter(), None
    try:
        with output_folder(args) as out, _log_to_folder(out), \
                progress_bar(plan.trials(), not args.no_progress) as (step, say):
            if args.arm or paced or getattr(args, "view", False):  # one world: a lab, a paced run or one watched
                with open_world(args, say) as world, watch(args, world, plan.trials()) as live:
                    records = run_experiments(live.world, plan, out, progress=step, plots=args.plots,
                                              observer=live.observer)
            else:  # embedded emulators, one per worker process
                try:
                    records = run_parallel(plan, out, args.jobs or default_jobs(), progress=step, plots=args.plots)
                except KeyboardInterrupt:
                    raise SystemExit(130) from None
    except SystemExit as stop:  # Ctrl-C, or the page's Stop: the arm was stopped (cli/view.py watch)
        if stop.code == 130:
            raise interrupted(out, "results.json") from None
        raise
    wall = time.perf_counter() - t0
    print(tables_markdown(records))
    print()
    peak = max((r["peak_speed_cm_s"] for r in records), default=0.0)
    print(f"{len(records)} runs in {wall:.1f} s wall; peak tool speed {peak:.2f} cm/s; results in {out}/results.json, "
          f"tables in {out}/tables.md, {'' if args.plots == 'none' else f'plots in {out}/plots/, '}log in {out}/neucf.log")
    _check_scenes_shown(records, out)
    return 0


def _check_scenes_shown(records: list[dict], out: Path) -> None:
    """A set with runs whose scripted beacon events the camera never showed has failed (exit 1)."""
    missed = [r for r in records if r.get("missed_events")]
    if missed:
        r = missed[0]
        raise CliError(f"{len(missed)} of {len(records)} runs are left out of the tables: the camera did not show "
                       f"their scripted beacon events (first: {r['scenario']}/{r['setup']} r{r['repeat']} "
                       f"{r['controller']}: {r['missed_events'][0]}); see missed_events in {out}/results.json", 1)


def build_parser() -> argparse.ArgumentParser:
    from .view import add_arguments as view_arguments, add_view_options

    p = argparse.ArgumentParser(prog="neucf", description="NeuCF reaching on a Kinova Gen3-lite (real or emulated)")
    p.add_argument("--log-level", default="WARNING", help="DEBUG, INFO, WARNING (default) or ERROR")
    sub = p.add_subparsers(dest="command")
    run = sub.add_parser("run", help="the main job: static_1 with both controllers on the emulator")
    add_world_arguments(run)
    add_view_options(run)
    run.add_argument("--scenario", help="scenario names or files (default static_1)")
    run.add_argument("--repeats", type=positive_int, default=1, help="repeats of every setup (default 1)")
    exp = sub.add_parser("experiments", help="the paper's scenarios x setups x repeats x controllers")
    add_world_arguments(exp)
    add_view_options(exp)
    exp.add_argument("--scenario", help=f"comma-separated: {DEFAULT_SCENARIOS} (default all) or scenario files")
    exp.add_argument("--repeats", type=positive_int, default=3, help="repeats of every setup (default 3, the paper's)")

    from ..camera.cli import add_arguments as camera_arguments
    from .bringup import add_arguments as bringup_arguments
    from .scene import add_arguments as scene_arguments

    from .sweep import add_arguments as sweep_arguments

    camera_arguments(sub)
    bringup_arguments(sub)
    view_arguments(sub)
    scene_arguments(sub)
    from .calibrate_arm import add_arguments as calibrate_arm_arguments

    calibrate_arm_arguments(sub)
    sweep_arguments(sub)
    emu = sub.add_parser("emulator", help="run the Gen3-lite emulator (same as kortex-emulator)", add_help=False)
    emu.add_argument("rest", nargs=argparse.REMAINDER)
    for sp in sub.choices.values():  # --log-level also after the sub-command
        if sp is not emu:
            _log_level_anywhere(sp)
    return p


def _log_level_anywhere(parser: argparse.ArgumentParser) -> None:
    """--log-level accepted by ``parser`` and by its own sub-commands (``neucf scene list --log-level``)."""
    if "--log-level" not in parser._option_string_actions:
        parser.add_argument("--log-level", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for nested in action.choices.values():
                _log_level_anywhere(nested)


def _fill_from_settings(args) -> None:
    """--arm, --camera and --calib from NEUCF_ARM_URL and the config file where not given."""
    from ..settings import config_value, configured_arm_url

    if hasattr(args, "arm") and not args.arm:
        args.arm = configured_arm_url(None)
    for name in ("camera", "calib"):
        if hasattr(args, name) and getattr(args, name) is None:
            setattr(args, name, config_value(name))


def _dispatch(parser: argparse.ArgumentParser, args) -> int:
    _setup_logging(args.log_level)
    _fill_from_settings(args)
    if args.command == "run":
        return cmd_experiments(args, "static_1")
    if args.command == "experiments":
        return cmd_experiments(args, DEFAULT_SCENARIOS)
    func = getattr(args, "handler", None) or getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    return int(func(args) or 0)


def _emulator_argv(argv: list[str]) -> Optional[list[str]]:
    """kortex-emulator's arguments when the command is ``neucf [--log-level L] emulator ...``, else
    None. The sub-parser cannot take the emulator's options (argparse refuses options a REMAINDER
    sub-parser does not know), so the emulator gets them here, with a --log-level given before the
    sub-command passed on ahead of them (one given after it wins)."""
    i = 0
    while i < len(argv) and (argv[i] == "--log-level" or argv[i].startswith("--log-level=")):
        i += 1 if "=" in argv[i] else 2
    return argv[:i] + argv[i + 1:] if argv[i:i + 1] == ["emulator"] else None


def main(argv: Optional[list[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    emulator_argv = _emulator_argv(argv)
    if emulator_argv is not None:
        from kortex_emulator.cli import main as emulator_main

        return emulator_main(emulator_argv)
    parser = build_parser()
    if not argv:  # a bare `neucf` explains itself instead of running anything
        parser.print_help()
        return 2
    args = parser.parse_args(argv)
    return guarded(lambda: _dispatch(parser, args))


if __name__ == "__main__":
    sys.exit(main())
