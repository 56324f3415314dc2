"""Scenario files: built-ins load and respect the layout rules; bad files name the field."""
from __future__ import annotations

import copy
import math

import pytest
import yaml

from neucf_hw.beacons import BeaconKind
from neucf_hw.experiments import scenarios as S

GOOD = {
    "name": "demo",
    "setups": [{
        "name": "A",
        "expected": {"reach": 2},
        "events": [
            {"t": 0, "action": "place", "id": 1, "kind": "target", "position_cm": [27, 35]},
            {"t": 10, "action": "remove", "id": 1},
            {"t": 10, "action": "place", "id": 2, "kind": "target", "position_cm": [27, 33]},
        ],
    }],
}


def test_builtins_load():
    all_ = S.load_all()
    assert set(all_) == {"static_1", "static_2", "stop", "switch_1", "switch_2"}
    for sc in all_.values():
        assert len(sc.setups) == 3
        for st in sc.setups:
            assert st.time_limit_s == 36
            assert st.start_cm == (26.0, 4.0)


def test_static_1_reaches_27_35_and_path_length():
    sc = S.load_builtin("static_1")
    for st in sc.setups:
        assert st.expected_target_cm() == (27.0, 35.0)
        assert math.dist(st.start_cm, st.expected_target_cm()) == pytest.approx(31.02, abs=0.01)


def test_scenario_semantics():
    stop = S.load_builtin("stop")
    for st in stop.setups:
        assert st.expected.stop and st.expected.reach_id is None
        assert any(b.kind is BeaconKind.STOP for b in st.final_beacons().values())
    sw1 = S.load_builtin("switch_1").setups[0]
    assert set(sw1.beacons_at(0)) == {1} and set(sw1.final_beacons()) == {2}
    assert sw1.cue_times() == [8.0]  # the same instant for both controllers, from the trial start
    assert not any(e.after_onset for e in sw1.events)
    sw2 = S.load_builtin("switch_2")
    for st in sw2.setups:
        start = st.beacons_at(0)
        assert len(start) == 2
        # the removal targets whichever beacon the controller selected; statically it stands for beacon 1
        removal = [e for e in st.events if e.action == "remove"]
        assert len(removal) == 1 and removal[0].selected and removal[0].t == 8.0 and removal[0].id == 1
        assert st.expected.reach_id == 2 and set(st.final_beacons()) == {2}


def test_selected_and_after_validation():
    base = {"name": "x", "setups": [{"name": "A", "expected": {"reach": 2}, "events": [
        {"t": 0, "action": "place", "id": 1, "kind": "target", "position_cm": [14, 34]},
        {"t": 0, "action": "place", "id": 2, "kind": "target", "position_cm": [40, 38]},
        {"t": 1, "action": "remove", "id": "selected", "after": "movement_onset"}]}]}
    sc = S.parse_scenario(base)
    assert sc.setups[0].events[2].id == 1
    bad = {**base, "setups": [{**base["setups"][0], "events": base["setups"][0]["events"][:2] + [
        {"t": 1, "action": "remove", "id": 3, "after": "later"}]}]}
    with pytest.raises(S.ScenarioError, match="after"):
        S.parse_scenario(bad)
    bad2 = {**base, "setups": [{**base["setups"][0], "events": [base["setups"][0]["events"][0],
            {"t": 1, "action": "remove", "id": "selected"}], "expected": {"stop": False, "reach": 1}}]}
    with pytest.raises(S.ScenarioError, match="selected"):
        S.parse_scenario(bad2)


def test_roundtrip_file(tmp_path):
    p = tmp_path / "demo.yaml"
    p.write_text(yaml.safe_dump(GOOD))
    sc = S.load_scenario(p)
    assert sc.setups[0].expected_target_cm() == (27.0, 33.0)  # swap at one instant: no separation error
    assert S.load_all(tmp_path)["demo"].source == p


def _bad(mutate):
    d = copy.deepcopy(GOOD)
    mutate(d)
    return d


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["setups"][0]["events"][0].update(position_cm=[50, 35]), r"events\[0\]\.position_cm: x=50"),
    (lambda d: d["setups"][0]["events"][0].update(position_cm=[27, 5]), r"events\[0\]\.position_cm: y=5"),
    (lambda d: d["setups"][0]["events"][0].update(kind="blue"), r"events\[0\]\.kind"),
    (lambda d: d["setups"][0]["events"][1].update(action="hide"), r"events\[1\]\.action"),
    (lambda d: d["setups"][0]["events"][1].update(id=5), r"events\[1\]\.id: beacon 5 is not on the table"),
    (lambda d: d["setups"][0]["events"][2].update(t=5), r"events\[2\]\.t"),
    (lambda d: d["setups"][0]["events"][2].update(t=40), r"events\[2\]\.t: 40 s is not before"),
    (lambda d: d["setups"][0]["events"][0].update(colour="x"), r"events\[0\]\.colour: unknown field"),
    (lambda d: d["setups"][0].update(expected={"reach": 1}), r"expected\.reach: beacon 1"),
    (lambda d: d["setups"][0].update(expected={}), r"setups\[0\]\.expected"),
    (lambda d: d["setups"][0].pop("events"), r"setups\[0\]\.events: required"),
    (lambda d: d["setups"][0]["events"].insert(1, {"t": 0, "action": "place", "id": 3, "kind": "stop",
                                                   "position_cm": [30, 38]}), r"beacons 1 and 3 are 4\.2 cm apart"),
    (lambda d: d.update(time_limit_s="long"), r"time_limit_s"),
    (lambda d: d.update(time_limit_s=0.01), r"time_limit_s: 0.01 outside \[1, 600\]"),  # a run needs samples
    (lambda d: d["setups"][0].update(start_cm=[100, 100]), r"setups\[0\]\.start_cm: \(100, 100\) is off the 52 x 47"),
    (lambda d: d["setups"][0]["events"][0].update(id=5_000_000_000), r"events\[0\]\.id: expected an integer in"),
])
def test_validation_names_field(mutate, field):
    with pytest.raises(S.ScenarioError, match=field):
        S.parse_scenario(_bad(mutate))


def test_bad_yaml(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("name: [unclosed")
    with pytest.raises(S.ScenarioError, match=r"scenario file .*x.yaml is not valid yaml"):
        S.load_scenario(p)


def test_a_scenario_file_that_is_not_there_is_named(tmp_path):
    with pytest.raises(S.ScenarioError, match=r"cannot read scenario file .*none.yaml: No such file or directory"):
        S.load_scenario(tmp_path / "none.yaml")


def test_unknown_builtin():
    with pytest.raises(ValueError, match="unknown scenario"):
        S.load_builtin("nope")
