"""The experiment runner: scenarios x setups x repeats x controllers, through the full stack.

Per trial: clear the scene, bring the tool to the start point, then every control period
(25 ms, the arm's 40 Hz high-level rate) apply the scripted beacon events that are due, take the
camera's beacon states, step the controller with the measured end-effector state and send its
planar velocity through the driver. The trial ends when the controller has reached or stopped
and the tool has settled after the last scripted event, or at the scenario's time limit (36 s).

Choices (README, "Experiments"): both controllers see only beacons the camera has seen within
the last ``stale_s`` = 0.25 s, or that the arm itself hides from the camera (``BeaconView``); the
tracker's own "disappeared" state follows the paper (3 s). The polynomial baseline's duration
T is NeuCF's operating time (movement onset to end) in the same setup and repeat (in a stop setup,
that of the same reach without the stop beacon).
"""
from __future__ import annotations

import csv
import json
import logging
import math
import time
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Optional, Sequence

import numpy as np

from ..arm import ArmTimeoutError
from ..baseline.cubic import PolynomialController
from ..beacons import BeaconKind, BeaconState, Visibility
from ..neucf import EndEffectorState, NeuCFController, NeuCFParams
from .metrics import compute_record_metrics
from .scenarios import Expected, Scenario, Setup
from .world import World

if TYPE_CHECKING:  # the live view's hooks (neucf_hw/view); None: nobody watches
    from ..view.observer import RunObserver

log = logging.getLogger(__name__)

CONTROL_PERIOD_S = 0.025
STALE_S = 0.25
OCCLUSION_CM = 8.0  # half the arm's silhouette width plus a ball radius plus margin
SETTLE_SPEED_CM_S = 0.3
SETTLE_TIME_S = 0.4
START_SPEED_CM_S = 15.0


@dataclass
class Trajectory:
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    vx: list[float] = field(default_factory=list)
    vy: list[float] = field(default_factory=list)
    cmd_vx: list[float] = field(default_factory=list)
    cmd_vy: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    activity: list[np.ndarray] = field(default_factory=list)

    def add(self, t, pos, vel, cmd, phase, activity=None) -> None:
        self.t.append(t)
        self.x.append(pos[0])
        self.y.append(pos[1])
        self.vx.append(vel[0])
        self.vy.append(vel[1])
        self.cmd_vx.append(cmd[0])
        self.cmd_vy.append(cmd[1])
        self.phase.append(phase)
        if activity is not None:
            self.activity.append(np.asarray(activity, dtype=np.float32))

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", "x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "cmd_vx_cm_s", "cmd_vy_cm_s", "phase"])
            for row in zip(self.t, self.x, self.y, self.vx, self.vy, self.cmd_vx, self.cmd_vy, self.phase):
                w.writerow([f"{row[0]:.4f}", *(f"{v:.4f}" for v in row[1:7]), row[7]])


@dataclass
class TrialResult:
    scenario: str
    setup: str
    repeat: int
    controller: str
    trajectory: Trajectory
    target_cm: Optional[tuple[float, float]]
    stopped: bool
    movement_onset_s: Optional[float]
    movement_end_s: Optional[float]
    cue_times: list[float]
    target_onset_s: float
    reached_id: Optional[int]
    wall_s: float
    placed: list = field(default_factory=list)  # (kind, (x, y), label) of every placed beacon
    removed_ids: list = field(default_factory=list)

    @property
    def operating_time_s(self) -> Optional[float]:
        if self.movement_onset_s is None or self.movement_end_s is None:
            return None
        return self.movement_end_s - self.movement_onset_s


