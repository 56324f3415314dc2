"""The experiment runner: scenarios x setups x repeats x controllers, through the full stack.

Per trial: clear the scene, bring the tool to the start point, then every control period
(25 ms, the arm's 40 Hz high-level rate) play the scripted beacon events that are due
(``EventScript``), take the camera's beacon states (``BeaconView``), step the controller with
the measured end-effector state and send its planar velocity through the driver. The trial ends
when the controller has reached or stopped and the tool has settled after the last scripted
event (``SettleDetector``), or at the scenario's time limit (36 s). Trial time is the world's
clock (the emulator's in lockstep, the monotonic clock in a lab).

Choices (README, "Experiments"): both controllers see only beacons the camera has seen within
the last ``stale_s`` = 0.25 s, or that the arm itself hides from the camera; the tracker's own
"disappeared" state follows the paper (3 s). Controllers come from the registry in
``neucf_hw.control``; the first controller of a plan sets the pace: the others run in its
operating time (movement onset to end) in the same setup and repeat (in a stop setup, that of the
same reach without the stop beacon).
"""
from __future__ import annotations

import logging
import math
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from ..arm import ArmTimeoutError
from ..beacons import BeaconKind
from ..control import EndEffectorState, Pace, Phase, TERMINAL_PHASES, make_controller
from ..neucf import NeuCFParams
from .beacon_view import BeaconView
from .records import ResultsStore, Trajectory, TrialResult, record_of
from .scenarios import Expected, Scenario, Setup
from .script import EventScript, scene_id_near
from .world import World

log = logging.getLogger(__name__)

CONTROL_PERIOD_S = 0.025
SETTLE_SPEED_CM_S = 0.3
SETTLE_TIME_S = 0.4
START_SPEED_CM_S = 15.0

__all__ = ["CONTROL_PERIOD_S", "ExperimentPlan", "SettleDetector", "TrialResult", "go_to_start",
           "record_of", "run_experiments", "run_trial"]


def go_to_start(world: World, start_cm: tuple[float, float], timeout_s: float = 30.0) -> None:
    """Bring the tool to the start point and wait (advancing a lockstep clock) until it is there.

    The first time, a straight Cartesian reach; its joint angles are then remembered and later
    returns are joint-space moves (the start sits near the folded-elbow edge of the workspace,
    where a straight line back from some targets would cross a joint limit)."""
    arm = world.arm
    x, y = arm.position_cm()
    cache = getattr(world, "start_joints", {})
    if math.hypot(x - start_cm[0], y - start_cm[1]) < 0.05:
        cache.setdefault(tuple(start_cm), arm.joint_angles())
        world.start_joints = cache
        return
    joints = cache.get(tuple(start_cm))
    if joints is not None:
        arm.move_joints(joints, speed_deg_s=30.0, wait=False)
    else:
        arm.move_to(*start_cm, speed_cm_s=START_SPEED_CM_S, wait=False)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        world.wait(0.05)
        try:  # no wait: a lockstep world's wait() returns with what the arm reported during it
            result = arm.wait_motion(timeout_s=0.0)
        except ArmTimeoutError:
            continue
        if not result.ok:
            raise RuntimeError(f"could not reach the start point {start_cm}: {result.abort_reason}")
        world.wait(0.2)
        return
    raise RuntimeError(f"the arm did not reach the start point {start_cm} within {timeout_s} s")


class SettleDetector:
    """When a trial is over: the controller reached or stopped (a target that then leaves the
    camera's view does not undo that), the tool is at rest for ``hold_s``, every scripted event has
    fired and the camera has had time to show the last one."""

    def __init__(self, speed_cm_s: float = SETTLE_SPEED_CM_S, hold_s: float = SETTLE_TIME_S,
                 view_s: float = BeaconView().stale_s) -> None:
        self.speed_cm_s, self.hold_s, self.view_s = speed_cm_s, hold_s, view_s
        self.terminal: Optional[Phase] = None
        self.end: Optional[float] = None  # when the tool first came to rest in the terminal phase
        self._since: Optional[float] = None

    def update(self, phase: Phase, speed_cm_s: float, now: float, script: EventScript) -> bool:
        """Feed one control period; True when the trial is over."""
        if phase in TERMINAL_PHASES:
            self.terminal = phase
        elif phase is Phase.WAITING and self.terminal is not None:
            phase = self.terminal  # the beacon went out of view after the reach ended
        if phase not in TERMINAL_PHASES:
            self._since, self.end = None, None
            return False
        if speed_cm_s >= self.speed_cm_s:
            self._since = None
            return False
        self._since = now if self._since is None else self._since
        self.end = now if self.end is None else self.end
        shown = now >= script.last_cue + self.view_s - 1e-9  # the camera has had time to show the last cue
        return script.done and shown and now - self._since >= self.hold_s


@dataclass
class _LoopState:
    onset: Optional[float] = None
    target_cm: Optional[tuple[float, float]] = None
    reached_id: Optional[int] = None
    stopped: bool = False


