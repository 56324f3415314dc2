"""`neucf sweep` on Ray (issue 13): on a local Ray, the same numbers as the sequential runner, and a
killed worker's cell re-run, not dropped; on a running cluster (a head started here with `ray start
--head`, as the README tells a lab), the same numbers, and without `--address` a Ray of its own
even where a cluster is there to be found. One local Ray session for the module (Ray's start-up is
slow)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="the sweep needs Ray (pip install -e '.[sweep]')")

from neucf_hw.experiments.embedded import embedded_world  # noqa: E402
from neucf_hw.experiments.runner import ExperimentPlan, run_experiments  # noqa: E402
from neucf_hw.experiments.sweep import prepare_sweep_dir  # noqa: E402
from neucf_hw.experiments import sweep_ray  # noqa: E402
from neucf_hw.experiments.sweep_ray import run_sweep  # noqa: E402
from neucf_hw.experiments.sweep_spec import neucf_params, parse_sweep  # noqa: E402

from free_ports import free_port  # noqa: E402

GRID = {"scenarios": ["static_1"], "setups": ["A"], "seeds": 1,
        "grid": {"initiation_threshold": [0.85, 0.9], "plant_time_scale": [20.0, 27.0]}}
SKIP = {"wall_s", "trajectory", "params", "param_set"}


@pytest.fixture(scope="module")
def local_ray():
    """Ray on this machine for the module. Its start is tried twice: once in a CI run here the raylet
    never came up within Ray's own 30 s ("The current node timed out during startup"), on the same
    code that passed the runs before and after; the tests' assertions are unchanged."""
    for attempt in (1, 2):
        try:
            ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
            break
        except Exception as exc:
            ray.shutdown()
            if attempt == 2 or "timed out during startup" not in str(exc):
                raise
            print(f"local Ray did not start ({exc}); trying once more")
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



def test_more_workers_than_free_cpus_work_on_those_that_start(local_ray, tmp_path, tmp_path_factory,
                                                              monkeypatch) -> None:
    """Four workers on two CPUs: two start, the other two wait for a CPU (on a cluster, for the
    autoscaler's nodes), and the sweep does not wait for them."""
    monkeypatch.setattr(sweep_ray, "START_TIMEOUT_S", 60.0)  # the old all-or-nothing wait ends here, not at 300 s
    spec = parse_sweep(GRID, "grid")
    out = prepare_sweep_dir(tmp_path / "sweep", force=False)
    hosts: list = []
    store = run_sweep(spec, out, "grid", workers=4, on_dispatch=lambda task, where: hosts.append(where))
    assert not store.failures and not store.lost
    assert 1 <= len(set(hosts)) <= 2  # only the workers that could start ran cells
    doc = json.loads((out / "sweep.json").read_text())
    for set_no, overrides in enumerate(spec.sets, start=1):
        runs = [r for r in doc["runs"] if r["param_set"] == set_no]
        assert numbers(runs) == numbers(sequential(overrides, tmp_path_factory)), overrides


@ray.remote(num_cpus=1)
class _CpuHolder:
    def ready(self) -> bool:
        return True


def test_a_cluster_without_a_free_cpu_is_an_error_not_a_hang(local_ray, tmp_path, monkeypatch) -> None:
    holders = [_CpuHolder.remote() for _ in range(2)]  # the local Ray's two CPUs taken
    ray.get([h.ready.remote() for h in holders])
    monkeypatch.setattr(sweep_ray, "START_TIMEOUT_S", 3.0)
    try:
        spec = parse_sweep({**GRID, "grid": {"initiation_threshold": [0.85, 0.9]}}, "grid")
        with pytest.raises(RuntimeError, match=r"no Ray worker could start within 3 s: the cluster has no free CPU "
                                               r"\(2 CPUs in all\)"):
            run_sweep(spec, prepare_sweep_dir(tmp_path / "sweep", force=False), "grid", workers=1)
    finally:
        for h in holders:
            ray.kill(h)



def test_workers_waiting_for_a_cpu_are_reported_once_and_none_running_is_given_up(monkeypatch, caplog) -> None:
    monkeypatch.setattr(sweep_ray, "SHORT_WARN_S", 0.0)
    starved = sweep_ray._Starved(lambda: 8.0)
    with caplog.at_level("WARNING", logger="neucf_hw.experiments.sweep_ray"):
        starved.check(running=2, waiting=3)
        starved.check(running=2, waiting=3)
        starved.check(running=4, waiting=0)
    assert [r.getMessage() for r in caplog.records] == [
        "3 worker(s) still wait for a free CPU on the Ray cluster (8 CPUs in all); the sweep goes on with the 2 running"]
    monkeypatch.setattr(sweep_ray, "START_TIMEOUT_S", 1.0)
    starved.check(running=0, waiting=1)  # none running, but not for long yet
    time.sleep(1.1)
    with pytest.raises(RuntimeError, match=r"no Ray worker could start within 1 s: the cluster has no free CPU "
                                           r"\(8 CPUs in all\); free some or add nodes"):
        starved.check(running=0, waiting=1)
    starved.check(running=0, waiting=0)  # nothing left to wait for: not an error