class BeaconView:
    """What the controllers see of the camera's beacon states, with the arm's occlusion handled.

    From above, the arm hides the beacons under it (all of the ball the tool is reaching, and any
    under the arm's silhouette). A hidden beacon is not "gone", and a partly hidden one is seen
    off-centre, away from the arm. So: a beacon within ``occlusion_cm`` of the base-to-tool
    segment keeps the position it had when last clear of the arm, and stays present until the
    tracker declares it disappeared (3 s), and longer while the arm stays over it; a beacon clear of the arm that the camera has not seen
    for ``stale_s`` is treated as removed at once (a removed target would otherwise attract the
    arm for 3 s).
    """

    def __init__(self, stale_s: float = STALE_S, occlusion_cm: float = OCCLUSION_CM) -> None:
        self.stale_s = stale_s
        self.occlusion_cm = occlusion_cm
        self._clear_pos: dict[int, tuple[float, float]] = {}
        self._dropped: dict[int, float] = {}  # id -> last_seen when it was dropped as removed

    def __call__(self, states: Sequence[BeaconState], now: float, arm_segment_cm) -> list[BeaconState]:
        out = []
        for b in states:
            if b.id in self._dropped:
                if b.last_seen <= self._dropped[b.id]:
                    continue  # removed; the arm coming over its old place does not bring it back
                del self._dropped[b.id]  # seen again
            fresh = now - b.last_seen <= self.stale_s
            held = self._clear_pos.get(b.id)
            hidden = _distance_to_segment(held or b.table_cm, *arm_segment_cm) <= self.occlusion_cm
            if not hidden:
                self._clear_pos[b.id] = b.table_cm
                if fresh and b.visibility is not Visibility.DISAPPEARED:
                    out.append(b)
                else:
                    self._dropped[b.id] = b.last_seen
                continue
            if b.visibility is Visibility.DISAPPEARED:  # under the arm: hidden, not gone
                b = replace(b, visibility=Visibility.STATIONARY)
            out.append(b if held is None else replace(b, table_cm=held))
        return out


def _apply_event(layout: dict, e) -> dict:
    layout = dict(layout)
    if e.action == "place":
        layout[e.id] = (e.kind.value, tuple(e.position_cm), 1.0 if e.value is None else e.value)
    elif e.action == "move":
        kind, _, value = layout[e.id]
        layout[e.id] = (kind, tuple(e.position_cm), value)
    else:
        layout.pop(e.id, None)
    return layout


def _scene_id_near(layout: dict, position_cm, within_cm: float = 6.0) -> Optional[int]:
    """The placed target nearest to a position the camera reported (tracker ids are the camera's own)."""
    if position_cm is None:
        return None
    best, best_d = None, within_cm
    for sid, (kind, pos, _value) in layout.items():
        d = math.dist(pos, position_cm)
        if kind == "target" and d <= best_d:
            best, best_d = sid, d
    return best


def _distance_to_segment(p, a, b) -> float:
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    ab = b - a
    denom = float(ab @ ab)
    s = 0.0 if denom == 0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def _phase_name(phase) -> str:
    return getattr(phase, "value", str(phase))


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
        try:  # a short wait: in lockstep nothing happens between two advances but the notification
            result = arm.wait_motion(timeout_s=0.002)
        except ArmTimeoutError:
            continue
        if not result.ok:
            raise RuntimeError(f"could not reach the start point {start_cm}: {result.abort_reason}")
        world.wait(0.2)
        return
    raise RuntimeError(f"the arm did not reach the start point {start_cm} within {timeout_s} s")


def make_controller(kind: str, seed: int, duration_s: Optional[float], neucf_params: Optional[NeuCFParams]):
    if kind == "neucf":
        return NeuCFController(neucf_params or NeuCFParams(), seed=seed)
    if kind == "polynomial":
        return PolynomialController(duration_s=duration_s or 4.0)
    raise ValueError(f"unknown controller {kind!r} (neucf or polynomial)")


