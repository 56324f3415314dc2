"""`neucf sweep` on a local Ray (issue 13): the same numbers as the sequential runner, and a killed
worker's cell re-run, not dropped. One Ray session for the module (Ray's start-up is slow)."""
from __future__ import annotations

import json
import os
import signal
import threading

import pytest

ray = pytest.importorskip("ray", reason="the sweep needs Ray (pip install -e '.[sweep]')")

from neucf_hw.experiments.embedded import embedded_world  # noqa: E402
from neucf_hw.experiments.runner import ExperimentPlan, run_experiments  # noqa: E402
from neucf_hw.experiments.sweep import prepare_sweep_dir  # noqa: E402
from neucf_hw.experiments.sweep_ray import run_sweep  # noqa: E402
from neucf_hw.experiments.sweep_spec import neucf_params, parse_sweep  # noqa: E402

GRID = {"scenarios": ["static_1"], "setups": ["A"], "seeds": 1,
        "grid": {"initiation_threshold": [0.85, 0.9], "plant_time_scale": [20.0, 27.0]}}
SKIP = {"wall_s", "trajectory", "params", "param_set"}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


_sequential: dict[str, list[dict]] = {}


def sequential(overrides: dict, tmp_path_factory) -> list[dict]:
    """The plain sequential runner (runner.run_experiments) on a fresh embedded emulator."""
    key = json.dumps(overrides, sort_keys=True)
    if key not in _sequential:
        from neucf_hw.experiments.scenarios import load_builtin

        plan = ExperimentPlan([load_builtin("static_1")], repeats=1, setups={"A"})
        with embedded_world() as world:
            _sequential[key] = run_experiments(world, plan, tmp_path_factory.mktemp("seq"),
                                               neucf_params=neucf_params(overrides), plots="none")
    return _sequential[key]


def numbers(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in SKIP} for r in records]


def test_a_small_sweep_gives_the_sequential_runners_numbers(local_ray, tmp_path, tmp_path_factory) -> None:
    spec = parse_sweep(GRID, "grid")
    out = prepare_sweep_dir(tmp_path / "sweep", force=False)
    store = run_sweep(spec, out, "grid", workers=2)
    assert not store.failures and not store.lost
    doc = json.loads((out / "sweep.json").read_text())
    assert [s["params"] for s in doc["parameter_sets"]] == spec.sets
    assert [(r["param_set"], r["controller"]) for r in doc["runs"]] == [
        (i, c) for i in (1, 2, 3, 4) for c in ("neucf", "polynomial")]  # the grid's order
    for set_no, overrides in enumerate(spec.sets, start=1):
        runs = [r for r in doc["runs"] if r["param_set"] == set_no]
        assert all(r["params"] == overrides for r in runs)
        assert numbers(runs) == numbers(sequential(overrides, tmp_path_factory)), overrides
    # the parameters matter (otherwise this test could not tell the sets apart)
    assert len({r["operating_time_s"] for r in doc["runs"] if r["controller"] == "neucf"}) > 1
    assert (out / "plots" / "sweep_metrics.png").stat().st_size > 0
    tables = (out / "tables.md").read_text()
    assert tables.count("## Parameter set") == 4 and "initiation_threshold = 0.85" in tables
    assert (out / "sets" / "p4" / "tables.json").is_file()


def test_a_killed_workers_cell_is_run_again(local_ray, tmp_path, tmp_path_factory) -> None:
    spec = parse_sweep({**GRID, "grid": {"initiation_threshold": [0.85, 0.9]}}, "grid")
    killed: list[int] = []

    def kill_first(task, where) -> None:
        if not killed:  # SIGKILL the worker's process a moment into its first cell
            killed.append(where[0])
            threading.Timer(1.5, os.kill, (where[0], signal.SIGKILL)).start()

    out = prepare_sweep_dir(tmp_path / "sweep", force=False)
    store = run_sweep(spec, out, "grid", workers=1, on_dispatch=kill_first)
    assert killed and len(store.lost) == 1 and str(killed[0]) in store.lost[0]["worker"]
    assert not store.failures
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["lost_workers"] == store.lost
    for set_no, overrides in enumerate(spec.sets, start=1):
        runs = [r for r in doc["runs"] if r["param_set"] == set_no]
        assert len(runs) == 2  # not dropped, not doubled
        assert numbers(runs) == numbers(sequential(overrides, tmp_path_factory))
