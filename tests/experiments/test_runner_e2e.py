"""End to end: `neucf run` on the embedded lockstep emulator, through sockets, camera and driver."""
from __future__ import annotations

import json
import math

import pytest

from neucf_hw.cli.main import main as neucf

REQUIRED = {"scenario", "setup", "repeat", "controller", "target_cm", "final_cm", "error_cm", "path_length_cm", "r2",
            "peak_speed_cm_s", "stopped", "duration_s", "trajectory"}


@pytest.fixture(scope="module")
def static_1_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("neucf_run")
    assert neucf(["run", "--setups", "A", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_run_writes_results_tables_and_plots(static_1_run):
    out, records = static_1_run
    assert {r["controller"] for r in records} == {"neucf", "polynomial"}
    for r in records:
        assert REQUIRED <= set(r)
        assert (out / r["trajectory"]).is_file()
        assert len(r["error_cm"]) == 2
    assert (out / "tables.md").read_text().count("static_1") >= 1
    pngs = list((out / "plots").glob("*.png"))
    assert any("activity" in p.name for p in pngs) and any("paths" in p.name for p in pngs)
    assert all(p.stat().st_size > 5000 for p in pngs)


def test_static_1_meets_the_paper_criteria(static_1_run):
    _, records = static_1_run
    by = {r["controller"]: r for r in records}
    neucf_rec, poly = by["neucf"], by["polynomial"]
    for r in records:
        assert r["target_cm"] == [27.0, 35.0]
        assert math.hypot(*r["error_cm"]) < 1.0, r["error_cm"]
        assert r["r2"] > 0.99
        assert r["peak_speed_cm_s"] <= 25.0
        assert not r["stopped"]
    assert neucf_rec["path_length_cm"] <= 1.05 * poly["path_length_cm"]