def run_trial(world: World, scenario: Scenario, setup: Setup, repeat: int, controller: str, seed: int = 0,
              duration_s: Optional[float] = None, neucf_params: Optional[NeuCFParams] = None,
              observer: Optional["RunObserver"] = None) -> TrialResult:
    wall0 = time.perf_counter()
    arm = world.arm
    world.reset()
    arm.stop()
    go_to_start(world, setup.start_cm)
    ctrl = make_controller(controller, seed, duration_s, neucf_params)
    base_cm = arm.table.to_table(0.0, 0.0)  # where the arm's silhouette starts in the camera's view
    view = BeaconView()
    events = list(setup.events)
    applied: set[int] = set()
    cues: list[float] = []
    removed: list[int] = []
    current_target_cm: Optional[tuple[float, float]] = None
    layout: dict[int, tuple] = {}  # scene id -> (kind, position, expected outcome) as placed
    traj = Trajectory()
    if observer is not None:
        observer.trial_started(scenario, setup, repeat, controller, ctrl, traj)
    t0 = world.now()
    onset = end = None
    settled_since: Optional[float] = None
    terminal: Optional[str] = None
    reached_id = None
    stopped = False
    t = 0.0
    while t <= setup.time_limit_s + 1e-9:
        for i, e in enumerate(events):
            if i in applied:
                continue
            due = e.t if not e.after_onset else (None if onset is None else onset + e.t)
            if due is None or due > t + 1e-9:
                continue
            if e.selected:
                chosen = _scene_id_near(layout, current_target_cm)
                if chosen is not None:
                    e = replace(e, id=chosen)
            world.apply(e)
            layout = _apply_event(layout, e)
            applied.add(i)
            if e.action == "remove":
                removed.append(e.id)
            if t > 1e-9 and (not cues or cues[-1] != round(t, 3)):
                cues.append(round(t, 3))
        fb = arm.feedback()
        now = world.now() - t0
        beacons = view(world.beacons(), world.now(), (base_cm, fb.position_cm))
        if controller == "neucf":
            for b in beacons:  # the expected outcome of what the camera sees, from the scene script
                sid = _scene_id_near(layout, b.table_cm)
                if sid is not None:
                    ctrl.set_expected_outcome(b.id, layout[sid][2])
            out = ctrl.step(beacons, EndEffectorState(fb.position_cm, fb.velocity_cm_s), now)
            activity = out.activity
        else:
            out = ctrl.step(beacons, fb.position_cm, fb.velocity_cm_s, now)
            activity = None
        phase = _phase_name(out.phase)
        if out.target_cm is not None:
            current_target_cm = out.target_cm
        sent = arm.set_velocity(*out.velocity_cm_s)
        traj.add(now, fb.position_cm, fb.velocity_cm_s, sent, phase, activity)
        if observer is not None:
            observer.step(now, beacons, out, phase)
        speed = fb.speed_cm_s
        if onset is None and (phase == "moving" or speed > 1.0):
            onset = now
        if phase in ("reached", "stopped"):
            reached_id = _scene_id_near(layout, out.target_cm) if phase == "reached" else None
            stopped = phase == "stopped"
            terminal = phase
        elif phase == "waiting" and terminal is not None:
            phase = terminal  # the beacon went out of view after the reach ended: the trial is over
        if phase in ("reached", "stopped"):
            if speed < SETTLE_SPEED_CM_S:
                settled_since = now if settled_since is None else settled_since
                if end is None:
                    end = now
                if len(applied) == len(events) and t >= (cues[-1] if cues else 0.0) + STALE_S \
                        and now - settled_since >= SETTLE_TIME_S:
                    break
            else:
                settled_since = None
        else:
            settled_since, end = None, None
        world.wait(CONTROL_PERIOD_S)
        t += CONTROL_PERIOD_S
    arm.stop()
    target_cm = None
    if not stopped and reached_id is not None and reached_id in layout:
        target_cm = layout[reached_id][1]
    first_place = next((e.t for e in events if e.action == "place"), 0.0)
    placed = [(e.kind.value, e.position_cm, f"#{e.id}") for e in events if e.action == "place"]
    return TrialResult(scenario.name, setup.name, repeat, controller, traj, target_cm, stopped, onset, end,
                       cues, first_place, reached_id, time.perf_counter() - wall0, placed, removed)


