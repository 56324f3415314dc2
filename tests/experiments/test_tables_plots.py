"""Tables from synthetic records; plots write non-empty PNGs."""
from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from neucf_hw.experiments import plots, tables

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic_records():
    rng = np.random.default_rng(3)
    recs = []
    for scen in ("static_1", "static_2", "stop", "switch_1", "switch_2"):
        for ctrl in ("neucf", "polynomial"):
            for setup in "ABC":
                for rep in range(3):
                    t = np.linspace(0, 27.5, 800)
                    u = t / 27.5
                    s = 3 * u**2 - 2 * u**3
                    x = 26 + 1 * s + rng.normal(0, 0.01, t.size)
                    y = 4 + 31 * s + rng.normal(0, 0.01, t.size)
                    m = tables.compute_record_metrics(t, x, y, (27.0, 35.0))
                    m.update(scenario=scen, setup=setup, repeat=rep, controller=ctrl, target_cm=[27.0, 35.0],
                             stopped=scen == "stop", trajectory="x.csv")
                    recs.append(m)
    return recs


@pytest.fixture(scope="module")
def records():
    return synthetic_records()


def test_tables_layout(records):
    ts = tables.build_tables(records)
    assert [t.spec.name for t in ts] == ["table_I_static", "table_II_stop", "table_III_switch"]
    t1 = ts[0]
    assert t1.columns == [("static_1", "neucf"), ("static_1", "polynomial"), ("static_2", "neucf"),
                          ("static_2", "polynomial")]
    assert t1.n_trials == [9, 9, 9, 9]
    path = next(r for r in t1.rows if r.spec.key == "path_length_cm").cells[0]
    expect = np.mean([r["path_length_cm"] for r in records if (r["scenario"], r["controller"]) == ("static_1", "neucf")])
    assert path.mean == pytest.approx(expect) and path.n == 9
    acc = next(r for r in ts[1].rows if r.spec.key == "accel_mean").cells[0]
    sds = [r["accel_sd"] for r in records if (r["scenario"], r["controller"]) == ("stop", "neucf")]
    assert acc.sd == pytest.approx(np.mean(sds))  # pooled within-trajectory sd
    md = tables.to_markdown(t1, with_paper=True)
    assert "| Controller | NeuCF | Polynomial | NeuCF | Polynomial |" in md
    assert "(paper 31.02)" in md and "X Error (cm)" in md


def test_error_derived_from_final_and_target():
    recs = [{"scenario": "static_1", "controller": "neucf", "target_cm": [27, 35], "final_cm": [27.5, 34.0]}]
    t1 = tables.build_tables(recs)[0]
    ex = t1.rows[0].cells[0]
    assert ex.mean == pytest.approx(0.5) and ex.n == 1 and t1.rows[0].cells[1].n == 0
    assert "n/a" in tables.to_markdown(t1)


def test_bad_record_and_other_controllers():
    with pytest.raises(ValueError, match="controller"):
        tables.build_tables([{"scenario": "stop"}])
    # a third controller's runs are kept in results.json but not in the paper's two-column tables
    assert tables.build_tables([{"scenario": "stop", "controller": "pid"}]) == []


def test_write_tables(records, tmp_path):
    md, c, j = tables.write_tables(records, tmp_path)
    assert md.read_text().count("**Experimental results") == 3
    rows = list(csv.DictReader(io.StringIO(c.read_text())))
    assert {r["table"] for r in rows} == {"table_I_static", "table_II_stop", "table_III_switch"}
    data = json.loads(j.read_text())
    assert len(data) == len(rows)


def _png(p):
    b = p.read_bytes()
    assert b[:8] == PNG_MAGIC and len(b) > 5000
    return p


def test_plots(tmp_path):
    t = np.linspace(0, 27.5, 300)
    s = 3 * (t / 27.5) ** 2 - 2 * (t / 27.5) ** 3
    traj = {"Polynomial": (t, 26 + s, 4 + 31 * s), "NeuCF": (t, 26 + s + 0.3 * np.sin(np.pi * s), 4 + 31 * s)}
    _png(plots.plot_xy_time(traj, tmp_path / "xy.png", title="static_1", markers={"target onset": 0.5}))
    _png(plots.plot_paths_topdown({k: (v[1], v[2]) for k, v in traj.items()}, tmp_path / "top.png",
                                  beacons=[("target", (27, 35), "1"), ("stop", (10, 20), "2")]))
    tt = np.linspace(0, 36, 360)
    d = np.linspace(0, 180, 181)
    act = np.exp(-((d[:, None] - 88) ** 2) / 50) * np.clip((tt[None, :] - 2) / 5, 0, 1)
    marks = {"target onset": 1.0, "movement onset": 4.0, "switch cue": 13.0}
    _png(plots.plot_activity(act, tt, tmp_path / "act.png", markers=marks))
    _png(plots.plot_activity(act, tt, tmp_path / "act3d.png", markers=marks, surface=True))
    with pytest.raises(ValueError, match="activity must be"):
        plots.plot_activity(act[:, :10], tt, tmp_path / "bad.png")
