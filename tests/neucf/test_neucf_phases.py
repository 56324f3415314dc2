"""NeuCF's phase machine alone (pure function): wait, decide, move, continue, stop, hold."""
from __future__ import annotations

from neucf_hw.neucf.phases import Evidence, MotorState, PhaseRules, next_motor_state, reached
from neucf_hw.neucf.states import Phase

RULES = PhaseRules(initiation_threshold=0.9, stopped_speed_cm_s=0.2, continuation_hold_s=0.5, step_s=0.025)


def ev(**kw) -> Evidence:
    base = dict(has_cues=True, pause_on=False, speed_cm_s=0.0, peak=0.5, initiating=False, continuing=False,
                captured=False)
    base.update(kw)
    return Evidence(**base)


def test_no_target_waits_and_competing_targets_decide() -> None:
    assert next_motor_state(MotorState(), ev(has_cues=False), RULES) == (MotorState(Phase.WAITING), False)
    state, reach = next_motor_state(MotorState(), ev(peak=0.5, initiating=True, continuing=True), RULES)
    assert state.phase is Phase.DECIDING and not state.moving and not reach


def test_movement_starts_above_the_initiation_threshold() -> None:
    state, reach = next_motor_state(MotorState(), ev(peak=0.95, initiating=True, continuing=True), RULES)
    assert state == MotorState(Phase.MOVING, True, 0) and reach
    # the peak alone is not enough: some neuron must be above the blend threshold
    state, _ = next_motor_state(MotorState(), ev(peak=0.95, initiating=False, continuing=True), RULES)
    assert state.phase is Phase.DECIDING


def test_continuation_holds_a_movement_through_a_gap_then_ends_it() -> None:
    state = MotorState(Phase.MOVING, True, 0)
    for k in range(1, 21):  # 20 steps x 25 ms = 0.5 s: still held
        state, reach = next_motor_state(state, ev(peak=0.3), RULES)
        assert state.moving and state.gap_steps == k and state.phase is Phase.DECIDING and not reach
    state, _ = next_motor_state(state, ev(peak=0.3), RULES)
    assert not state.moving
    # a neuron back above the continuation threshold resumes at once
    state, reach = next_motor_state(MotorState(Phase.DECIDING, True, 5), ev(continuing=True), RULES)
    assert state == MotorState(Phase.MOVING, True, 0) and reach


def test_capture_zone_keeps_moving_without_field_support() -> None:
    state, reach = next_motor_state(MotorState(Phase.MOVING, True, 0), ev(captured=True), RULES)
    assert state.phase is Phase.MOVING and reach


def test_pause_stops_whatever_the_phase() -> None:
    for phase in Phase:
        state, reach = next_motor_state(MotorState(phase, True, 0), ev(pause_on=True, speed_cm_s=3.0), RULES)
        assert state.phase is Phase.STOPPING and not state.moving and not reach
    state, _ = next_motor_state(MotorState(Phase.STOPPING), ev(pause_on=True, speed_cm_s=0.1), RULES)
    assert state.phase is Phase.STOPPED


def test_reached_holds_until_the_controller_releases_it() -> None:
    held = MotorState(Phase.REACHED, False, 0)
    assert next_motor_state(held, ev(peak=0.99, initiating=True, continuing=True), RULES) == (held, False)
    assert reached(0.3, 0.4, 0.4, 0.5) and not reached(0.5, 0.1, 0.4, 0.5) and not reached(0.1, 0.6, 0.4, 0.5)
