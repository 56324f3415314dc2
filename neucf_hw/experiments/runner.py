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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Optional

from ..arm import ArmTimeoutError
from ..control import EndEffectorState, Pace, Phase, TERMINAL_PHASES, make_controller
from ..neucf import NeuCFParams
from .beacon_view import BeaconView
from .event_check import EventCheck
from .records import ResultsStore, Trajectory, TrialResult, record_of
from .scenarios import Scenario, Setup
from .script import EventScript, apply_to_layout, scene_id_near
from .world import World

if TYPE_CHECKING:  # the live view's hooks (neucf_hw/view); None: nobody watches
    from ..view.observer import RunObserver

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
    if math.dist(arm.position_cm(), (x, y)) < 1e-3:  # not even started: a clock that does not run
        raise RuntimeError(f"the arm did not move toward the start point {start_cm} in {timeout_s:g} s: is it an "
                           f"emulator started with --lockstep? The lab path runs in real time: start it without")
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
    command: str = "position"
    onset: Optional[float] = None
    target_cm: Optional[tuple[float, float]] = None
    hand_cm: Optional[tuple[float, float]] = None  # the last measured tool position
    reached_id: Optional[int] = None
    stopped: bool = False
    events: EventCheck = field(default_factory=EventCheck)  # did the camera show the scripted scene?


def _play(world: World, script: EventScript, st: _LoopState, t0: float) -> None:
    """The events due, played; each goes to the event check with the scene it changes."""
    layout = script.layout
    for e in script.play(world, world.now() - t0, st.onset, st.target_cm, st.hand_cm):
        st.events.fired(e, layout, world.now() - t0)
        layout = apply_to_layout(layout, e)


def _camera_states(world: World, st: _LoopState, now: float) -> list:
    """The camera's beacon states, also shown to the event check (``now``: trial time)."""
    states = world.beacons()
    missed = st.events.observe(states, world.now(), now)
    if missed:
        log.warning("%s: this trial will be left out of the tables", missed)
    return states


def _control_step(world: World, ctrl, script: EventScript, view: BeaconView, base_cm, t0: float,
                  traj: Trajectory, st: _LoopState, observer: Optional["RunObserver"] = None):
    """One control period: events due, feedback, camera, controller, command. Returns (phase, speed, now)."""
    arm = world.arm
    _play(world, script, st, t0)
    fb = arm.feedback()
    st.hand_cm = fb.position_cm
    now = world.now() - t0
    beacons = view(_camera_states(world, st, now), world.now(), (base_cm, fb.position_cm))
    for b in beacons:  # the expected outcome of what the camera sees, from the scene script
        value = script.outcome_near(b.table_cm)
        if value is not None:
            ctrl.set_expected_outcome(b.id, value)
    out = ctrl.step(beacons, EndEffectorState(fb.position_cm, fb.velocity_cm_s), now)
    if out.target_cm is not None:
        st.target_cm = out.target_cm
    if st.command == "position":  # the reference positions for the arm to track (the paper's path)
        sent = arm.track(*out.reference_cm, *(out.reference_velocity_cm_s or (0.0, 0.0)), measured_cm=fb.position_cm)
    else:
        sent = arm.set_velocity(*out.velocity_cm_s)
    traj.add(now, fb.position_cm, fb.velocity_cm_s, sent, out.phase.value, out.activity, out.target_cm)
    if observer is not None:
        observer.step(now, beacons, out, out.phase.value)
    if st.onset is None and (out.phase is Phase.MOVING or fb.speed_cm_s > 1.0):
        st.onset = now
    if out.phase in TERMINAL_PHASES:
        st.reached_id = scene_id_near(script.layout, out.target_cm) if out.phase is Phase.REACHED else None
        st.stopped = out.phase is Phase.STOPPED
    return out.phase, fb.speed_cm_s, now


def run_trial(world: World, scenario: Scenario, setup: Setup, repeat: int, controller: str, seed: int = 0,
              duration_s: Optional[float] = None, neucf_params: Optional[NeuCFParams] = None,
              pace: Optional[Pace] = None, observer: Optional["RunObserver"] = None, note: str = "") -> TrialResult:
    """One trial; ``pace`` (or just ``duration_s``) is the context a controller takes its pace and
    command path from (default: the position path); ``note`` is said of it to a lab's operator."""
    wall0 = time.perf_counter()
    arm = world.arm
    world.reset(f"{scenario.name}/{setup.name} r{repeat} {controller}{note}")
    arm.stop()
    go_to_start(world, setup.start_cm)
    pace = pace or Pace(duration_s)
    ctrl = make_controller(controller, seed, pace, neucf_params)
    base_cm = arm.table.to_table(0.0, 0.0)  # where the arm's silhouette starts in the camera's view
    script, view, settle = EventScript(setup.events, setup.start_cm), BeaconView(), SettleDetector()
    traj, st = Trajectory(), _LoopState(command=pace.command)
    if observer is not None:
        observer.trial_started(scenario, setup, repeat, controller, ctrl, traj)
    t0 = world.now()
    try:
        while world.now() - t0 <= setup.time_limit_s + 1e-9:
            phase, speed, now = _control_step(world, ctrl, script, view, base_cm, t0, traj, st, observer)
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
                       placed, script.removed, st.events.finish())


