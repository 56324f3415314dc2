"""Conformance with Kinova's official Python client (kortex_api 2.6) and its unchanged examples.

Skipped unless KORTEX_API_PATH names the folder that contains ``kortex_api/``. The client needs
protobuf 3.20 and ``deprecated``, so it runs in a subprocess under KORTEX_API_PYTHON (default: a
``kortex-venv`` beside KORTEX_API_PATH, else this interpreter, if the client imports there).
KORTEX_EXAMPLES is Kinova's ``api_python/examples`` folder (default: ``kortex_examples`` or
``api_python/examples`` beside KORTEX_API_PATH).

Each example runs against a fresh emulator of its own in this process, in real time on free
loopback ports; the examples hard-code TCP 10000 and UDP 10001, which ``kortex_bootstrap.py``
redirects. The motion and gripper examples take as long as their motions on the arm (about 3
minutes one after another), and mostly wait: they run four at a time, the longest first. 107
reads keys from a terminal: it runs under a pseudo-terminal that types them.
"""
from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np
import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from kortex_emulator.services.base_service import DEFAULT_ACTIONS, signed180

HERE = Path(__file__).resolve().parent
BOOTSTRAP = HERE / "kortex_bootstrap.py"
SESSION_PROBE = HERE / "official_session_probe.py"

pytestmark = pytest.mark.official_client

# Errors.proto values (the official client reports plain ints)
ERROR_PROTOCOL_SERVER = 1
INVALID_PASSWORD = 15
USER_NOT_FOUND = 16

CONCURRENT_EXAMPLES = 4  # examples running at once, each on its own emulator


@dataclass(frozen=True)
class Official:
    api_path: Path
    python: str
    examples: Path

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(self.api_path), env.get("PYTHONPATH", "")) if p)
        env["PYTHONUNBUFFERED"] = "1"
        return env


