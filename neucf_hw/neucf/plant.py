"""The muscle-like planar plant of the reach controllers and its LQG problem.

State x = [px, py, vx, vy, fx, fy, gx, gy, Tx, Ty]: hand position (cm), velocity, force,
muscle activation, and the goal T carried in the state (so the cost is a quadratic form in x).
Per axis, in model time (see MODEL.md for the mapping to real time):

    p <- p + dt v,   v <- v + dt/m f,   f <- (1 - dt/tau2) f + dt/tau2 g,   g <- (1 - dt/tau1) g + dt/tau1 u
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .lqg import LQGProblem

Array = NDArray[np.float64]

N_STATE = 10
N_CTRL = 2
POS = slice(0, 2)
VEL = slice(2, 4)
FORCE = slice(4, 6)
ACT = slice(6, 8)
GOAL = slice(8, 10)


@dataclass(frozen=True)
class PlantParams:
    """Reference values: reach plant of the 2015 code (neucf_model.md section 4.1-4.2)."""

    dt: float = 0.005  # model seconds per plant step
    mass: float = 1.0
    tau1: float = 0.04  # activation filter, model s
    tau2: float = 0.04  # force filter, model s
    horizon: int = 100  # steps
    effort: float = 0.001  # r; R = r/N * I
    motor_noise: float = 1.5  # c, signal-dependent noise scale (per axis)
    obs_noise: tuple[float, float, float] = (0.01, 0.1, 0.5)  # std of p, v, f observations
    nominal_distance_cm: float = 30.0  # reach length the SDN gains are solved for

    def validate(self) -> None:
        for name in ("dt", "mass", "tau1", "tau2", "effort", "nominal_distance_cm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PlantParams.{name} must be > 0, got {getattr(self, name)}")
        if self.horizon < 2:
            raise ValueError(f"PlantParams.horizon must be >= 2 steps, got {self.horizon}")
        if self.motor_noise < 0 or min(self.obs_noise) < 0:
            raise ValueError("PlantParams noise scales must be >= 0")
        if self.dt >= min(self.tau1, self.tau2):
            raise ValueError("PlantParams.dt must be smaller than tau1 and tau2 (stable Euler step)")


def plant_matrices(p: PlantParams) -> tuple[Array, Array]:
    """Discrete (A, B) of the full 10-state plant."""
    a1 = np.array(
        [
            [1.0, p.dt, 0.0, 0.0],
            [0.0, 1.0, p.dt / p.mass, 0.0],
            [0.0, 0.0, 1.0 - p.dt / p.tau2, p.dt / p.tau2],
            [0.0, 0.0, 0.0, 1.0 - p.dt / p.tau1],
        ]
    )
    b1 = np.array([0.0, 0.0, 0.0, p.dt / p.tau1])
    A = np.eye(N_STATE)
    A[:8, :8] = np.kron(a1, np.eye(2))  # interleaved x/y ordering
    B = np.zeros((N_STATE, N_CTRL))
    B[:8, :] = np.kron(b1[:, None], np.eye(2))
    return A, B


def cost_matrices(p: PlantParams) -> tuple[Array, Array]:
    """Q (N+1, n, n): zero except the final (p-T)^2 + v^2 + f^2 + g^2; R = r/N I."""
    n, N = N_STATE, p.horizon
    QN = np.zeros((n, n))
    QN[2:8, 2:8] = np.eye(6)
    E = np.zeros((2, n))  # p - T
    E[:, POS] = np.eye(2)
    E[:, GOAL] = -np.eye(2)
    QN += E.T @ E
    Q = np.zeros((N + 1, n, n))
    Q[N] = QN
    R = np.eye(N_CTRL) * p.effort / N
    return Q, R


def direction_averaged_moment(distance: float) -> Array:
    """E[x0 x0'] for a hand at rest at the origin with goal at `distance` in a uniformly random
    direction. Averaging over directions makes the SDN solution the same for every direction."""
    M = np.zeros((N_STATE, N_STATE))
    M[GOAL, GOAL] = np.eye(2) * (distance**2 / 2.0)
    return M


def lqg_problem(p: PlantParams) -> LQGProblem:
    p.validate()
    A, B = plant_matrices(p)
    Q, R = cost_matrices(p)
    n = N_STATE
    # Per-axis signal-dependent noise: x-noise scales with u_x, y-noise with u_y.
    C = np.zeros((2, n, 2))
    for i in range(2):
        C[i][:, i] = p.motor_noise * B[:, i]
    H = np.zeros((6, n))
    H[:, :6] = np.eye(6)
    sp, sv, sf = p.obs_noise
    D0 = np.diag([sp, sp, sv, sv, sf, sf])
    return LQGProblem(
        A=A,
        B=B,
        H=H,
        Q=Q,
        R=R,
        C=C,
        D=np.zeros((0, 6, n)),
        C0=np.zeros((n, 1)),
        D0=D0,
        E0=np.zeros((n, 1)),
        M0=direction_averaged_moment(p.nominal_distance_cm),
        S0=np.zeros((n, n)),
    )
