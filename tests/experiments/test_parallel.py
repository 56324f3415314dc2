"""`neucf experiments --jobs N` (issue 13): the same tables for any N, in the plan's order; a killed
worker's cell runs again; Ctrl-C stops every worker and emulator and keeps the completed runs."""
from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from neucf_hw.cli.main import main as neucf
from neucf_hw.experiments import parallel
from neucf_hw.experiments.parallel import (CellTask, PlanOrder, cell_tasks, longest_first, run_parallel,
                                           usable_cpus)
from neucf_hw.experiments.runner import ExperimentPlan
from neucf_hw.experiments.scenarios import load_builtin

REPO = Path(__file__).resolve().parents[2]
TABLES = ("tables.md", "tables.csv", "tables.json")
ARGS = ["experiments", "--scenario", "static_1", "--setups", "A,B", "--repeats", "1", "--plots", "none",
        "--no-progress"]


def _without_wall(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


@pytest.fixture(scope="module")
def jobs_1(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("jobs1") / "set"
    assert neucf([*ARGS, "--jobs", "1", "--out", str(out)]) == 0
    return out


def test_jobs_2_gives_the_same_tables_as_jobs_1(jobs_1, tmp_path, capsys) -> None:
    out = tmp_path / "set"
    assert neucf([*ARGS, "--jobs", "2", "--out", str(out)]) == 0
    for name in TABLES:
        assert (out / name).read_bytes() == (jobs_1 / name).read_bytes(), name
    one, two = (json.loads((d / "results.json").read_text()) for d in (jobs_1, out))
    assert [(r["setup"], r["controller"]) for r in two] == [("A", "neucf"), ("A", "polynomial"),
                                                            ("B", "neucf"), ("B", "polynomial")]  # the plan's order
    assert _without_wall(two) == _without_wall(one)
    for r in two:
        assert (out / r["trajectory"]).read_bytes() == (jobs_1 / r["trajectory"]).read_bytes()


def test_a_killed_workers_cell_runs_again(jobs_1, tmp_path, caplog) -> None:
    """The worker is killed (SIGKILL) while its first cell is half done: that cell's runs are
    dropped and it runs again on a new worker; the set comes out as if nothing happened. The
    worker keeps to the first usable CPU, and so does the one that replaces it."""
    killed, kept_to = [], []

    def progress(label: str) -> None:
        children = multiprocessing.active_children()
        assert len(children) == 1
        if usable_cpus():
            kept_to.append(os.sched_getaffinity(children[0].pid))
        if not killed:  # the first run came back: the worker is now on the cell's second run
            os.kill(children[0].pid, signal.SIGKILL)
            killed.append(children[0].pid)

    plan = ExperimentPlan([load_builtin("static_1")], repeats=1, setups={"A", "B"})
    with caplog.at_level(logging.WARNING, logger="neucf_hw.experiments.parallel"):
        records = run_parallel(plan, tmp_path / "set", jobs=1, progress=progress, plots="none")
    assert killed
    assert any("died" in rec.message and "static_1/A r1" in rec.message for rec in caplog.records)
    if usable_cpus():  # the first worker and the one that replaced it
        assert len(kept_to) >= 2 and all(cpus == {usable_cpus()[0]} for cpus in kept_to), kept_to
    assert _without_wall(records) == _without_wall(json.loads((jobs_1 / "results.json").read_text()))


def _children(pid: int) -> list[int]:
    out = []
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            fields = dict(line.split(":\t", 1) for line in status.read_text().splitlines() if ":\t" in line)
        except OSError:
            continue
        if fields.get("PPid", "").strip() == str(pid):
            out.append(int(status.parent.name))
    return out


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has ended (its parent, gone, no longer reaps it)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:200]
    except OSError:
        return "?"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the workers")
def test_ctrl_c_stops_every_worker_and_keeps_the_completed_runs(tmp_path) -> None:
    out = tmp_path / "set"
    proc = subprocess.Popen([sys.executable, "-m", "neucf_hw.cli.main", "experiments", "--scenario", "static_1",
                             "--repeats", "3", "--jobs", "2", "--out", str(out), "--no-progress", "--plots", "none"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
    results, deadline, workers = out / "results.json", time.monotonic() + 240, set()
    while time.monotonic() < deadline and proc.poll() is None:
        workers.update(_children(proc.pid))
        if results.exists() and len(json.loads(results.read_text())) >= 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    workers.update(_children(proc.pid))
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err and "completed runs are kept" in err, err
    assert len(workers) >= 2
    end = time.monotonic() + 10  # multiprocessing's helper processes leave when their pipe closes
    while time.monotonic() < end and [pid for pid in workers if _running(pid)]:
        time.sleep(0.2)
    alive = {pid: _cmdline(pid) for pid in workers if _running(pid)}
    assert not alive, f"still running: {alive}"
    assert not [f for f in Path("/dev/shm").glob("neucf-frames-*") if int(f.name.split("-")[2]) in workers]
    kept = json.loads(results.read_text())
    assert 2 <= len(kept) < 18 and len(kept) % 2 == 0  # whole cells only
    assert (out / "tables.md").is_file() and all((out / r["trajectory"]).is_file() for r in kept)


# A worker whose stop (SIGTERM) lands in a weakref callback, where Python cannot raise: before the
# fix it printed "Exception ignored ... Traceback" and ran on until the parent killed it.
def test_a_stop_that_lands_where_python_cannot_raise_is_delivered_again_quietly(signal_in_a_callback) -> None:
    code, out, err, seconds = signal_in_a_callback(
        "from neucf_hw.experiments import parallel\nparallel._stop_on_sigterm()\n"
        "try:\n    run_into_the_callback()\n    print('not stopped')\n"
        "except parallel._Stopped:\n    print('stopped')\n", signal.SIGTERM)
    assert out.strip() == "stopped" and code == 0, (out, err)
    assert seconds < 3.0  # the callback's sleep ends at the signal; the loop does not run on
    assert "Traceback" not in err and "Exception ignored" not in err, err


def test_each_worker_keeps_to_its_own_cpu_while_there_are_enough(monkeypatch) -> None:
    monkeypatch.setattr(parallel, "usable_cpus", lambda: [2, 5, 7])
    assert parallel.worker_cpus(2) == [2, 5]
    assert parallel.worker_cpus(3) == [2, 5, 7]
    assert parallel.worker_cpus(4) == [None] * 4  # more workers than CPUs: the kernel places them
    monkeypatch.setattr(parallel, "usable_cpus", lambda: [])  # a platform that cannot pin
    assert parallel.worker_cpus(1) == [None]


def test_plan_order_hands_cells_on_in_the_plans_order() -> None:
    sc = load_builtin("static_1")
    tasks = [CellTask(i, sc, "A", i + 1, ("neucf",)) for i in range(3)]
    kept = []
    order = PlanOrder(tasks, lambda task, result: kept.append((task.index, result)))
    order.run(tasks[2], "c")
    order.done(tasks[2])
    order.run(tasks[0], "a-lost")
    order.lost(tasks[0])
    assert kept == []
    order.run(tasks[0], "a")
    order.done(tasks[0])
    assert kept == [(0, "a")]  # cell 1 not done yet: cell 2 waits
    order.flush()  # an interruption: what completed is kept, in order
    assert kept == [(0, "a"), (2, "c")]


def test_cells_with_cues_are_handed_out_first_and_the_rest_in_the_plans_order() -> None:
    """Longest first: a cell with cues runs the pace setter's single reach as a third trial; the
    built-in set lists those cells last, where one of them ran alone while the other worker idled."""
    plan = ExperimentPlan([load_builtin("static_1"), load_builtin("switch_1")], repeats=2)
    tasks = cell_tasks(plan)
    first = longest_first(tasks)
    assert sorted(t.index for t in first) == [t.index for t in tasks]
    labels = [t.label for t in first]
    assert labels[:6] == [f"switch_1/{s} r{r}" for s in "ABC" for r in (1, 2)]
    assert labels[6:] == [f"static_1/{s} r{r}" for s in "ABC" for r in (1, 2)]
    setup = load_builtin("switch_1").setups[0]
    assert plan.cell_trials(setup) == 3 and ExperimentPlan([], controllers=("neucf",)).cell_trials(setup) == 1


def test_jobs_with_a_real_arm_is_refused(capsys, tmp_path) -> None:
    code = neucf(["experiments", "--arm", "kortex://admin:admin@127.0.0.1:1", "--camera", "x", "--calib", "y",
                  "--jobs", "2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "--jobs" in err and "Traceback" not in err


def test_a_cell_runs_the_single_reach_only_when_a_controller_takes_its_pace(monkeypatch) -> None:
    from types import SimpleNamespace

    from neucf_hw.experiments import runner

    trials = []

    def fake_trial(world, scenario, setup, repeat, controller, **kwargs):
        trials.append((controller, setup.has_cues))
        return SimpleNamespace(operating_time_s=20.0)

    monkeypatch.setattr(runner, "run_trial", fake_trial)
    sc = load_builtin("switch_1")
    for controllers in (("neucf", "polynomial"), ("neucf",)):
        trials.clear()
        kept = []
        runner.run_cell(None, ExperimentPlan([sc], controllers=controllers), sc, sc.setups[0], 1, kept.append)
        expected = [("neucf", True), ("neucf", False), ("polynomial", True)] if len(controllers) == 2 \
            else [("neucf", True)]
        assert trials == expected and len(kept) == len(controllers)


def test_a_ctrl_c_while_workers_start_is_held_then_handled_not_lost() -> None:
    """``_spawning`` blocks SIGINT while workers start (they are born with it blocked and then
    ignore it); in the parent it is handled once they have started. It used to be ignored there:
    a Ctrl-C in that window was lost and the set ran on to its end."""
    import threading

    got: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        with parallel._spawning():
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            time.sleep(0.05)
            assert got == []  # held while workers start
        time.sleep(0.01)
        assert got == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())  # unblocked again
