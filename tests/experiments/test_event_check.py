"""The camera must show a trial's scripted beacon events (experiments/event_check.py): a run whose
operator missed one is reported with it, left out of the tables, and the set fails (exit 1)."""
from __future__ import annotations

import pytest

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.experiments.event_check import EventCheck
from neucf_hw.experiments.scenarios import BeaconEvent, load_builtin
from neucf_hw.experiments.world import operator_words

PLACE = BeaconEvent(t=0.0, action="place", id=1, kind=BeaconKind.TARGET, position_cm=(27.0, 35.0))
REMOVE = BeaconEvent(t=8.0, action="remove", id=1)
SCENE = {1: ("target", (27.0, 35.0), 1.0)}


def seen(x: float, y: float, at: float, kind: BeaconKind = BeaconKind.TARGET) -> BeaconState:
    return BeaconState(7, kind, Visibility.STATIONARY, (0.0, 0.0), (x, y), at)


def test_a_placed_ball_the_camera_shows_is_not_reported() -> None:
    check = EventCheck()
    check.fired(PLACE, {}, 0.0)
    assert check.observe([], 0.1, 0.1) is None and check.pending  # not yet: the camera needs a frame
    check.observe([seen(27.5, 34.0, at=0.2)], 0.2, 0.2)
    assert not check.pending and check.finish() == []


@pytest.mark.parametrize("states", [[], [seen(40.0, 35.0, at=5.9)], [seen(27.0, 35.0, at=5.9, kind=BeaconKind.STOP)],
                                    [seen(27.0, 35.0, at=0.1)]])  # elsewhere, the other colour, long ago
def test_a_placed_ball_the_camera_never_shows_is_missed_after_five_seconds(states) -> None:
    check = EventCheck()
    check.fired(PLACE, {}, 0.0)
    assert check.observe(states, 4.9, 4.9) is None
    missed = check.observe(states, 6.0, 6.0)
    assert missed == "place target at (27, 35) cm: the camera did not show it within 5 s"
    assert check.finish() == [missed]


def test_a_removal_is_shown_when_the_ball_stops_being_seen() -> None:
    check = EventCheck()
    check.fired(REMOVE, SCENE, 8.0)
    check.observe([seen(27.0, 35.0, at=8.0)], 8.1, 8.1)
    assert check.pending  # still seen: the hand is on its way
    check.observe([seen(27.0, 35.0, at=8.1)], 8.7, 8.7)  # not seen for 0.6 s: gone
    assert check.finish() == []


def test_a_ball_left_on_the_table_is_a_missed_removal_and_one_pending_at_the_end_too() -> None:
    check = EventCheck()
    check.fired(REMOVE, SCENE, 8.0)
    assert "remove the target at (27, 35) cm" in check.observe([seen(27.0, 35.0, at=13.1)], 13.1, 13.1)
    check.fired(PLACE, {}, 13.2)
    assert check.finish()[1] == "place target at (27, 35) cm: the camera had not shown it when the trial ended"


def test_the_operator_is_told_which_ball_by_colour_and_place() -> None:
    assert operator_words(PLACE, {}) == "place target at (27, 35) cm"
    assert operator_words(REMOVE, SCENE) == "remove the target at (27, 35) cm"
    move = BeaconEvent(t=3.0, action="move", id=1, position_cm=(12.0, 30.0))
    assert operator_words(move, SCENE) == "move the target at (27, 35) cm to (12, 30) cm"
    assert operator_words(REMOVE, {}) == "remove beacon 1"  # not in the scene as prompted


@pytest.mark.slow
def test_a_trial_whose_removal_the_operator_missed_is_left_out_of_the_tables(tmp_path) -> None:
    """switch_2 in lockstep, with an operator who leaves the removed ball on the table: the runs are
    kept with the missed event, and the tables leave them out and say so."""
    import json

    from neucf_hw.experiments.embedded import embedded_world
    from neucf_hw.experiments.runner import ExperimentPlan, run_experiments

    plan = ExperimentPlan([load_builtin("switch_2")], repeats=1, setups={"A"})
    with embedded_world() as world:
        apply = world.apply
        world.apply = lambda e: None if e.action == "remove" else apply(e)  # the ball stays
        records = run_experiments(world, plan, tmp_path, plots="none")
    assert len(records) == 2 and records == json.loads((tmp_path / "results.json").read_text())
    for r in records:
        assert len(r["missed_events"]) == 1 and r["missed_events"][0].startswith("remove the target at ("), r
    tables = (tmp_path / "tables.md").read_text()
    assert tables.startswith("Left out of the tables: 2 run(s)") and "| Scenario |" not in tables  # no run left


def test_a_set_with_runs_left_out_fails_naming_the_first(tmp_path) -> None:
    from neucf_hw.cli.errors import CliError
    from neucf_hw.cli.main import _check_scenes_shown

    ok = {"scenario": "static_1", "setup": "A", "repeat": 1, "controller": "neucf", "missed_events": []}
    _check_scenes_shown([ok], tmp_path)
    bad = {**ok, "controller": "polynomial", "missed_events": ["place target at (27, 35) cm: ..."]}
    with pytest.raises(CliError) as err:
        _check_scenes_shown([ok, bad], tmp_path)
    assert err.value.code == 1 and "1 of 2 runs are left out" in str(err.value)
    assert "static_1/A r1 polynomial: place target at (27, 35) cm" in str(err.value)