def _client_imports(python: str, env: dict[str, str]) -> bool:
    probe = "import kortex_api.RouterClient, kortex_api.autogen.client_stubs.BaseClientRpc, deprecated"
    try:
        return subprocess.run([python, "-c", probe], env=env, capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def locate_official() -> Official | str:
    """The official client, its Python and the examples, or the reason they are not usable."""
    api = os.environ.get("KORTEX_API_PATH")
    if not api:
        return "KORTEX_API_PATH is not set (folder containing kortex_api/)"
    api_path = Path(api).resolve()
    if not (api_path / "kortex_api").is_dir():
        return f"KORTEX_API_PATH={api}: no kortex_api/ folder inside"
    near = api_path.parent
    examples_env = os.environ.get("KORTEX_EXAMPLES")
    example_dirs = [Path(examples_env)] if examples_env else [
        near / "kortex_examples", near / "api_python" / "examples", near / "examples"]
    examples = next((d.resolve() for d in example_dirs if (d / "utilities.py").is_file()), None)
    if examples is None:
        return f"no Kortex examples folder (with utilities.py) among {[str(d) for d in example_dirs]}; set KORTEX_EXAMPLES"
    python_env = os.environ.get("KORTEX_API_PYTHON")
    pythons = [python_env] if python_env else [str(near / "kortex-venv" / "bin" / "python"), sys.executable]
    for python in pythons:
        candidate = Official(api_path, python, examples)
        if Path(python).exists() and _client_imports(python, candidate.env()):
            return candidate
    return f"the official client does not import under {pythons}; set KORTEX_API_PYTHON (protobuf 3.20 + deprecated)"


@pytest.fixture(scope="module")
def official() -> Official:
    found = locate_official()
    if isinstance(found, str):
        pytest.skip(found)
    return found


def start_emulator() -> tuple[Emulator, list[str]]:
    """A fresh real-time emulator on free loopback ports, and the list it will fill with the reason
    for every session it closes."""
    emu = Emulator(loopback_config(lockstep=False, port=0, udp_port=0, scene_port=None)).start()
    closed: list[str] = []
    notify = emu.core.sessions.on_session_closed
    emu.core.sessions.on_session_closed = lambda session, why: (closed.append(why), notify(session, why))
    return emu, closed


@pytest.fixture
def emulator() -> Iterator[tuple[Emulator, list[str]]]:
    emu, closed = start_emulator()
    try:
        yield emu, closed
    finally:
        emu.stop()


def run_official(official: Official, args: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    """Run a script under the official Python; on timeout kill it and fail with what it printed."""
    proc = subprocess.Popen([official.python, *args], env=official.env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"{args[-1]} did not finish in {timeout_s:.0f} s\n--- stdout\n{out}\n--- stderr\n{err}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


# ------------------------------------------------------------- final-state checks (emulator side)
def _settled(emu: Emulator, wait_s: float = 2.0) -> None:
    """The arm is at rest (a Stop sent just before the client left may still be decelerating)."""
    deadline = time.monotonic() + wait_s
    while emu.core.arm.busy and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not emu.core.arm.busy, "the arm is still moving after the example ended"


def _joints(emu: Emulator) -> np.ndarray:
    with emu.core.lock:
        return signed180(emu.core.arm.joint_positions_deg())


def _tool_pose(emu: Emulator) -> np.ndarray:
    with emu.core.lock:
        return np.asarray(emu.core.arm.tool_pose(), dtype=float)


def _at_joints(target_deg) -> Callable[[Emulator], None]:
    def check(emu: Emulator) -> None:
        _settled(emu)
        err = np.abs(signed180(_joints(emu) - np.asarray(target_deg, dtype=float)))
        assert err.max() < 1.0, f"joints {np.round(_joints(emu), 2)} deg, expected {target_deg}"

    return check


def _at_position(xyz_m) -> Callable[[Emulator], None]:
    def check(emu: Emulator) -> None:
        _settled(emu)
        pos = _tool_pose(emu)[:3]
        assert np.linalg.norm(pos - np.asarray(xyz_m)) < 0.005, f"tool at {np.round(pos, 4)} m, expected {xyz_m}"

    return check


HOME_DEG = next(angles for name, angles in DEFAULT_ACTIONS.values() if name == "Home")


def _moved_away_from_home(emu: Emulator) -> None:
    """03-twist_command: Home, then 5 s of 3 cm/s along tool y: the tool ends well away from Home."""
    _settled(emu)
    with emu.core.lock:
        home_deg = next(angles for name, angles in DEFAULT_ACTIONS.values() if name == "Home")
        home = np.asarray(emu.core.arm.forward_kinematics(signed180(np.asarray(home_deg, dtype=float))))
    moved = float(np.linalg.norm(_tool_pose(emu)[:3] - home[:3]))
    assert 0.08 < moved < 0.25, f"the twist moved the tool {moved:.3f} m from Home (expected about 0.15 m)"


def _zone_never_entered(emu: Emulator) -> None:
    """100/02 (written for the Gen3's longer reach): the 5 cm/s twist toward the zone (x from 0.725 m)
    ends at the Gen3-lite's workspace boundary first, so the tool never enters the zone (our own tests
    drive into zones); the example deleted its zone and went back Home."""
    assert not [e for e in emu.core.protection_zones.history if e[1] == "ENTERED"]
    assert emu.core.arm.zone_guard.zones == {}
    _at_joints(HOME_DEG)(emu)


@dataclass(frozen=True)
class Example:
    path: str
    timeout_s: float
    expect: tuple[str, ...]  # lines the example prints only when each step worked
    motion: bool = False  # uses the action-wait idiom: ACTION_ABORT would also "succeed"
    final: Optional[Callable[[Emulator], None]] = field(default=None, compare=False)
    connects: bool = True  # False: the example only builds messages (no session to close)
    once: tuple[str, ...] = ()  # lines that must be printed exactly once

    @property
    def id(self) -> str:
        return self.path.split("/")[0].split("-")[0] + "/" + Path(self.path).stem


EXAMPLES = [
    Example("000-Getting_Started/01-api_creation.py", 30, ("Session created", "device_type: BASE",
                                                          "active_state: ARMSTATE_SERVOING_READY")),
    Example("000-Getting_Started/02-protobuf_object_manipulation.py", 30,
            ("Sequence ID with index : 10", "Sequence ID with object iterator : 20"), connects=False),
    Example("000-Getting_Started/03-api_mechanism.py", 30, ("Action name: Home", "Action type: REACH_JOINT_ANGLES")),
    Example("000-Getting_Started/05-notification.py", 40,
            ('"event": "CONFIGURATION_CREATED"', '"userProfileHandle": {', "User jcash created",
             "Deleting previously created user profile (jcash)"),
            final=lambda emu: _only_admin(emu), once=("* Callback function called *",)),
    Example("000-Getting_Started/04-error_management.py", 30,  # an empty FullUserProfile: USERNAME_EMPTY
            ("Caught expected error", "Error_code:3 , Sub_error_code:105")),
    Example("100-Overview/01-devices_routing.py", 30, ("-- BASE: id = 1 --", "SMALL_ACTUATOR", "macAddress: ",
                                                       "-- INTERCONNECT: id = 8 --")),
    Example("111-kinematics/01-compute-kinematics.py", 30, ("Pose calculated", "Computing Inverse Kinematics")),
    Example("100-Overview/02-protection_zones_configuration.py", 90,
            ("Cartesian movement completed", "Moving towards the protection zone for 4 seconds...",
             "Stopping the robot..."), True, _zone_never_entered),
    Example("102-Movement_high_level/01-move_angular_and_cartesian.py", 60,
            ("Safe position reached", "Cartesian movement completed", "Angular movement completed"), True,
            _at_joints([0.0] * 6)),
    Example("102-Movement_high_level/02-sequence.py", 60,
            ("Sequence task 0 completed", "Sequence task 1 completed", "Sequence completed."), True,
            _at_joints([0.0] * 6)),
    Example("102-Movement_high_level/03-twist_command.py", 60, ("Safe position reached", "Stopping the robot"),
            True, _moved_away_from_home),
    Example("102-Movement_high_level/04-send_joint_speeds.py", 60, ("Joint angles reached", "Stopping the robot"),
            True, lambda emu: _settled(emu)),
    Example("110-Waypoints/01-send_angular_wapoint_trajectory.py", 120,
            ("Safe position reached", "Angular movement completed"), True,
            _at_joints([42.0, 334.0, 79.0, 241.0, 305.0, 56.0])),
    Example("106-Gripper_command/01-gripper_command.py", 120,
            ("Going to position 0.90", "Current position is : 0.0", "Current speed is : 0.0"), False,
            lambda emu: _gripper_at(emu, 1.0)),
    Example("110-Waypoints/02-send_cartesian_waypoint_trajectory.py", 90,
            ("Safe position reached", "Cartesian trajectory with no optimization completed",
             "Cartesian trajectory with optimization completed"), True, _at_position([0.350, 0.050, 0.300])),
]


def _only_admin(emu: Emulator) -> None:
    assert [p.username for p in emu.core.users.profiles()] == ["admin"]  # jcash created, then deleted


def _gripper_at(emu: Emulator, position: float) -> None:
    state = emu.core.gripper.state(emu.core.arm.time)
    assert not state.moving and abs(state.position - position) <= 0.01, state


@dataclass
class ExampleRun:
    """What one example did against its own emulator (the checks that need the emulator ran at once)."""

    result: subprocess.CompletedProcess
    closed: list[str]  # the reasons the emulator gave for every session it closed
    sessions_left: int
    timed_out: bool = False  # killed at the example's timeout
    final_error: Optional[str] = None  # the final-state check's failure


def _run_example(official: Official, example: Example, live: list[subprocess.Popen]) -> ExampleRun:
    """Run one example to its end on a fresh real-time emulator of its own, then check that emulator."""
    emu, closed = start_emulator()
    try:
        args = [str(BOOTSTRAP), str(emu.port), str(official.examples / example.path), "--ip", "127.0.0.1"]
        proc = subprocess.Popen([official.python, *args], env=official.env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        live.append(proc)
        try:
            out, err = proc.communicate(timeout=example.timeout_s)
            timed_out = False
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            timed_out = True
        run = ExampleRun(subprocess.CompletedProcess(args, proc.returncode, out, err), closed,
                         len(emu.core.sessions.sessions()), timed_out)
        if example.final is not None and proc.returncode == 0:
            try:
                example.final(emu)
            except AssertionError as exc:
                run.final_error = str(exc)
        return run
    finally:
        emu.stop()


@pytest.fixture(scope="module")
def example_runs(official: Official, request) -> Iterator[dict[str, "Future[ExampleRun]"]]:
    """The selected examples at once, a few at a time (their motions take real time; the CPU is
    mostly idle), the longest first; each test then waits for its own. Whatever still runs when the
    module ends (an interrupted session) is killed."""
    selected = {item.callspec.params["example"].id for item in request.session.items
                if getattr(item, "originalname", "") == "test_official_example" and hasattr(item, "callspec")}
    chosen = [e for e in EXAMPLES if e.id in selected and (official.examples / e.path).is_file()]
    pool = ThreadPoolExecutor(max_workers=CONCURRENT_EXAMPLES, thread_name_prefix="official-example")
    live: list[subprocess.Popen] = []
    runs = {e.id: pool.submit(_run_example, official, e, live) for e in sorted(chosen, key=lambda e: -e.timeout_s)}
    try:
        yield runs
    finally:
        for future in runs.values():
            future.cancel()
        for proc in live:
            if proc.poll() is None:
                proc.kill()
        pool.shutdown(wait=True)


@pytest.mark.parametrize("example", [pytest.param(e, id=e.id, marks=[pytest.mark.slow] if e.timeout_s > 30 else [])
                                     for e in EXAMPLES])
def test_official_example(official: Official, example_runs, example: Example) -> None:
    if example.id not in example_runs:
        pytest.skip(f"{official.examples / example.path} is not in KORTEX_EXAMPLES")
    run = example_runs[example.id].result()
    result = run.result
    report = f"\n--- stdout\n{result.stdout[-4000:]}\n--- stderr\n{result.stderr[-4000:]}"
    assert not run.timed_out, f"{example.path} did not finish in {example.timeout_s:.0f} s{report}"
    assert result.returncode == 0, f"{example.path} exited with {result.returncode}{report}"
    for line in example.expect:
        assert line in result.stdout, f"{example.path} did not print {line!r}{report}"
    for line in example.once:  # e.g. 000/05: no notification after Unsubscribe
        assert result.stdout.count(line) == 1, f"{example.path} printed {line!r} {result.stdout.count(line)} times{report}"
    if example.motion:
        assert "ACTION_ABORT" not in result.stdout, f"a motion was aborted{report}"
        assert "ACTION_END" in result.stdout, report
    _check_clean_exit(result, run.closed, run.sessions_left, report, example.connects)
    assert run.final_error is None, f"final state: {run.final_error}{report}"


def _check_clean_exit(result, closed: list[str], sessions_left: int, report: str, connects: bool = True) -> None:
    # the client's keep-alive thread prints this when no response came for session_inactivity_timeout
    assert "Connection timeout detected" not in result.stderr, report
    if connects:  # every connecting example ends with CloseSession; the emulator must have honoured it
        assert "closed by the client" in closed, f"sessions closed: {closed}{report}"
    assert sessions_left == 0, report


class Terminal:
    """An official-client script under a pseudo-terminal: read what it prints, type keys into it."""

    def __init__(self, official: Official, args: list[str]) -> None:
        master, slave = pty.openpty()
        self.master, self.out = master, b""
        self.proc = subprocess.Popen([official.python, *args], env=official.env(), stdin=slave, stdout=slave,
                                     stderr=subprocess.PIPE, close_fds=True)
        os.close(slave)

    def _read(self, wait_s: float) -> None:
        ready, _, _ = select.select([self.master], [], [], wait_s)
        if ready:
            try:
                self.out += os.read(self.master, 65536)
            except OSError:  # the script has exited and closed the terminal
                time.sleep(wait_s)

    def expect(self, text: str, count: int = 1, timeout_s: float = 30.0) -> None:
        """Wait until ``text`` has been printed ``count`` times in all."""
        deadline = time.monotonic() + timeout_s
        while self.out.decode(errors="replace").count(text) < count:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.kill()
                pytest.fail(f"never printed {text!r} ({count}x)\n--- terminal\n{self.text}\n--- stderr\n"
                            f"{self.proc.stderr.read().decode(errors='replace')}")
            self._read(0.05)

    def type(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def finish(self, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
        deadline = time.monotonic() + timeout_s
        while self.proc.poll() is None and time.monotonic() < deadline:
            self._read(0.05)
        if self.proc.poll() is None:
            self.kill()
            pytest.fail(f"did not exit\n--- terminal\n{self.text}")
        self._read(0.05)
        err = self.proc.stderr.read().decode(errors="replace")
        os.close(self.master)
        return subprocess.CompletedProcess(self.proc.args, self.proc.returncode, self.text, err)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    @property
    def text(self) -> str:
        return self.out.decode(errors="replace")


@pytest.mark.slow
def test_official_gripper_low_level_example_under_a_terminal(official: Official, emulator) -> None:
    """107: keys '3' then '0' send the gripper to 40 % then 10 % through BaseCyclic over UDP; ESC quits."""
    emulator, closed = emulator
    script = official.examples / "107-Gripper_low_level_command/01-gripper_low_level_command.py"
    if not script.is_file():
        pytest.skip(f"{script} is not in KORTEX_EXAMPLES")
    term = Terminal(official, [str(BOOTSTRAP), f"{emulator.port},{emulator.udp_port}", str(script), "--ip",
                               "127.0.0.1"])
    try:
        term.expect("Press keys '0' to '9'")
        for key, percent, n in ((b"3", 40.0, 1), (b"0", 10.0, 2)):
            term.type(key)
            term.expect(f"Going to position {int(percent)}")
            term.expect("Target reached", count=n)
            _gripper_at_percent(emulator, percent)
        term.type(b"\x1b")
        result = term.finish()
    finally:
        term.kill()
    report = f"\n--- terminal\n{result.stdout[-4000:]}\n--- stderr\n{result.stderr[-4000:]}"
    assert result.returncode == 0, report
    assert "Error in refresh" not in result.stdout, report
    _check_clean_exit(result, closed, len(emulator.core.sessions.sessions()), report)
    assert emulator.core.servoing_mode == 2, "Cleanup() should have restored SINGLE_LEVEL_SERVOING"


def _gripper_at_percent(emu: Emulator, percent: float) -> None:
    # the example stops its proportional loop within 1.5 % of the target
    position = 100.0 * emu.core.gripper.state(emu.core.arm.time).position
    assert abs(position - percent) <= 1.6, f"gripper at {position:.2f} %, expected {percent} %"


def test_official_client_session(official: Official, emulator) -> None:
    emulator, closed = emulator
    result = run_official(official, [str(SESSION_PROBE), str(emulator.port)], 30)
    assert result.returncode == 0, f"--- stdout\n{result.stdout}\n--- stderr\n{result.stderr}"
    out = json.loads(result.stdout.strip().splitlines()[-1])
    good = out["good"]
    assert good["arm_state"] == "ARMSTATE_SERVOING_READY"
    assert good["connections"] == 1
    # 0.8 s idle with a 150 ms keep-alive interval: several KeepAlives, each answered within 120 ms
    assert good["keep_alive_ok"] >= 3 and good["keep_alive_timeout"] == 0, good
    assert "closed by the client" in closed, closed
    assert out["wrong_password"] == {"raised": "KServerException", "code": ERROR_PROTOCOL_SERVER,
                                     "sub_code": INVALID_PASSWORD}
    assert out["unknown_user"] == {"raised": "KServerException", "code": ERROR_PROTOCOL_SERVER,
                                   "sub_code": USER_NOT_FOUND}
    assert emulator.core.sessions.sessions() == []
