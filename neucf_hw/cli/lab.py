"""Where `neucf run` / `neucf experiments` run (an embedded lockstep emulator, or a lab's arm and
camera), where they write, and how they talk to the operator while a progress bar runs."""
from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

from .errors import CliError

DEFAULT_OUT_BASE = Path("neucf_out")


def add_world_arguments(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--out", help=f"output folder (default: a new sub-folder of ./{DEFAULT_OUT_BASE} per run)")
    sp.add_argument("--force", action="store_true", help="replace the set an existing --out folder holds")
    sp.add_argument("--plots", choices=("examples", "all", "none"), default="examples",
                    help="plots of one example per scenario (default), of every run, or none")
    sp.add_argument("--arm", help="arm URL for a real arm, e.g. kortex://admin:admin@192.168.1.10 (default: "
                                  "NEUCF_ARM_URL, then arm_url in neucf.yaml, else an embedded emulator in lockstep)")
    sp.add_argument("--camera", help="camera source URL with an arm, e.g. v4l2:///dev/video0")
    sp.add_argument("--calib", help="calibration file with an arm (calib/lab.yaml)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument("--setups", help="only these setup names, comma-separated (e.g. A,B)")
    sp.add_argument("--command", dest="command_path", choices=("position", "twist"), default="position",
                    help="how commands reach the arm: stream reference positions to track (default, the "
                         "paper's) or velocities")
    sp.add_argument("--jobs", type=positive_int, default=None,
                    help="worker processes, each with its own embedded emulator (default: the machine's cores; "
                         "a real arm runs one trial at a time)")


def positive_int(text: str) -> int:
    """An argument that must be a whole number of at least 1 (argparse shows the message, exit 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def prepare_output(args) -> Path:
    """The run's output folder: --out (refused if it holds another set, unless --force), or a new
    time-stamped sub-folder of ./neucf_out."""
    from ..experiments.records import fresh_out_dir, prepare_out_dir

    if args.out:
        return prepare_out_dir(Path(args.out), force=args.force)
    base = DEFAULT_OUT_BASE
    if base.exists() and not base.is_dir():
        raise CliError(f"{base} is a file: give --out DIR", 2)
    return prepare_out_dir(fresh_out_dir(base, time.strftime(f"{args.command}-%Y%m%d-%H%M%S")))


@contextlib.contextmanager
def progress_bar(total: int, enabled: bool) -> Iterator[tuple[Callable[[str], None], Callable[[str], None]]]:
    """(step, say): step advances the bar; say prints a line of its own above it (operator prompts)."""
    if not enabled:
        yield (lambda label: None), (lambda msg: print(msg, file=sys.stderr, flush=True))
        return
    from tqdm import tqdm

    bar = tqdm(total=total, unit="trial", file=sys.stderr)

    def step(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    try:
        yield step, (lambda msg: tqdm.write(msg, file=sys.stderr))
    finally:
        bar.close()


def ask_operator() -> None:
    """Wait for the operator's Enter; a closed standard input stops the set with a clear reason."""
    try:
        input()
    except EOFError:
        raise CliError("standard input is closed: the lab path waits for the operator's Enter before each "
                       "trial; run it in a terminal", 2) from None


@contextlib.contextmanager
def open_world(args, say: Callable[[str], None]) -> Iterator[object]:
    """An embedded lockstep emulator (default) or the lab (an arm URL with --camera and --calib)."""
    from ..experiments.world import LabWorld

    if args.arm:
        from ..arm import check_arm_url

        url = check_arm_url(args.arm)  # a bad URL fails here, before anything opens
        if not (args.camera and args.calib):
            raise CliError("with an arm, also give --camera SOURCE and --calib FILE (or camera/calib in neucf.yaml)", 2)
        say(f"neucf: using the arm at {url.redacted()}, camera {args.camera}, calibration {args.calib}")
        world = LabWorld(args.arm, args.camera, args.calib, prompt=say, ask=ask_operator)
        try:
            yield world
        finally:
            world.close()
        return
    from ..experiments.embedded import embedded_world

    with embedded_world() as world:
        yield world
