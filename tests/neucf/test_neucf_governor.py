"""Arm-feasibility governor and the ring-rotated neuron goals (pure functions)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from neucf_hw.neucf import NeuCFParams
from neucf_hw.neucf.governor import GovernorParams, braking_envelope, rate_limit
from neucf_hw.neucf.policy import neuron_goals

RAD = math.radians(1.0)


def test_braking_envelope_caps_only_the_approach_speed() -> None:
    pos, goal = np.zeros(2), np.array([0.0, 8.0])
    v = np.array([3.0, 10.0])
    out = braking_envelope(v, pos, goal, brake_accel=2.5, lag_s=0.0)
    assert out[1] == pytest.approx(math.sqrt(2 * 2.5 * 8.0))  # along the goal direction: capped
    assert out[0] == pytest.approx(3.0)  # across: kept
    # far away or moving away: untouched
    np.testing.assert_array_equal(braking_envelope(v, pos, np.array([0.0, 40.0]), 2.5, 0.0), v)
    np.testing.assert_array_equal(braking_envelope(-v, pos, goal, 2.5, 0.0), -v)
    # the lag allowance makes it brake earlier
    assert braking_envelope(v, pos, goal, 2.5, 0.2)[1] < out[1]


def test_envelope_speed_profile_stops_on_the_goal() -> None:
    """Following the envelope with a constant-deceleration arm ends on the goal, not past it."""
    dt, a = 0.025, 2.5
    p, v, goal = np.zeros(2), np.array([0.0, 8.0]), np.array([0.0, 20.0])
    for _ in range(2000):
        cmd = rate_limit(braking_envelope(v, p, goal, a, 0.05), v, 3.0, dt)
        v = cmd
        p = p + v * dt
    assert abs(p[1] - 20.0) < 0.3 and p[1] <= 20.0 + 1e-6


def test_rate_limit_bounds_the_change_and_steers_first() -> None:
    prev = np.array([0.0, 5.0])
    want = np.array([5.0, 10.0])
    out = rate_limit(want, prev, 3.0, 0.025)
    assert np.hypot(*(out - prev)) == pytest.approx(3.0 * 0.025)
    np.testing.assert_allclose((out - prev) / np.hypot(*(out - prev)), (want - prev) / np.hypot(*(want - prev)))
    np.testing.assert_array_equal(rate_limit(prev + 0.01, prev, 3.0, 0.025), prev + 0.01)  # small: exact
    # goal along +x: the change across it (y) is served first, up to the steering budget
    toward = np.array([1.0, 0.0])
    out = rate_limit(np.array([5.0, 0.0]), prev, 3.0, 0.025, toward, steer_accel=5.0)
    assert out[1] == pytest.approx(5.0 - 5.0 * 0.025)  # all of the steering budget on y
    assert out[0] == pytest.approx(0.0)  # nothing left for speeding up along x
    out = rate_limit(np.array([5.0, 4.99]), prev, 3.0, 0.025, toward, steer_accel=5.0)
    assert out[1] == pytest.approx(4.99) and 0 < out[0] < 3.0 * 0.025
    np.testing.assert_array_equal(rate_limit(want, prev, 0.0, 0.025), want)  # 0 = off


def test_governor_params_validated() -> None:
    with pytest.raises(ValueError, match="GovernorParams"):
        NeuCFParams(governor=GovernorParams(rate_accel_cm_s2=-1.0)).validate()
    with pytest.raises(ValueError, match="continuation"):
        NeuCFParams(continuation_threshold=0.5).validate()
    with pytest.raises(ValueError, match="plant_time_scale"):
        NeuCFParams(plant_time_scale=2.0).validate()


def test_neuron_goals_in_front_are_direction_codes() -> None:
    pos = np.array([26.0, 4.0])
    tgt = np.array([[27.0, 35.0]])
    theta = math.degrees(math.atan2(31.0, 1.0))
    goals = neuron_goals(pos, tgt, np.array([theta]), 181, RAD)
    r = math.dist(pos, tgt[0])
    phis = np.radians(np.arange(181.0))
    ring = (np.arange(181) - theta + 90.5) % 181 - 90.5
    near = np.abs(ring) < 60  # away from the ring's wrap every neuron codes its own direction
    expect = pos + r * np.stack([np.cos(phis), np.sin(phis)], axis=1)
    np.testing.assert_allclose(goals[near], expect[near], atol=1e-9)
    np.testing.assert_allclose(goals[round(theta)], tgt[0], atol=0.3)


def test_neuron_goals_for_a_target_behind_the_hand() -> None:
    """A target below the hand is encoded at a field edge; the edge neuron still aims at it, and
    the goals do not jump when its encoding flips from one edge to the other (the ring joins them)."""
    pos = np.array([20.0, 30.0])
    tgt = np.array([[21.0, 25.0]])  # below-right: true direction -79 deg, encoded at 0
    g0 = neuron_goals(pos, tgt, np.array([0.0]), 181, RAD)
    np.testing.assert_allclose(g0[0], tgt[0], atol=1e-9)
    # the same neuron, the target encoded at the other edge (180): ring offset 1 neuron = 1 deg
    g180 = neuron_goals(pos, tgt, np.array([180.0]), 181, RAD)
    assert math.dist(g180[0], tgt[0]) < 0.1 and math.dist(g180[180], tgt[0]) < 1e-9
    # two targets: every neuron aims at the one nearer on the ring
    two = neuron_goals(pos, np.array([[30.0, 30.0], [10.0, 30.0]]), np.array([0.0, 180.0]), 181, RAD)
    assert math.dist(two[10], (30.0, 30.0)) < 2.0 and math.dist(two[170], (10.0, 30.0)) < 2.0
