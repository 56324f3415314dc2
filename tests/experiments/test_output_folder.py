"""The output folder of a set: ``--force`` replaces the set it holds only once the new set keeps a
run; a start that fails before that, or is killed, leaves the old set as it was."""
from __future__ import annotations

from pathlib import Path

import pytest

from neucf_hw.experiments.records import (ASIDE, ResultsStore, Trajectory, TrialResult, prepare_out_dir,
                                          restore_set_aside)

OLD = {"results.json": "[{\"old\": 1}]", "tables.md": "old tables", "neucf.log": "old log",
       "trajectories/static_1_A_r0_neucf.csv": "t_s\n0\n", "plots/static_1_A.png": "png"}


def old_set(out: Path) -> None:
    for rel, text in OLD.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)


def files_of(out: Path) -> dict[str, str]:
    return {str(p.relative_to(out)): p.read_text() for p in sorted(out.rglob("*")) if p.is_file()}


def a_result() -> TrialResult:
    tr = Trajectory()
    for i in range(5):
        tr.add(0.1 * i, (10.0 + i, 5.0), (1.0, 0.0), (1.0, 0.0), "move")
    return TrialResult("static_2", "B", 0, "cubic", tr, (14.0, 5.0), False, 0.0, 0.4, [], 0.0, 1, 0.5)


def test_force_sets_the_old_set_aside_until_the_first_run_is_kept(tmp_path) -> None:
    out = tmp_path / "set"
    old_set(out)
    prepare_out_dir(out, force=True)
    assert files_of(out / ASIDE) == OLD and not (out / "results.json").exists()
    ResultsStore(out).add(a_result())
    assert not (out / ASIDE).exists()
    assert sorted(files_of(out)) == ["results.json", "trajectories/static_2_B_r0_cubic.csv"]


def test_a_replacement_that_kept_no_run_gives_the_old_set_back(tmp_path) -> None:
    out = tmp_path / "set"
    old_set(out)
    prepare_out_dir(out, force=True)
    (out / "neucf.log").write_text("the failed start's log")
    assert restore_set_aside(out)
    assert files_of(out) == OLD


def test_a_killed_replacement_is_undone_by_the_next_start(tmp_path) -> None:
    """Killed (no Python left to restore it) before its first run: the next start puts the old set
    back first, and then refuses to replace it without --force."""
    from neucf_hw.experiments.records import OutputFolderError

    out = tmp_path / "set"
    old_set(out)
    prepare_out_dir(out, force=True)
    with pytest.raises(OutputFolderError, match="--force"):
        prepare_out_dir(out)
    assert files_of(out) == OLD
