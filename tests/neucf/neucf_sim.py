"""Test helpers: a simple simulated arm and scenario runner closing the loop around the controller."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Ruckig

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.neucf import EndEffectorState, NeuCFController, NeuCFParams, Phase

CONTROL_DT = 0.025
# the model's mechanics are tested at a faster plant clock than the experiments' (8 real s per model
# s, not 30: reaches of ~7 s, not ~25 s), so the closed loops stay short
FAST = NeuCFParams(plant_time_scale=8.0)


def target(id_: int, x: float, y: float, kind: BeaconKind = BeaconKind.TARGET) -> BeaconState:
    return BeaconState(id=id_, kind=kind, visibility=Visibility.STATIONARY, pixel=(0.0, 0.0),
                       table_cm=(x, y), last_seen=0.0)


def stop_beacon(id_: int = 99) -> BeaconState:
    return target(id_, 45.0, 40.0, BeaconKind.STOP)


@dataclass
class SimArm:
    """Velocity-tracking arm: first-order lag toward the command plus an acceleration limit."""

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    tau_s: float = 0.08
    max_accel: float = 80.0  # cm/s^2
    dt: float = 0.005

    def advance(self, command: Sequence[float], duration: float) -> None:
        cmd = np.asarray(command, dtype=float)
        for _ in range(int(round(duration / self.dt))):
            acc = (cmd - self.velocity) / self.tau_s
            a = float(np.hypot(*acc))
            if a > self.max_accel:
                acc *= self.max_accel / a
            self.velocity = self.velocity + acc * self.dt
            self.position = self.position + self.velocity * self.dt

    def state(self) -> EndEffectorState:
        return EndEffectorState(position_cm=tuple(self.position), velocity_cm_s=tuple(self.velocity))


class TwistArm:
    """The emulated Gen3-lite's twist following, in the plane (as kortex_emulator's TwistGenerator):
    Ruckig velocity interface at 250 Hz, 50 cm/s^2 and 500 cm/s^3 shared along the velocity change;
    a new target velocity keeps the acceleration the arm already has, as the emulator does since
    its twist stream was fixed (``reset_acceleration=True`` models the old emulator, which
    restarted every twist from zero acceleration and so reached only ~6 cm/s^2 at 40 Hz)."""

    def __init__(self, position: Sequence[float], accel: float = 50.0, jerk: float = 500.0,
                 dt: float = 0.004, reset_acceleration: bool = False) -> None:
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros(2)
        self.accel, self.jerk, self.dt, self.reset = accel, jerk, dt, reset_acceleration
        self._otg = Ruckig(2, dt)
        self._inp, self._out = InputParameter(2), OutputParameter(2)
        self._inp.control_interface = ControlInterface.Velocity
        self._inp.current_position = [0.0, 0.0]
        self._inp.current_velocity = [0.0, 0.0]
        self._inp.current_acceleration = [0.0, 0.0]
        self._inp.max_velocity = [1e3, 1e3]
        self._target: np.ndarray | None = None
        self._clock = 0.0

    def _set(self, command: np.ndarray) -> None:
        if self._target is not None and np.array_equal(command, self._target):
            return
        self._target = command.copy()
        dv = command - np.asarray(self._inp.current_velocity)
        n = float(np.hypot(*dv))
        frac = np.abs(dv) / n if n > 1e-12 else np.ones(2)
        if self.reset:
            self._inp.current_acceleration = [0.0, 0.0]
        self._inp.max_acceleration = np.maximum(self.accel * frac, 1e-3 * self.accel).tolist()
        self._inp.max_jerk = np.maximum(self.jerk * frac, 1e-3 * self.jerk).tolist()
        self._inp.target_velocity = command.tolist()
        self._inp.target_acceleration = [0.0, 0.0]

    def advance(self, command: Sequence[float], duration: float) -> None:
        self._set(np.asarray(command, dtype=float) / 100.0)  # Ruckig in m/s like the emulator
        self._clock += duration
        while self._clock >= self.dt - 1e-12:
            self._clock -= self.dt
            self._otg.update(self._inp, self._out)
            self._out.pass_to_input(self._inp)
            self.velocity = np.asarray(self._out.new_velocity) * 100.0
            self.position = self.position + self.velocity * self.dt

    def state(self) -> EndEffectorState:
        return EndEffectorState(position_cm=tuple(self.position), velocity_cm_s=tuple(self.velocity))


@dataclass
class Trial:
    t: np.ndarray
    pos: np.ndarray  # (T, 2) measured arm positions
    cmd: np.ndarray  # (T, 2) commanded velocities
    vel: np.ndarray  # (T, 2) arm velocities
    phase: list[Phase]
    target_id: list[int | None]
    ctrl: NeuCFController


TRACK_GAIN_PER_S = 4.0  # the driver's default (ArmOptions.track_gain_per_s)


def track_command(out, position) -> tuple[float, float]:
    """What the driver's ``track`` sends for a controller output: feed-forward plus K x error."""
    ff = out.reference_velocity_cm_s or (0.0, 0.0)
    ex, ey = out.reference_cm[0] - position[0], out.reference_cm[1] - position[1]
    return ff[0] + TRACK_GAIN_PER_S * ex, ff[1] + TRACK_GAIN_PER_S * ey


def run(scene: Callable[[float], list[BeaconState]], *, seed: int = 1, duration: float = 10.0,
        start: tuple[float, float] = (26.0, 4.0), params: NeuCFParams | None = None,
        outcomes: dict[int, float] | None = None, arm: str = "twist") -> Trial:
    """Closed loop at 25 ms. arm: "twist" (the emulated Kortex twist following, TwistArm, fed
    the plan's velocity: the twist path), "track" (the same arm tracking the plan's positions as
    the driver's ``track`` does: the position path) or "lag" (SimArm: 80 ms first-order lag,
    80 cm/s^2, twist path)."""
    if arm not in ("twist", "lag", "track"):
        raise ValueError(f"arm must be 'twist', 'track' or 'lag', got {arm!r}")
    p = params or FAST
    ctrl = NeuCFController(replace(p, tracking=arm == "track"), seed=seed)
    for k, v in (outcomes or {}).items():
        ctrl.set_expected_outcome(k, v)
    sim = TwistArm(start) if arm != "lag" else SimArm(position=np.array(start, dtype=float))
    ts, pos, cmd, vel, phase, tid = [], [], [], [], [], []
    for i in range(int(round(duration / CONTROL_DT))):
        t = i * CONTROL_DT
        out = ctrl.step(scene(t), sim.state(), t)
        sent = track_command(out, sim.position) if arm == "track" else out.velocity_cm_s
        ts.append(t); pos.append(sim.position.copy()); vel.append(sim.velocity.copy())
        cmd.append(sent); phase.append(out.phase); tid.append(out.target_id)
        sim.advance(sent, CONTROL_DT)
    return Trial(np.array(ts), np.array(pos), np.array(cmd), np.array(vel), phase, tid, ctrl)


def straightness_r2(path: np.ndarray) -> float:
    """r^2 of a linear regression of the x-y path (regress along the path's principal axis)."""
    c = path - path.mean(axis=0)
    _, s, _ = np.linalg.svd(c, full_matrices=False)
    total = float((s**2).sum())
    return 1.0 if total == 0 else float(s[0] ** 2 / total)


def path_length(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def speeds(v: np.ndarray) -> np.ndarray:
    return np.hypot(v[:, 0], v[:, 1])


def dist(a, b) -> float:
    return math.dist(tuple(a), tuple(b))
