"""Every command the README shows, run (issue 11), so the README cannot drift from the code.

The README's ```sh blocks hold its commands. Each is run as shown, in a temporary folder holding a
copy of calib/, against an emulator this test starts on free loopback ports (the README's emulator
addresses, 127.0.0.1:10000 / :10001 / :10010, are rewritten to them), and must exit 0. Commands
that name a lab's own hardware (an arm on the lab network, a V4L2 device) cannot run here: their
arguments are parsed by the real parser instead, which must accept them. The two set-up commands
are the ones `.ci/run` and the tests themselves run; the test checks that `.ci/run` runs the same.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "view"))
from view_rig import NeucfProcess  # noqa: E402

README = REPO / "README.md"
LAB_ONLY = re.compile(r"192\.168\.|/dev/video|--address |ray://")
pytestmark = pytest.mark.slow
# commands another test runs exactly as shown, with checks of what they print (each takes half a minute)
RUN_AS_SHOWN_ELSEWHERE = {"neucf bringup --dry-run": (REPO / "tests" / "cli" / "test_bringup.py", "README_DRY_RUN")}


def readme_commands() -> list[str]:
    """The commands of the README's ```sh blocks, backslash continuations joined."""
    text = README.read_text()
    out: list[str] = []
    for block in re.findall(r"^\s*```sh\n(.*?)^\s*```", text, re.S | re.M):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = line.strip()
            if line and not line.startswith("#"):
                out.append(line)
    return out


def test_readme_has_commands_and_the_two_setup_commands_match_ci() -> None:
    cmds = readme_commands()
    setup = [c for c in cmds if c.startswith("python3 -m venv")]
    assert len(setup) == 2, setup
    ci = (REPO / ".ci" / "run").read_text()
    test_cmd = next(c for c in setup if "pytest" in c)
    for part in test_cmd.split(" && "):
        assert part in ci, f".ci/run does not run {part!r}"
    assert setup[0].endswith(".venv/bin/neucf run")


@pytest.fixture(scope="module")
def emulator():
    """The README's rehearsal emulator: lockstep, its table misplaced as examples/ says, with the
    calibration marker, on free ports."""
    from kortex_emulator.config import EmulatorConfig
    from kortex_emulator.emulator import Emulator, loopback_config

    demo = EmulatorConfig.from_file(REPO / "examples" / "emulator_misplaced_table.yaml")
    emu = Emulator(loopback_config(lockstep=True, marker=demo.marker, table_to_base=demo.table_to_base,
                                   plane_z_m=demo.plane_z_m)).start()
    yield emu
    emu.stop()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("readme")
    shutil.copytree(REPO / "calib", d / "calib")
    shutil.copytree(REPO / "examples", d / "examples")
    return d


def localised(cmd: str, emu) -> str:
    """The README's emulator addresses, pointed at this test's emulator."""
    cmd = cmd.replace("127.0.0.1:10010", f"127.0.0.1:{emu.scene_port}")
    cmd = cmd.replace("@127.0.0.1:10000", f"@127.0.0.1:{emu.port}")
    cmd = re.sub(r"kortex://([^@\s]+)@127\.0\.0\.1(?![:\d])", rf"kortex://\1@127.0.0.1:{emu.port}", cmd)
    return cmd


def argv_of(cmd: str) -> list[str]:
    words = shlex.split(cmd, comments=True)
    assert words, cmd
    return words


def parse_only(words: list[str]) -> None:
    """A lab-only command: the real parser must accept its arguments (nothing is contacted)."""
    from neucf_hw.cli.main import build_parser

    assert words[0] == "neucf", words
    build_parser().parse_args(words[1:])


def env_for(emu) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "NEUCF_SCENE": f"127.0.0.1:{emu.scene_port}"}
    env.pop("NEUCF_ARM_URL", None)
    return env


def run_neucf(words: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "neucf_hw.cli.main", *words[1:]], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)


def run_live(words: list[str], cwd: Path, env: dict[str, str]) -> None:
    """A command that serves until stopped (the live view): it must come up (print the page's
    address), and Ctrl-C must end it cleanly (exit 0 or 130, no traceback)."""
    proc = NeucfProcess([*words[1:], "--view-port", "0"], cwd, env)
    try:
        proc.wait_for(r"view: http://127\.0\.0\.1:\d+/")
        assert proc.proc.poll() is None, "\n".join(proc.stderr)
        code = proc.interrupt(timeout_s=60)
        err = "\n".join(proc.stderr)
        assert code in (0, 130) and "Traceback" not in err, err[-2000:]
    finally:
        proc.close()


def run_server(words: list[str], cwd: Path) -> None:
    import socket
    import time

    def free() -> int:
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()
        return port

    args = list(words[1:])
    for flag in ("--port", "--udp-port", "--scene-port"):  # never the README's fixed ports here
        if flag in args:
            args[args.index(flag) + 1] = str(free())
        else:
            args += [flag, str(free())]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "kortex_emulator", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen = []
        deadline = time.monotonic() + 90
        for line in proc.stdout:  # up when it says so (its SIGTERM handler is in place by then)
            seen.append(line)
            if "Ctrl-C to stop" in line or time.monotonic() > deadline:
                break
        assert proc.poll() is None and any("Ctrl-C to stop" in ln for ln in seen), "".join(seen)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()


COMMANDS = [c for c in readme_commands() if not c.startswith("python3 -m venv")]


@pytest.mark.parametrize("cmd", COMMANDS)
def test_readme_command(cmd: str, emulator, workdir: Path) -> None:
    words = argv_of(localised(cmd, emulator))
    if cmd in RUN_AS_SHOWN_ELSEWHERE:
        path, name = RUN_AS_SHOWN_ELSEWHERE[cmd]
        assert f'{name} = "{cmd}"' in path.read_text(), f"{path.name} no longer runs {cmd!r}"
        return
    if LAB_ONLY.search(cmd):
        parse_only(words)
        return
    if words[0] == "kortex-emulator":
        run_server(words, REPO)
        return
    env = env_for(emulator)
    if words[:2] == ["neucf", "view"] or "--view" in words:
        run_live(words, workdir, env)
        return
    if words[0] == "python":  # a benchmark or tool: it must exist and explain itself
        script = REPO / words[1]
        assert script.is_file(), script
        proc = subprocess.run([sys.executable, str(script), "--help"], cwd=REPO, capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, proc.stderr
        return
    assert words[0] == "neucf", f"README command of an unknown kind: {cmd}"
    proc = run_neucf(words, workdir, env)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
