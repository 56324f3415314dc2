"""Direction-specific optimal policies, their blend, and the cached gains they share.

Every neuron j owns the controller toward p_j = p + r_j [cos phi_j, sin phi_j]. Plant, horizon and
cost are the same for all j and the goal is carried in the state, so (with the direction-averaged
SDN moment, plant.direction_averaged_moment) one gain matrix serves all 181 controllers:

    u_j = -L (x with goal p_j) = -L_body x_body - L_goal p_j

Receding horizon: the plan is re-made from the current state at every step, so only the first gain
L_0 of the N-step solution is ever applied (a time-invariant law). It is solved once per parameter
set and cached.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .lqg import LQGSolution, solve_lqg
from .plant import ACT, FORCE, GOAL, N_STATE, VEL, PlantParams, lqg_problem

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ControllerGains:
    """First-step gain and cost-to-go of one receding-horizon controller."""

    L0: Array  # (2, 10)
    Sx0: Array  # (10, 10) cost-to-go matrix on the state estimate at the plan start
    solution: LQGSolution

    @property
    def L_body(self) -> Array:
        return self.L0[:, :8]

    @property
    def L_goal(self) -> Array:
        return self.L0[:, GOAL]


@functools.lru_cache(maxsize=16)
def reach_gains(plant: PlantParams) -> ControllerGains:
    """SDN-LQG reach controller (terminal (p-T)^2 + v^2 + f^2 + g^2, effort r/N)."""
    sol = solve_lqg(lqg_problem(plant))
    return ControllerGains(L0=sol.L[0].copy(), Sx0=sol.Sx[0].copy(), solution=sol)


@functools.lru_cache(maxsize=16)
def stop_gains(plant: PlantParams, horizon: int, effort: float, nominal_speed: float) -> ControllerGains:
    """Braking controller: same plant and solver, terminal cost on v, f, g only (position free),
    so it brings the hand to rest wherever that happens: a zero-displacement goal."""
    pp = dataclasses.replace(plant, horizon=horizon, effort=effort)
    prob = lqg_problem(pp)
    Q = np.zeros_like(prob.Q)
    for sl in (VEL, FORCE, ACT):
        Q[-1][sl, sl] = np.eye(2)
    M0 = np.zeros((N_STATE, N_STATE))
    M0[VEL, VEL] = np.eye(2) * nominal_speed**2 / 2.0
    sol = solve_lqg(dataclasses.replace(prob, Q=Q, M0=M0))
    return ControllerGains(L0=sol.L[0].copy(), Sx0=sol.Sx[0].copy(), solution=sol)


def neuron_directions(size: int) -> Array:
    """Preferred direction of each neuron, radians: 0 .. pi (neuron i = i degrees for 181)."""
    return np.linspace(0.0, np.pi, size)


def neuron_goals(position: Array, targets: Array, centres: Array, size: int, rad_per_neuron: float) -> Array:
    """(size, 2) goals: neuron j aims at the target k nearest to it on the field ring, rotated about
    the hand by the ring offset (j - c_k) (c_k = the target's encoded direction, neuron units).

    For a target in front (c_k its true direction) this is p + r_k [cos phi_j, sin phi_j], the
    notes' "target encoded by neuron j". For a target behind the hand (encoded at the field edge)
    the bump centre's goal is still the target itself, and since the ring joins 0 and 180 deg the
    goals stay continuous when such a target's encoding jumps from one edge to the other.
    """
    off = np.arange(size)[:, None] - centres[None, :]
    off = (off + size / 2.0) % size - size / 2.0  # signed ring offset, neuron units
    k = np.argmin(np.abs(off), axis=1)
    ang = off[np.arange(size), k] * rad_per_neuron
    rel = targets[k] - position[None, :]
    c, s = np.cos(ang), np.sin(ang)
    return position[None, :] + np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], axis=1)


def relative_desirability(activity: Array, threshold: float) -> Array:
    """nu_j = f_j / sum_{k in A} f_k over the active set A = {f > threshold}; zero elsewhere."""
    nu = np.where(activity > threshold, activity, 0.0)
    total = nu.sum()
    return nu / total if total > 0 else nu


def blended_command(gains: ControllerGains, x: Array, goals: Array, nu: Array) -> Array:
    """u = sum_j nu_j u_j over the active neurons (nu sums to 1 on them)."""
    idx = np.flatnonzero(nu)
    if idx.size == 0:
        raise ValueError("blended_command needs at least one active neuron")
    u_body = -gains.L_body @ x[:8]
    U = u_body[None, :] - goals[idx] @ gains.L_goal.T  # (|A|, 2) per-neuron commands
    return nu[idx] @ U


def costs_to_go(gains: ControllerGains, x: Array, goals: Array) -> Array:
    """x_j' Sx0 x_j for every neuron's goal: the expected cost of controller j from the current state."""
    S = gains.Sx0
    xb = x.copy()
    xb[GOAL] = 0.0
    a = xb @ S @ xb
    b = 2.0 * goals @ (S[GOAL, :] @ xb)
    c = np.einsum("ji,ik,jk->j", goals, S[GOAL, GOAL], goals)
    return a + b + c