def record_of(result: TrialResult, trajectory_file: str) -> dict:
    tr = result.trajectory
    rec = {"scenario": result.scenario, "setup": result.setup, "repeat": result.repeat,
           "controller": result.controller,
           "target_cm": list(result.target_cm) if result.target_cm is not None else None}
    metrics = compute_record_metrics(tr.t, tr.x, tr.y, result.target_cm)
    rec.update(metrics)
    rec["error_norm_cm"] = metrics.get("error_cm")
    rec["error_cm"] = [metrics.get("error_x_cm"), metrics.get("error_y_cm")]
    speeds = np.hypot(tr.vx, tr.vy) if tr.t else np.zeros(1)
    rec["peak_speed_cm_s"] = float(np.max(speeds))
    rec["peak_command_cm_s"] = float(np.max(np.hypot(tr.cmd_vx, tr.cmd_vy))) if tr.t else 0.0
    rec["stopped"] = bool(result.stopped)
    rec["reached_id"] = result.reached_id
    rec["removed_ids"] = result.removed_ids
    rec["switched"] = bool(result.removed_ids) and result.reached_id is not None \
        and result.reached_id not in result.removed_ids
    rec["movement_onset_s"] = result.movement_onset_s
    rec["operating_time_s"] = result.operating_time_s
    rec["cue_times_s"] = result.cue_times
    rec["wall_s"] = result.wall_s
    rec["trajectory"] = trajectory_file
    return _jsonable(rec)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return None if not math.isfinite(v) else v
    if isinstance(value, np.integer):
        return int(value)
    return value


@dataclass
class ExperimentPlan:
    scenarios: list[Scenario]
    repeats: int = 3
    controllers: tuple[str, ...] = ("neucf", "polynomial")
    setups: Optional[set[str]] = None  # None: all

    def trials(self) -> int:
        n = sum(len([s for s in sc.setups if self.setups is None or s.name in self.setups]) for sc in self.scenarios)
        return n * self.repeats * len(self.controllers)


def _unstopped_operating_time(world: World, scenario: Scenario, setup: Setup, repeat: int, seed: int,
                              neucf_params: Optional[NeuCFParams],
                              observer: Optional["RunObserver"] = None) -> Optional[float]:
    """NeuCF's operating time for the same reach without the stop beacon (not recorded): the
    polynomial's duration T in a stop setup, so both plan the same reach at the same pace and
    differ only in how they react to the stop."""
    events = [e for e in setup.events if e.kind is not BeaconKind.STOP]
    probe = Setup(setup.name, events, setup.time_limit_s, Expected(reach_id=None, stop=False), setup.start_cm)
    return run_trial(world, scenario, probe, repeat, "neucf", seed=seed,
                     neucf_params=neucf_params, observer=observer).operating_time_s


def run_experiments(world: World, plan: ExperimentPlan, out_dir: Path,
                    progress: Optional[Callable[[str], None]] = None,
                    neucf_params: Optional[NeuCFParams] = None,
                    observer: Optional["RunObserver"] = None) -> list[dict]:
    """Run the plan; write trajectories, results.json, tables and plots into ``out_dir``."""
    from .report import write_report

    out_dir.mkdir(parents=True, exist_ok=True)
    traj_dir = out_dir / "trajectories"
    traj_dir.mkdir(exist_ok=True)
    records: list[dict] = []
    results: list[TrialResult] = []
    for scenario in plan.scenarios:
        for setup in scenario.setups:
            if plan.setups is not None and setup.name not in plan.setups:
                continue
            for repeat in range(1, plan.repeats + 1):
                neucf_time = None
                seed = 1000 * repeat + zlib.crc32(f"{scenario.name}/{setup.name}".encode()) % 997
                for controller in plan.controllers:
                    result = run_trial(world, scenario, setup, repeat, controller, seed=seed,
                                       duration_s=neucf_time, neucf_params=neucf_params, observer=observer)
                    if controller == "neucf":
                        neucf_time = result.operating_time_s
                        if setup.expected.stop:
                            neucf_time = _unstopped_operating_time(world, scenario, setup, repeat, seed,
                                                                   neucf_params, observer) or neucf_time
                    name = f"{scenario.name}_{setup.name}_r{repeat}_{controller}.csv"
                    result.trajectory.write_csv(traj_dir / name)
                    records.append(record_of(result, f"trajectories/{name}"))
                    if observer is not None:
                        observer.run_recorded(records[-1])
                    results.append(result)
                    if progress:
                        progress(f"{scenario.name}/{setup.name} r{repeat} {controller}")
    (out_dir / "results.json").write_text(json.dumps(records, indent=2))
    write_report(records, results, out_dir)
    return records
