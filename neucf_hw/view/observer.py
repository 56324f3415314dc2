"""What the control loop tells the live view, through the hub (``hub.py``).

The runner calls ``trial_started`` once per trial and ``step`` once per control period; the CLI
calls ``run_recorded`` with each finished run's record and ``status`` when the run's state
changes. Each call is one hub store of objects the loop already has (the controller and the
trajectory are shared by reference, so the view reads the path so far and the controller's own
field recorder without the loop copying anything).
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Optional, Sequence

from ..beacons import BeaconState
from .hub import Hub

TRIAL, STEP, RECORDS, RUN, FRAME = "trial", "step", "records", "run", "frame"


@dataclass(frozen=True)
class TrialContext:
    serial: int  # counts the trials of this run, from 1
    scenario: str
    setup: str
    repeat: int
    controller: str
    probe: bool  # an unrecorded trial (the stop setups' reach without the stop beacon)
    controller_obj: Any  # NeuCFController (fields, recorder) or PolynomialController
    trajectory: Any  # runner.Trajectory, appended by the control loop
    wall_start: float  # time.monotonic()


class StepSample(NamedTuple):  # a tuple: built every control step, so as cheap as it gets
    t: float  # seconds since the trial started (the world's clock)
    phase: str
    beacons: Sequence[BeaconState]  # what the controller saw this step
    output: Any  # the controller's ControlOutput / PolyOutput


@dataclass(frozen=True)
class RunStatus:
    state: str  # "starting" | "running" | "stopping" | "stopped" | "over"
    message: str = ""
    wall_start: float = 0.0
    trials_total: Optional[int] = None
    rest: Optional[dict] = None  # the driver's reading after a stop: speed_cm_s, position_cm, at_rest
    extra: dict = field(default_factory=dict)


class RunObserver:
    def __init__(self, hub: Hub, trials_total: Optional[int] = None) -> None:
        self.hub = hub
        self.trials_total = trials_total
        self.wall_start = time.monotonic()
        self._serial = itertools.count(1)
        self._records: tuple[dict, ...] = ()

    def trial_started(self, scenario, setup, repeat: int, controller: str, ctrl: Any, trajectory: Any) -> None:
        probe = setup not in scenario.setups
        self.hub.publish(TRIAL, TrialContext(next(self._serial), scenario.name, setup.name, repeat, controller,
                                             probe, ctrl, trajectory, time.monotonic()))

    def step(self, t: float, beacons: Sequence[BeaconState], output: Any, phase: str) -> None:
        self.hub.publish(STEP, StepSample(t, phase, beacons, output))

    def run_recorded(self, record: dict) -> None:
        self._records = (*self._records, record)
        self.hub.publish(RECORDS, self._records)

    def status(self, state: str, message: str = "", rest: Optional[dict] = None, **extra: Any) -> None:
        self.hub.publish(RUN, RunStatus(state, message, self.wall_start, self.trials_total, rest, extra))

    @property
    def run_state(self) -> str:
        current = self.hub.latest(RUN)
        return current.state if current is not None else "starting"
