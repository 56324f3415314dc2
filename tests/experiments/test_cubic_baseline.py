"""Cubic polynomial baseline: analytic plan, closed-loop runs on a perfect velocity integrator."""
from __future__ import annotations

import math

import numpy as np
import pytest

from neucf_hw.control import EndEffectorState
from neucf_hw.baseline.cubic import (PolynomialController, cubic_time_scaling,
                                     cubic_with_initial_velocity)
from neucf_hw.beacons import BeaconKind, BeaconState, Visibility

T_KIND, S_KIND = BeaconKind.TARGET, BeaconKind.STOP


def beacon(i, kind, pos, present=True):
    vis = Visibility.STATIONARY if present else Visibility.DISAPPEARED
    return BeaconState(i, kind, vis, (0.0, 0.0), pos, 0.0)


def run(ctrl, scene, t_end=36.0, dt=0.02, start=(26.0, 4.0), lag=0.0):
    """Integrate the commanded velocity (optionally through a first-order lag of time constant lag)."""
    p, v = np.array(start, float), np.zeros(2)
    log = []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        out = ctrl.step(scene(t), EndEffectorState(tuple(p), tuple(v)), t)
        cmd = np.array(out.velocity_cm_s)
        v = cmd if lag == 0 else v + (cmd - v) * dt / lag
        log.append((t, p[0], p[1], math.hypot(*cmd), out.phase, out.target_id))
        p = p + v * dt
    return log


def test_time_scaling_boundary_conditions():
    T = 27.5
    s, ds, dds = cubic_time_scaling(np.array([0.0, T / 2, T]), T)
    assert s == pytest.approx([0.0, 0.5, 1.0])
    assert ds[0] == 0 and ds[2] == pytest.approx(0.0) and ds[1] == pytest.approx(1.5 / T)
    assert dds[0] == pytest.approx(6 / T**2)


def test_cubic_with_initial_velocity_boundary():
    seg = cubic_with_initial_velocity(2.0, (26, 10), (1.0, 2.0), (40, 30), 12.0)
    p, v = seg.state(2.0)
    assert p == pytest.approx([26, 10]) and v == pytest.approx([1, 2])
    p, v = seg.state(14.0 - 1e-12)
    assert p == pytest.approx([40, 30]) and v == pytest.approx([0, 0], abs=1e-9)


def test_speed_stretch():
    seg = cubic_with_initial_velocity(0, (26, 4), (0, 0), (27, 35), 1.0, max_speed=22.5)
    assert seg.T == pytest.approx(1.5 * math.hypot(1, 31) / 22.5)
    seg = cubic_with_initial_velocity(0, (26, 4), (10, 0), (6, 40), 1.0, max_speed=22.5)
    assert seg.peak_speed() <= 22.5 * (1 + 1e-9) and seg.T > 1.0


def test_static_reach_is_the_cubic():
    ctrl = PolynomialController(27.5)
    log = run(ctrl, lambda t: [beacon(1, T_KIND, (27.0, 35.0)), beacon(2, T_KIND, (9.0, 36.0))])
    t, x, y = (np.array([r[i] for r in log]) for i in range(3))
    assert log[-1][4] == "reached" and log[-1][5] == 1  # nearest target
    assert math.hypot(x[-1] - 27, y[-1] - 35) < 0.01
    s, _, _ = cubic_time_scaling(t, 27.5)
    assert np.max(np.abs(y - (4 + 31 * s))) < 0.05  # follows the paper's time scaling
    assert max(r[3] for r in log) == pytest.approx(1.5 * math.hypot(1, 31) / 27.5, rel=0.02)


def test_short_duration_is_stretched_under_25_cm_s():
    ctrl = PolynomialController(0.5)
    log = run(ctrl, lambda t: [beacon(1, T_KIND, (6.0, 40.0))], t_end=6.0, dt=0.005, lag=0.05)
    assert max(r[3] for r in log) <= 25.0 + 1e-9
    assert log[-1][4] == "reached"


def _switch_scene(t):
    return ([beacon(1, T_KIND, (14.0, 34.0)), beacon(2, T_KIND, (40.0, 38.0))] if t < 13
            else [beacon(1, T_KIND, (14.0, 34.0), present=False), beacon(2, T_KIND, (40.0, 38.0))])