def _control_step(world: World, ctrl, script: EventScript, view: BeaconView, base_cm, t0: float,
                  traj: Trajectory, st: _LoopState):
    """One control period: events due, feedback, camera, controller, command. Returns (phase, speed, now)."""
    arm = world.arm
    script.play(world, world.now() - t0, st.onset, st.target_cm)
    fb = arm.feedback()
    now = world.now() - t0
    beacons = view(world.beacons(), world.now(), (base_cm, fb.position_cm))
    for b in beacons:  # the expected outcome of what the camera sees, from the scene script
        value = script.outcome_near(b.table_cm)
        if value is not None:
            ctrl.set_expected_outcome(b.id, value)
    out = ctrl.step(beacons, EndEffectorState(fb.position_cm, fb.velocity_cm_s), now)
    if out.target_cm is not None:
        st.target_cm = out.target_cm
    sent = arm.set_velocity(*out.velocity_cm_s)
    traj.add(now, fb.position_cm, fb.velocity_cm_s, sent, out.phase.value, out.activity, out.target_cm)
    if st.onset is None and (out.phase is Phase.MOVING or fb.speed_cm_s > 1.0):
        st.onset = now
    if out.phase in TERMINAL_PHASES:
        st.reached_id = scene_id_near(script.layout, out.target_cm) if out.phase is Phase.REACHED else None
        st.stopped = out.phase is Phase.STOPPED
    return out.phase, fb.speed_cm_s, now


def run_trial(world: World, scenario: Scenario, setup: Setup, repeat: int, controller: str, seed: int = 0,
              duration_s: Optional[float] = None, neucf_params: Optional[NeuCFParams] = None) -> TrialResult:
    wall0 = time.perf_counter()
    arm = world.arm
    world.reset()
    arm.stop()
    go_to_start(world, setup.start_cm)
    ctrl = make_controller(controller, seed, Pace(duration_s), neucf_params)
    base_cm = arm.table.to_table(0.0, 0.0)  # where the arm's silhouette starts in the camera's view
    script, view, settle = EventScript(setup.events), BeaconView(), SettleDetector()
    traj, st = Trajectory(), _LoopState()
    t0 = world.now()
    try:
        while world.now() - t0 <= setup.time_limit_s + 1e-9:
            phase, speed, now = _control_step(world, ctrl, script, view, base_cm, t0, traj, st)
            if settle.update(phase, speed, now, script):
                break
            world.wait(CONTROL_PERIOD_S)
    finally:
        arm.stop()  # whatever ended the loop (an error, Ctrl-C), the arm is left at rest
    target_cm = None if st.stopped else script.position_of(st.reached_id)
    first_place = next((e.t for e in setup.events if e.action == "place"), 0.0)
    placed = [(e.kind.value, e.position_cm, f"#{e.id}") for e in setup.events if e.action == "place"]
    return TrialResult(scenario.name, setup.name, repeat, controller, traj, target_cm, st.stopped, st.onset,
                       settle.end, script.cues, first_place, st.reached_id, time.perf_counter() - wall0,
                       placed, script.removed)


@dataclass
class ExperimentPlan:
    scenarios: list[Scenario]
    repeats: int = 3
    controllers: tuple[str, ...] = ("neucf", "polynomial")  # the first sets the pace
    setups: Optional[set[str]] = None  # None: all

    def trials(self) -> int:
        return len(self.cells()) * len(self.controllers)

    def cells(self) -> list[tuple[Scenario, Setup, int]]:
        """(scenario, setup, repeat) in the order they run."""
        return [(sc, su, r) for sc in self.scenarios for su in sc.setups
                if self.setups is None or su.name in self.setups for r in range(1, self.repeats + 1)]


def trial_seed(scenario: Scenario, setup: Setup, repeat: int) -> int:
    return 1000 * repeat + zlib.crc32(f"{scenario.name}/{setup.name}".encode()) % 997


def _pace_without_stop(world: World, scenario: Scenario, setup: Setup, repeat: int, controller: str, seed: int,
                       neucf_params: Optional[NeuCFParams]) -> Optional[float]:
    """The pace setter's operating time for the same reach without the stop beacon (not recorded):
    in a stop setup, the others then plan the same reach at the same pace and differ only in how
    they react to the stop."""
    events = [e for e in setup.events if e.kind is not BeaconKind.STOP]
    probe = Setup(setup.name, events, setup.time_limit_s, Expected(reach_id=None, stop=False), setup.start_cm)
    return run_trial(world, scenario, probe, repeat, controller, seed=seed,
                     neucf_params=neucf_params).operating_time_s


def run_cell(world: World, plan: ExperimentPlan, scenario: Scenario, setup: Setup, repeat: int,
             on_result: Callable[[TrialResult], None], neucf_params: Optional[NeuCFParams] = None) -> None:
    """Every controller of the plan on one (scenario, setup, repeat); the first sets the pace."""
    seed = trial_seed(scenario, setup, repeat)
    pace: Optional[float] = None
    for i, controller in enumerate(plan.controllers):
        result = run_trial(world, scenario, setup, repeat, controller, seed=seed, duration_s=pace,
                           neucf_params=neucf_params)
        if i == 0:
            pace = result.operating_time_s
            if setup.expected.stop:
                pace = _pace_without_stop(world, scenario, setup, repeat, controller, seed, neucf_params) or pace
        on_result(result)


def run_experiments(world: World, plan: ExperimentPlan, out_dir: Path,
                    progress: Optional[Callable[[str], None]] = None,
                    neucf_params: Optional[NeuCFParams] = None, plots: str = "examples") -> list[dict]:
    """Run the plan; each finished run is kept at once in ``out_dir`` (records.ResultsStore); the
    tables and plots are written at the end, or from what was kept when interrupted."""
    store = ResultsStore(out_dir)

    def keep(result: TrialResult) -> None:
        store.add(result)
        if progress:
            progress(f"{result.scenario}/{result.setup} r{result.repeat} {result.controller}")

    try:
        for scenario, setup, repeat in plan.cells():
            run_cell(world, plan, scenario, setup, repeat, keep, neucf_params)
    finally:
        if store.records:
            store.finish(plots)
    return store.records
