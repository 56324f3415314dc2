"""Test helpers: a simple simulated arm and scenario runner closing the loop around the controller."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.neucf import EndEffectorState, NeuCFController, NeuCFParams, Phase

CONTROL_DT = 0.025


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


@dataclass
class Trial:
    t: np.ndarray
    pos: np.ndarray  # (T, 2) measured arm positions
    cmd: np.ndarray  # (T, 2) commanded velocities
    vel: np.ndarray  # (T, 2) arm velocities
    phase: list[Phase]
    target_id: list[int | None]
    ctrl: NeuCFController


def run(scene: Callable[[float], list[BeaconState]], *, seed: int = 1, duration: float = 10.0,
        start: tuple[float, float] = (26.0, 4.0), params: NeuCFParams | None = None,
        outcomes: dict[int, float] | None = None) -> Trial:
    ctrl = NeuCFController(params or NeuCFParams(), seed=seed)
    for k, v in (outcomes or {}).items():
        ctrl.set_expected_outcome(k, v)
    arm = SimArm(position=np.array(start, dtype=float))
    ts, pos, cmd, vel, phase, tid = [], [], [], [], [], []
    for i in range(int(round(duration / CONTROL_DT))):
        t = i * CONTROL_DT
        out = ctrl.step(scene(t), arm.state(), t)
        ts.append(t); pos.append(arm.position.copy()); vel.append(arm.velocity.copy())
        cmd.append(out.velocity_cm_s); phase.append(out.phase); tid.append(out.target_id)
        arm.advance(out.velocity_cm_s, CONTROL_DT)
    return Trial(np.array(ts), np.array(pos), np.array(cmd), np.array(vel), phase, tid, ctrl)


def straightness_r2(path: np.ndarray) -> float:
    """r^2 of a linear regression of the x-y path (regress along the path's principal axis)."""
    c = path - path.mean(axis=0)
    _, s, _ = np.linalg.svd(c, full_matrices=False)
    total = float((s**2).sum())
    return 1.0 if total == 0 else float(s[0] ** 2 / total)


def speeds(v: np.ndarray) -> np.ndarray:
    return np.hypot(v[:, 0], v[:, 1])


def dist(a, b) -> float:
    return math.dist(tuple(a), tuple(b))