def test_switch_replans_rest_to_rest_as_the_paper():
    ctrl = PolynomialController(27.5, first_leg_s=20.0)
    log = run(ctrl, _switch_scene)
    k = next(i for i, r in enumerate(log) if r[5] == 2)  # the first step of the new plan
    assert log[k - 1][3] > 1.0 and log[k][3] < 0.05  # the new cubic starts at rest
    assert log[-1][4] == "reached" and math.hypot(log[-1][1] - 40, log[-1][2] - 38) < 0.5
    # the first leg ran in its own (single-reach) time: 20 s, not the whole 27.5 s budget
    s, _, _ = cubic_time_scaling(np.array([6.0]), 20.0)
    y6 = next(r[2] for r in log if abs(r[0] - 6.0) < 1e-9)
    assert y6 == pytest.approx(4 + 30 * s[0], abs=0.05)


def test_switch_replans_with_continuous_velocity():
    ctrl = PolynomialController(27.5, replan_from="velocity")
    log = run(ctrl, _switch_scene)
    ids = [r[5] for r in log]
    assert ids[0] == 1 and ids[-1] == 2 and log[-1][4] == "reached"
    speeds = np.array([r[3] for r in log])
    assert np.max(np.abs(np.diff(speeds))) < 0.05  # no velocity jump at the switch
    assert math.hypot(log[-1][1] - 40, log[-1][2] - 38) < 0.5
    assert log[-1][0] >= 27.5  # total time budget kept (remaining time used for the new segment)


def test_moved_target_triggers_replan():
    ctrl = PolynomialController(20.0)
    log = run(ctrl, lambda t: [beacon(1, T_KIND, (27.0, 35.0) if t < 8 else (38.0, 30.0))], t_end=30)
    assert math.hypot(log[-1][1] - 38, log[-1][2] - 30) < 0.5 and log[-1][5] == 1


def test_stop_decelerates_without_reversal():
    ctrl = PolynomialController(27.5, stop_decel_cm_s2=0.5, stop_time_s=0.0)
    scene = lambda t: [beacon(1, T_KIND, (27.0, 35.0))] + ([beacon(2, S_KIND, (10.0, 20.0))] if t >= 13 else [])
    log = run(ctrl, scene)
    phases = [r[4] for r in log]
    assert "stopping" in phases and phases[-1] == "stopped"
    speeds = np.array([r[3] for r in log])
    i0 = phases.index("stopping")
    assert np.all(np.diff(speeds[i0:]) <= 1e-12)  # monotone deceleration
    y = np.array([r[2] for r in log])
    assert np.all(np.diff(y) >= -1e-12)  # never reverses
    acc = np.abs(np.diff(speeds[i0:])) / 0.02
    assert np.max(acc) <= 0.5 + 1e-6
    assert 10 < y[-1] < 30 and speeds[-1] == 0
    stop_t = log[phases.index("stopped")][0] - log[i0][0]
    assert stop_t == pytest.approx(2 * speeds[i0 - 1] / 0.5, abs=0.05)  # Ts = 2 u0 / a_max


def test_default_stop_lasts_stop_time():
    ctrl = PolynomialController(27.5)
    scene = lambda t: [beacon(1, T_KIND, (27.0, 35.0))] + ([beacon(2, S_KIND, (10.0, 20.0))] if t >= 13 else [])
    log = run(ctrl, scene)
    phases = [r[4] for r in log]
    dur = log[phases.index("stopped")][0] - log[phases.index("stopping")][0]
    assert dur == pytest.approx(2.0, abs=0.03)


def test_waiting_then_stop_before_motion():
    ctrl = PolynomialController(10.0)
    out = ctrl.step([], EndEffectorState((26, 4), (0, 0)), 0.0)
    assert out.phase == "waiting" and out.velocity_cm_s == (0.0, 0.0)
    out = ctrl.step([beacon(2, S_KIND, (10, 20))], EndEffectorState((26, 4), (0, 0)), 0.1)
    assert out.phase == "stopped"


def test_lost_target_without_replacement_stops_then_waits():
    ctrl = PolynomialController(20.0)
    log = run(ctrl, lambda t: [beacon(1, T_KIND, (27.0, 35.0), present=t < 8)], t_end=20)
    assert log[-1][4] == "waiting" and log[-1][3] == 0


@pytest.mark.parametrize("kw", [{"duration_s": 0}, {"duration_s": 10, "plan_speed_fraction": 1.5},
                                {"duration_s": 10, "stop_decel_cm_s2": -1}])
def test_bad_arguments(kw):
    with pytest.raises(ValueError):
        PolynomialController(**kw)