# ------------------------------------------------------------------ a running cluster
NEUCF = [sys.executable, "-m", "neucf_hw.cli.main"]
TWO_SETS = {**GRID, "grid": {"initiation_threshold": [0.85, 0.9]}}


class RayHead:
    """`ray start --head --block` on free loopback ports with its own temp folder (so no other
    Ray on this machine finds it by the default one); stopped with SIGTERM, as Ray drains."""

    def __init__(self) -> None:
        ray_cmd = Path(sys.executable).with_name("ray")
        if not ray_cmd.is_file():
            pytest.skip("no ray command beside this Python")
        self.port = free_port()
        self.temp = Path(tempfile.mkdtemp(prefix="rayhead", dir="/tmp"))  # Ray's socket paths must stay short
        cmd = [str(ray_cmd), "start", "--head", "--block", "--port", str(self.port),
               "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
               "--ray-client-server-port", str(free_port()), "--temp-dir", str(self.temp)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 60
        while not self._answers():
            assert self.proc.poll() is None and time.monotonic() < deadline, "ray start --head did not come up"
            time.sleep(0.2)

    def _answers(self) -> bool:
        try:
            socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
            return True
        except OSError:
            return False

    def drivers(self) -> set[str]:
        """The drivers (jobs) that have joined this cluster, as its logs tell."""
        return {p.name for p in self.temp.glob("session_2*/logs/python-core-driver-*.log")}

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_head():
    head = RayHead()
    yield head
    head.stop()


def neucf_sweep(tmp_path: Path, *args: str, env: dict | None = None) -> dict:
    """`neucf sweep` on TWO_SETS as a user runs it; its sweep.json."""
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps(TWO_SETS))
    out = tmp_path / "out"
    proc = subprocess.run([*NEUCF, "sweep", str(grid), "--out", str(out), "--no-progress", *args],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads((out / "sweep.json").read_text())


def assert_sequential_numbers(doc: dict, tmp_path_factory) -> None:
    spec = parse_sweep(TWO_SETS, "grid")
    for set_no, overrides in enumerate(spec.sets, start=1):
        runs = [r for r in doc["runs"] if r["param_set"] == set_no]
        assert len(runs) == 2 and numbers(runs) == numbers(sequential(overrides, tmp_path_factory)), overrides
    assert not doc["failures"] and not doc["lost_workers"]


def test_a_sweep_on_a_running_cluster_gives_the_sequential_runners_numbers(ray_head, tmp_path,
                                                                           tmp_path_factory) -> None:
    before = ray_head.drivers()
    doc = neucf_sweep(tmp_path, "--address", f"127.0.0.1:{ray_head.port}")
    assert len(ray_head.drivers() - before) == 1  # it ran there, not on a Ray of its own
    assert_sequential_numbers(doc, tmp_path_factory)


def test_without_an_address_the_sweep_starts_its_own_ray_beside_a_cluster(ray_head, tmp_path,
                                                                          tmp_path_factory) -> None:
    """Ray's own default would join the cluster RAY_ADDRESS names (or the last one `ray start`
    made here), and then refuse the local CPU count the sweep asks for."""
    before = ray_head.drivers()
    doc = neucf_sweep(tmp_path, env=dict(os.environ, RAY_ADDRESS=f"127.0.0.1:{ray_head.port}"))
    assert ray_head.drivers() == before
    assert_sequential_numbers(doc, tmp_path_factory)


def test_a_head_that_dies_mid_sweep_ends_it_with_one_line_and_keeps_what_ran(tmp_path) -> None:
    """Its own head (the others' stays up). Ray would end the process itself a minute after its
    head went, with its own log lines and before tables.md was written. One worker, and the head
    killed a moment into its second cell: the driver shares the head's object store here, and Ray
    ends a process at once that reads a result from a store that is gone."""
    head = RayHead()
    try:
        grid = tmp_path / "grid.json"
        grid.write_text(json.dumps({**TWO_SETS, "scenarios": ["static_1", "static_2"], "seeds": 2}))
        out = tmp_path / "out"
        proc = subprocess.Popen([*NEUCF, "sweep", str(grid), "--address", f"127.0.0.1:{head.port}", "--out", str(out),
                                 "--workers", "1", "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        deadline = time.monotonic() + 120
        while not list((out / "trajectories").glob("*.csv")):  # a cell has finished
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[1][-2000:]
            time.sleep(0.2)
        time.sleep(1.0)
        os.killpg(head.proc.pid, signal.SIGKILL)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=120)
    finally:
        head.stop()
    assert proc.returncode == 1
    assert time.monotonic() - t0 < 50  # not Ray's own minute
    last = err.strip().splitlines()[-1]
    assert last.startswith("neucf: the Ray cluster's head at ") and " is gone (" in last, err[-2000:]
    assert last.endswith(f"no cell can run again; the completed runs are kept in {out}")
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["runs"] and doc["lost_workers"]
    assert (out / "tables.md").is_file()
