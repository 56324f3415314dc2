"""Sweep grid files and NeuCF parameters by dotted name (issue 13): what is accepted, and a clear
error naming the problem for what is not; and the sweep's results file as it is kept."""
from __future__ import annotations

import json
import re

import pytest

from neucf_hw.cli.main import main as neucf
from neucf_hw.experiments.sweep import sweep_tasks
from neucf_hw.experiments.sweep_spec import SweepError, load_sweep, neucf_params, parameter_names, parse_sweep
from neucf_hw.neucf import NeuCFParams


def test_dotted_names_set_nested_frozen_fields() -> None:
    p = neucf_params({"initiation_threshold": 0.85, "reach.sigma_exc": 4, "governor.rate_accel_cm_s2": 2,
                      "plant.horizon": 120.0, "governor.steer_first": False})
    assert p.initiation_threshold == 0.85 and p.reach.sigma_exc == 4.0 and isinstance(p.reach.sigma_exc, float)
    assert p.governor.rate_accel_cm_s2 == 2.0 and p.plant.horizon == 120 and isinstance(p.plant.horizon, int)
    assert p.governor.steer_first is False
    assert p.pause == NeuCFParams().pause and p.reach.c_exc == NeuCFParams().reach.c_exc  # the rest untouched
    assert {"initiation_threshold", "reach.sigma_exc", "governor.rate_accel_cm_s2"} <= set(parameter_names())


@pytest.mark.parametrize("overrides, message", [
    ({"reach.sigmaexc": 4}, "unknown NeuCF parameter 'reach.sigmaexc'; did you mean reach.sigma_exc"),
    ({"no_such": 1}, "unknown NeuCF parameter 'no_such'"),
    ({"reach": 1}, "'reach' is a group of parameters"),
    ({"initiation_threshold": "high"}, "takes a finite number"),
    ({"stop_horizon": 2.5}, "takes a whole number"),
    ({"governor.steer_first": 1}, "takes true or false"),
    ({"initiation_threshold": 0.1}, "need 0 < active_threshold < initiation_threshold < 1"),
    ({"expected_outcome": 1}, "is not a number or a flag"),
])
def test_bad_parameters_are_named(overrides, message) -> None:
    with pytest.raises(SweepError, match=re.escape(message)):
        neucf_params(overrides)


def test_grid_and_sets_make_the_parameter_sets_in_order() -> None:
    spec = parse_sweep({"scenarios": ["static_1"], "setups": ["A"], "seeds": [1, 3],
                        "grid": {"initiation_threshold": [0.85, 0.9], "reach.sigma_exc": [4, 5]},
                        "sets": [{"governor.rate_accel_cm_s2": 2.0}]})
    assert spec.sets == [{"initiation_threshold": 0.85, "reach.sigma_exc": 4},
                         {"initiation_threshold": 0.85, "reach.sigma_exc": 5},
                         {"initiation_threshold": 0.9, "reach.sigma_exc": 4},
                         {"initiation_threshold": 0.9, "reach.sigma_exc": 5},
                         {"governor.rate_accel_cm_s2": 2.0}]
    assert spec.swept == ["governor.rate_accel_cm_s2", "initiation_threshold", "reach.sigma_exc"]
    tasks = sweep_tasks(spec)
    assert [(t.param_set, t.setup, t.repeat) for t in tasks][:3] == [(1, "A", 1), (1, "A", 3), (2, "A", 1)]
    assert len(tasks) == 10 and [t.index for t in tasks] == list(range(10))
    assert tasks[0].params.reach.sigma_exc == 4.0 and tasks[-1].params.governor.rate_accel_cm_s2 == 2.0


@pytest.mark.parametrize("data, message", [
    ({"grid": {"x": [1]}, "colour": 1}, "unknown key(s) colour"),
    ({}, "give grid"),
    ({"grid": {"initiation_threshold": []}}, "grid: initiation_threshold must be a non-empty list"),
    ({"grid": {"reach.sigma": [1]}}, "parameter set 1: unknown NeuCF parameter 'reach.sigma'"),
    ({"grid": {"initiation_threshold": [0.9]}, "seeds": 0}, "seeds must be at least 1"),
    ({"grid": {"initiation_threshold": [0.9]}, "seeds": [1, 1]}, "distinct repeat numbers"),
    ({"grid": {"initiation_threshold": [0.9]}, "scenarios": ["nope"]}, "scenarios:"),
    ({"grid": {"initiation_threshold": [0.9]}, "setups": ["Z"]}, "setups: unknown Z"),
    ({"grid": {"initiation_threshold": [0.9]}, "metrics": ["speed"]}, "metrics: unknown speed"),
    ({"grid": {"initiation_threshold": [0.9]}, "controllers": ["pid"]}, "controllers: unknown controller"),
])
def test_bad_grid_files_are_named(data, message) -> None:
    with pytest.raises(SweepError) as info:
        parse_sweep(data, "grid.yaml")
    assert str(info.value).startswith("grid.yaml") and message in str(info.value)


def test_cli_bad_grid_is_one_line_exit_2(tmp_path, capsys) -> None:
    grid = tmp_path / "grid.yaml"
    grid.write_text("grid:\n  reach.sigmaexc: [4, 5]\n")
    assert neucf(["sweep", str(grid), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean reach.sigma_exc" in err[0] and not (tmp_path / "o").exists()
    grid.write_text("grid: [unclosed\n")
    assert neucf(["sweep", str(grid)]) == 2
    assert "not valid yaml" in capsys.readouterr().err
    assert neucf(["sweep"]) == 2 and "give a grid file" in capsys.readouterr().err


def test_cli_lists_the_parameters(capsys) -> None:
    assert neucf(["sweep", "--list-params"]) == 0
    out = capsys.readouterr().out
    assert "reach.sigma_exc = 5.0" in out and "initiation_threshold = 0.9" in out


def test_a_grid_file_from_disk(tmp_path) -> None:
    grid = tmp_path / "g.json"
    grid.write_text('{"scenarios": ["static_1"], "grid": {"initiation_threshold": [0.8, 0.9]}, "seeds": 2}')
    spec = load_sweep(grid)
    assert spec.repeats == [1, 2] and len(spec.sets) == 2 and spec.controllers == ("neucf", "polynomial")


def test_a_lost_worker_and_a_failed_cell_are_on_disk_at_once(tmp_path) -> None:
    """Ray ends the driver's process itself when its cluster's head is gone (seen: 'Failed to
    connect to GCS within 60 seconds ... The program will terminate'), so what the sweep learnt
    last must not wait for the next periodic save."""
    from neucf_hw.experiments.sweep import SweepStore, prepare_sweep_dir, sweep_tasks

    spec = parse_sweep({"scenarios": ["static_1"], "setups": ["A"], "grid": {"initiation_threshold": [0.85, 0.9]}},
                       "grid")
    first, second = sweep_tasks(spec)[:2]
    store = SweepStore(prepare_sweep_dir(tmp_path / "sweep", force=False), spec, "grid")
    store.lose(first, "pid 7 on node-a", "The actor is unavailable")
    doc = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert doc["lost_workers"] == [{"worker": "pid 7 on node-a", "param_set": 1, "cell": first.label,
                                    "reason": "The actor is unavailable"}]
    store.fail(second, "failed 2 times: boom")
    doc = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert [f["error"] for f in doc["failures"]] == ["failed 2 times: boom"] and len(doc["lost_workers"]) == 1
