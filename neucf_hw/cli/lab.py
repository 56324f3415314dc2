"""Where `neucf run` / `neucf experiments` run (an embedded lockstep emulator, or a lab's arm and
camera), where they write, and how they talk to the operator while a progress bar runs."""
from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

from .errors import CliError

if TYPE_CHECKING:
    from ..arm import ArmUrl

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


def _parsed(text: str, parse: Callable[[str], Any], noun: str) -> Any:
    try:
        return parse(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None


def positive_int(text: str) -> int:
    """An argument that must be a whole number of at least 1 (argparse shows the message, exit 2)."""
    value = _parsed(text, int, "a whole number")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def non_negative_float(text: str) -> float:
    """An argument that must be a finite number of at least 0 (argparse shows the message, exit 2)."""
    value = _parsed(text, float, "a number")
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def port_number(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    value = _parsed(text, int, "a port number")
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port {value} is not in 0..65535")
    return value


def beacon_id(text: str) -> int:
    """A beacon id as the scene service takes it (an unsigned 32-bit number)."""
    value = _parsed(text, int, "a whole number")
    if not 0 <= value < 2**32:
        raise argparse.ArgumentTypeError(f"beacon id {value} is not in 0..{2**32 - 1}")
    return value


def host_port(text: str) -> str:
    """HOST:PORT of a service (the port 1..65535)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT (a port 1..65535)")
    return text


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
def output_folder(args, prepare: Callable[[argparse.Namespace], Path] = prepare_output) -> Iterator[Path]:
    """The folder ``prepare`` makes ready, for the command's body. A command that fails before it
    keeps a run there takes away what it made, so a failed start leaves no empty run folder behind;
    a folder with runs stays."""
    from ..experiments.records import restore_set_aside

    planned = Path(args.out) if args.out else DEFAULT_OUT_BASE
    made = next((p for p in (planned, *planned.parents) if p.exists()), None)
    out = prepare(args)
    try:
        yield out
    except BaseException:
        if not (out / "results.json").is_file() and restore_set_aside(out):
            raise  # the set --force was to replace is back in place, as it was
        _take_away_unused(out, stop_at=made)
        raise


def _take_away_unused(out: Path, stop_at: Path | None) -> None:
    """If the command kept no run in ``out``, remove the log and trajectories folder preparing it
    made (a failed start's log holds only its start-up lines; its error is on stderr), then the
    folders it made, up to ``stop_at``, that are empty now; anything else (the user's own files) stays."""
    log_file, trajectories = out / "neucf.log", out / "trajectories"
    with contextlib.suppress(OSError):
        if (out / "results.json").is_file() or (trajectories.is_dir() and any(trajectories.iterdir())):
            return  # a run was kept: keep it all
        log_file.unlink(missing_ok=True)
        if trajectories.is_dir():
            trajectories.rmdir()
        folder = out
        while folder != stop_at and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # the folders this command made, from the run's own up
            folder = folder.parent


def interrupted(out: Path | None, results: str) -> CliError:
    """The error a Ctrl-C ends a command with: where its completed runs are (``results`` is the
    file they are kept in), or that none had completed."""
    done = out is not None and (out / results).is_file()
    return CliError("interrupted: " + (f"the completed runs are kept in {out}" if done else "no run had completed"),
                    130)


def check_world_arguments(args) -> "ArmUrl | None":
    """Bad input about where to run fails here, before a command opens or writes anything: with an
    arm, its URL, the camera and calibration it needs, the calibration file read and the camera
    URL's form checked (the arm and the camera are not opened). Returns the arm's parsed URL."""
    if not args.arm:
        return None
    from ..arm import check_arm_url
    from ..camera.calibration import load_calibration
    from ..camera.sources import source_factory

    url = check_arm_url(args.arm)
    if not (args.camera and args.calib):
        raise CliError("with an arm, also give --camera SOURCE and --calib FILE (or camera/calib in neucf.yaml)", 2)
    load_calibration(args.calib)
    source_factory(args.camera)
    return url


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
        url = check_world_arguments(args)  # bad input fails here, before anything opens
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
