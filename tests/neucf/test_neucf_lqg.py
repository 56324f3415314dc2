"""Todorov SDN-LQG solver: equals LQR without noise, never increases cost, matches Monte Carlo."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from neucf_hw.neucf import PlantParams, lqr_gains, solve_lqg
from neucf_hw.neucf.lqg import backward_pass, expected_cost, forward_pass
from neucf_hw.neucf.plant import cost_matrices, lqg_problem, plant_matrices
from neucf_hw.neucf.policy import reach_gains, stop_gains


def test_zero_noise_equals_lqr() -> None:
    pp = PlantParams(motor_noise=0.0, horizon=60)
    sol = solve_lqg(lqg_problem(pp))
    A, B = plant_matrices(pp)
    Q, R = cost_matrices(pp)
    L, S = lqr_gains(A, B, Q, R)
    np.testing.assert_allclose(sol.L, L, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sol.Sx[0], S[0], rtol=1e-8, atol=1e-8)


def test_signal_dependent_noise_makes_gains_more_cautious_and_cost_monotone() -> None:
    pp = PlantParams(horizon=60)
    sol = solve_lqg(lqg_problem(pp))
    lqr = solve_lqg(lqg_problem(dataclasses.replace(pp, motor_noise=0.0)))
    assert sol.iterations > 2
    assert np.all(np.diff(sol.costs) <= 1e-9 * abs(sol.costs[0]))
    # position gain on the first step is smaller with SDN (moving hard is noisy)
    assert abs(sol.L[0][0, 0]) < abs(lqr.L[0][0, 0])


def test_expected_cost_matches_monte_carlo() -> None:
    pp = PlantParams(horizon=40, motor_noise=0.5)
    prob = lqg_problem(pp)
    x0 = np.zeros(10)
    x0[8:10] = [0.0, 10.0]
    prob = dataclasses.replace(prob, M0=np.outer(x0, x0))
    sol = solve_lqg(prob)
    A, B, H = prob.A, prob.B, prob.H
    rng = np.random.default_rng(0)
    n_trials, costs = 4000, []
    X = np.tile(x0, (n_trials, 1))
    Xh = X.copy()
    total = np.zeros(n_trials)
    for t in range(pp.horizon):
        U = -Xh @ sol.L[t].T
        total += np.einsum("ij,jk,ik->i", U, prob.R, U) + np.einsum("ij,jk,ik->i", X, prob.Q[t], X)
        Y = X @ H.T + rng.standard_normal((n_trials, prob.D0.shape[1])) @ prob.D0.T
        eps = rng.standard_normal((n_trials, prob.C.shape[0]))
        noise = sum(eps[:, [i]] * (U @ prob.C[i].T) for i in range(prob.C.shape[0]))
        Xh = Xh @ A.T + U @ B.T + (Y - Xh @ H.T) @ sol.K[t].T
        X = X @ A.T + U @ B.T + noise
    total += np.einsum("ij,jk,ik->i", X, prob.Q[-1], X)
    costs = total
    assert np.mean(costs) == pytest.approx(sol.cost, rel=0.05)


def test_passes_are_consistent() -> None:
    prob = lqg_problem(PlantParams(horizon=30))
    sol = solve_lqg(prob)
    K = forward_pass(prob, sol.L)
    L, Sx, Se, s = backward_pass(prob, K)
    assert expected_cost(prob, Sx, Se, s) == pytest.approx(sol.cost, rel=1e-6)


def test_gains_cached_once_per_parameter_set() -> None:
    pp = PlantParams(horizon=33)
    before = reach_gains.cache_info()
    g1 = reach_gains(pp)
    g2 = reach_gains(PlantParams(horizon=33))
    after = reach_gains.cache_info()
    assert g1 is g2
    assert after.misses == before.misses + 1
    s1 = stop_gains(pp, 20, 1e-5, 80.0)
    assert stop_gains(pp, 20, 1e-5, 80.0) is s1
    assert np.allclose(s1.L0[:, :2], 0.0)  # braking law ignores position: no pull-back


def test_gains_are_direction_independent() -> None:
    """Decoupled identical per-axis blocks: the same law serves every direction."""
    L0 = reach_gains(PlantParams(horizon=33)).L0
    np.testing.assert_allclose(L0[0, 0::2], L0[1, 1::2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(L0[0, 1::2], 0.0, atol=1e-9)


def test_bad_problem_rejected() -> None:
    prob = lqg_problem(PlantParams(horizon=10))
    with pytest.raises(ValueError, match="R"):
        solve_lqg(dataclasses.replace(prob, R=np.eye(3)))
    with pytest.raises(ValueError, match="dt"):
        PlantParams(dt=0.05).validate()