@dataclass
class ExperimentPlan:
    scenarios: list[Scenario]
    repeats: int = 3
    controllers: tuple[str, ...] = ("neucf", "polynomial")  # the first sets the pace
    setups: Optional[set[str]] = None  # None: all
    command: str = "position"  # how commands reach the arm: "position" (the paper's) or "twist"

    def trials(self) -> int:
        return len(self.cells()) * len(self.controllers)

    @property
    def paced(self) -> bool:
        """Whether other controllers follow the first, which then sets their pace (``run_cell``)."""
        return len(self.controllers) > 1

    def cell_trials(self, setup: Setup) -> int:
        """The trials one cell of ``setup`` runs: every controller, and the pace setter's unrecorded
        single reach where the setup has cues and others take its pace (``run_cell``)."""
        return len(self.controllers) + (1 if setup.has_cues and self.paced else 0)

    def cells(self) -> list[tuple[Scenario, Setup, int]]:
        """(scenario, setup, repeat) in the order they run."""
        return [(sc, su, r) for sc in self.scenarios for su in sc.setups
                if self.setups is None or su.name in self.setups for r in range(1, self.repeats + 1)]


def trial_seed(scenario: Scenario, setup: Setup, repeat: int) -> int:
    return 1000 * repeat + zlib.crc32(f"{scenario.name}/{setup.name}".encode()) % 997


def _single_reach_time(world: World, scenario: Scenario, setup: Setup, repeat: int, controller: str, seed: int,
                       command: str, neucf_params: Optional[NeuCFParams],
                       observer: Optional["RunObserver"] = None) -> Optional[float]:
    """The pace setter's operating time for the same setup's opening scene alone (not recorded):
    the single reach that paces the others' first leg (and, in a stop setup, their whole reach, so
    both plan the same reach at the same pace and differ only in how they react to the stop)."""
    return run_trial(world, scenario, setup.without_cues(), repeat, controller, seed=seed,
                     neucf_params=neucf_params, pace=Pace(command=command), observer=observer,
                     note=" without its cues, to set the others' pace (not recorded)").operating_time_s


def run_cell(world: World, plan: ExperimentPlan, scenario: Scenario, setup: Setup, repeat: int,
             on_result: Callable[[TrialResult], None], neucf_params: Optional[NeuCFParams] = None,
             observer: Optional["RunObserver"] = None) -> None:
    """Every controller of the plan on one (scenario, setup, repeat); the first sets the pace."""
    seed = trial_seed(scenario, setup, repeat)
    pace = Pace(command=plan.command)
    for i, controller in enumerate(plan.controllers):
        result = run_trial(world, scenario, setup, repeat, controller, seed=seed, neucf_params=neucf_params,
                           pace=pace, observer=observer)
        if i == 0 and plan.paced:  # the pace for the others (none follow: no single reach)
            total = result.operating_time_s
            single = (_single_reach_time(world, scenario, setup, repeat, controller, seed, plan.command, neucf_params,
                                         observer) if setup.has_cues else total) or total
            pace = Pace(single if setup.expected.stop else total, first_leg_s=single, command=plan.command)
        on_result(result)


def run_experiments(world: World, plan: ExperimentPlan, out_dir: Path,
                    progress: Optional[Callable[[str], None]] = None,
                    neucf_params: Optional[NeuCFParams] = None, plots: str = "examples",
                    observer: Optional["RunObserver"] = None) -> list[dict]:
    """Run the plan; each finished run is kept at once in ``out_dir`` (records.ResultsStore); the
    tables and plots are written at the end, or from what was kept when interrupted."""
    store = ResultsStore(out_dir)

    def keep(result: TrialResult) -> None:
        record = store.add(result)
        if observer is not None:
            observer.run_recorded(record)
        if progress:
            progress(f"{result.scenario}/{result.setup} r{result.repeat} {result.controller}")

    try:
        for scenario, setup, repeat in plan.cells():
            run_cell(world, plan, scenario, setup, repeat, keep, neucf_params, observer)
    finally:
        if store.records:
            store.finish(plots)
    return store.records
