"""NeuCF's phase machine, as a pure function of what the fields say (see MODEL.md, "Decisions").

Each field step the controller reduces the fields to ``Evidence`` and asks ``next_motor_state``
what the hand should do: wait (no target), decide (targets compete, no movement initiated), move
(reach policies blended into the command), stop (the pause field is on). Reaching the target is
decided after the target selection (``reached``), since it needs the selected target's distance.
"""
from __future__ import annotations

from dataclasses import dataclass

from .states import Phase


@dataclass(frozen=True)
class MotorState:
    """What the machine carries between field steps."""

    phase: Phase = Phase.WAITING
    moving: bool = False  # a movement was initiated and is under way
    gap_steps: int = 0  # field steps in a row with nothing above the continuation threshold


@dataclass(frozen=True)
class Evidence:
    """One field step's reading of the fields and the hand."""

    has_cues: bool  # some target is encoded in the fields
    pause_on: bool  # the pause field's mean output is above its threshold
    speed_cm_s: float  # the hand's speed
    peak: float  # max of the reach planning field's output
    initiating: bool  # some neuron above the action initiation blend threshold
    continuing: bool  # some neuron above the (lower) continuation threshold
    captured: bool  # the selected target is in the capture zone
    stop_cue: bool = True  # the pause comes from a stop beacon (else: a switch's independent pause)


@dataclass(frozen=True)
class PhaseRules:
    initiation_threshold: float
    stopped_speed_cm_s: float
    continuation_hold_s: float  # a movement with nothing above the continuation threshold this long ends
    step_s: float  # real seconds per field step


def next_motor_state(state: MotorState, ev: Evidence, rules: PhaseRules) -> tuple[MotorState, bool]:
    """The next state, and whether the reach policies drive the hand this step."""
    if ev.pause_on:
        if not ev.stop_cue:  # a switch's pause: the movement is inhibited; a new one must be initiated
            return MotorState(Phase.DECIDING, False, 0), False
        phase = Phase.STOPPING if ev.speed_cm_s > rules.stopped_speed_cm_s else Phase.STOPPED
        return MotorState(phase, False, state.gap_steps), False
    if state.phase is Phase.REACHED:
        return state, False
    if not ev.has_cues:
        return MotorState(Phase.WAITING, False, state.gap_steps), False
    moving, gap = state.moving, state.gap_steps
    if not moving and ev.peak > rules.initiation_threshold and ev.initiating:
        moving, gap = True, 0
    if moving:
        # continuation: a movement under way keeps the blend over the lower threshold, so it
        # follows the bump as the fields re-compete instead of stopping to re-decide
        if ev.continuing or ev.captured:
            gap = 0
        else:
            gap += 1
            if gap * rules.step_s > rules.continuation_hold_s:
                moving = False
    if moving and (ev.continuing or ev.captured):
        return MotorState(Phase.MOVING, True, gap), True
    return MotorState(Phase.DECIDING, moving, gap), False


def reached(distance_cm: float, speed_cm_s: float, tolerance_cm: float, speed_limit_cm_s: float) -> bool:
    """The selected target is reached: the hand is within tolerance of it and slow."""
    return distance_cm < tolerance_cm and speed_cm_s < speed_limit_cm_s
