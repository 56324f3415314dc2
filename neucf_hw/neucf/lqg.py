"""Finite-horizon LQG with signal-dependent noise (Todorov 2005), and plain LQR.

Written from the equations of E. Todorov, "Stochastic optimal control and estimation methods
adapted to the noise characteristics of the sensorimotor system", Neural Computation 17 (2005).

System (t = 0 .. N-1 controls, states x_0 .. x_N):

    x_{t+1} = A x_t + B u_t + xi_t + sum_i eps_i C_i u_t          (control-dependent noise)
    y_t     = H x_t + omega_t + sum_i eps_i D_i x_t                (state-dependent obs. noise)
    xh_{t+1} = A xh_t + B u_t + K_t (y_t - H xh_t) + eta_t          (estimator)
    u_t     = -L_t xh_t
    cost    = sum_{t=0}^{N} x_t' Q_t x_t + sum_{t=0}^{N-1} u_t' R u_t

with Cov(xi) = C0 C0', Cov(omega) = D0 D0', Cov(eta) = E0 E0'. The optimal (L, K) are found by
alternating a backward pass (feedback gains for fixed filter gains) and a forward pass (filter
gains for fixed feedback gains); each pass cannot increase the expected cost.

The initial estimate enters only through its second moment M0 = E[xh_0 xh_0'], so a caller may
pass a moment averaged over many initial states (the NeuCF controller averages over reach
directions, which makes the gains direction-independent).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LQGProblem:
    """Matrices of one finite-horizon problem. Q has shape (N+1, n, n): Q[N] is the final cost."""

    A: Array
    B: Array
    H: Array
    Q: Array
    R: Array
    C: Array  # (nc, n, m) control-dependent noise scalings; nc may be 0
    D: Array  # (nd, k, n) state-dependent observation noise scalings; nd may be 0
    C0: Array  # (n, p) additive process noise
    D0: Array  # (k, q) additive observation noise
    E0: Array  # (n, r) internal (estimator) noise
    M0: Array  # (n, n) E[xh_0 xh_0'], second moment of the initial estimate
    S0: Array  # (n, n) initial estimation-error covariance

    @property
    def horizon(self) -> int:
        return self.Q.shape[0] - 1

    def validate(self) -> None:
        n, m = self.B.shape
        k = self.H.shape[0]
        checks = {
            "A": (self.A.shape, (n, n)),
            "H": (self.H.shape[1:], (n,)),
            "Q": (self.Q.shape[1:], (n, n)),
            "R": (self.R.shape, (m, m)),
            "C": (self.C.shape[1:], (n, m)),
            "D": (self.D.shape[1:], (k, n)),
            "C0": (self.C0.shape[:1], (n,)),
            "D0": (self.D0.shape[:1], (k,)),
            "E0": (self.E0.shape[:1], (n,)),
            "M0": (self.M0.shape, (n, n)),
            "S0": (self.S0.shape, (n, n)),
        }
        for name, (got, want) in checks.items():
            if tuple(got) != tuple(want):
                raise ValueError(f"LQGProblem.{name} has shape {got}, expected {want}")
        if self.horizon < 1:
            raise ValueError("LQGProblem.Q must hold at least two cost matrices (horizon >= 1)")


@dataclass(frozen=True)
class LQGSolution:
    """Gains and value matrices; index t = 0 .. N-1 (L, K) and 0 .. N (Sx, Se)."""

    L: Array  # (N, m, n) feedback gains, u_t = -L_t xh_t
    K: Array  # (N, n, k) filter gains
    Sx: Array  # (N+1, n, n) cost-to-go matrix on the estimate
    Se: Array  # (N+1, n, n) cost-to-go matrix on the estimation error
    s: Array  # (N+1,) constant part of the cost-to-go
    cost: float  # expected total cost
    costs: tuple[float, ...] = field(default=())  # expected cost after each iteration
    iterations: int = 0


def _sym(M: Array) -> Array:
    return 0.5 * (M + M.T)


def backward_pass(p: LQGProblem, K: Array) -> tuple[Array, Array, Array, Array]:
    """Optimal feedback gains for fixed filter gains K. Returns (L, Sx, Se, s)."""
    A, B, H, R = p.A, p.B, p.H, p.R
    N = p.horizon
    n, m = B.shape
    Oxi = p.C0 @ p.C0.T
    Oom = p.D0 @ p.D0.T
    Oeta = p.E0 @ p.E0.T
    L = np.zeros((N, m, n))
    Sx_all = np.zeros((N + 1, n, n))
    Se_all = np.zeros((N + 1, n, n))
    s_all = np.zeros(N + 1)
    Sx = p.Q[N].copy()
    Se = np.zeros((n, n))
    s = 0.0
    Sx_all[N], Se_all[N], s_all[N] = Sx, Se, s
    for t in range(N - 1, -1, -1):
        Kt = K[t]
        Ssum = Sx + Se
        G = R + B.T @ Sx @ B
        for Ci in p.C:
            G = G + Ci.T @ Ssum @ Ci
        Lt = np.linalg.solve(G, B.T @ Sx @ A)
        AK = A - Kt @ H
        s = float(np.trace(Sx @ Oxi) + np.trace(Se @ (Oxi + Oeta + Kt @ Oom @ Kt.T))) + s
        Sx_new = p.Q[t] + A.T @ Sx @ (A - B @ Lt)
        for Di in p.D:
            Sx_new = Sx_new + Di.T @ Kt.T @ Se @ Kt @ Di
        Se_new = A.T @ Sx @ B @ Lt + AK.T @ Se @ AK
        Sx, Se = _sym(Sx_new), _sym(Se_new)
        L[t] = Lt
        Sx_all[t], Se_all[t], s_all[t] = Sx, Se, s
    return L, Sx_all, Se_all, s_all


def forward_pass(p: LQGProblem, L: Array) -> Array:
    """Optimal (linear) filter gains for fixed feedback gains L."""
    A, B, H = p.A, p.B, p.H
    N = p.horizon
    n = A.shape[0]
    k = H.shape[0]
    Oxi = p.C0 @ p.C0.T
    Oom = p.D0 @ p.D0.T
    Oeta = p.E0 @ p.E0.T
    K = np.zeros((N, n, k))
    Se = p.S0.copy()  # E[e e'], e = x - xh
    Sxh = p.M0.copy()  # E[xh xh']
    Sxe = np.zeros((n, n))  # E[xh e']
    for t in range(N):
        Lt = L[t]
        obs = H @ Se @ H.T + Oom
        mix = Se + Sxh + Sxe + Sxe.T
        for Di in p.D:
            obs = obs + Di @ mix @ Di.T
        # K = A Se H' obs^-1, computed with a solve (obs is symmetric)
        Kt = np.linalg.lstsq(obs, (A @ Se @ H.T).T, rcond=None)[0].T
        ABL = A - B @ Lt
        AKH = A - Kt @ H
        ctrl = np.zeros((n, n))
        LSL = Lt @ Sxh @ Lt.T
        for Ci in p.C:
            ctrl = ctrl + Ci @ LSL @ Ci.T
        Se_new = Oxi + Oeta + AKH @ Se @ A.T + ctrl
        Sxh_new = (
            Oeta
            + Kt @ H @ Se @ A.T
            + ABL @ Sxh @ ABL.T
            + ABL @ Sxe @ H.T @ Kt.T
            + Kt @ H @ Sxe.T @ ABL.T
        )
        Sxe = ABL @ Sxe @ AKH.T - Oeta
        Se, Sxh = _sym(Se_new), _sym(Sxh_new)
        K[t] = Kt
    return K


def expected_cost(p: LQGProblem, Sx: Array, Se: Array, s: Array) -> float:
    return float(np.trace(Sx[0] @ p.M0) + np.trace((Sx[0] + Se[0]) @ p.S0) + s[0])


def solve_lqg(p: LQGProblem, *, max_iter: int = 500, rel_tol: float = 1e-12) -> LQGSolution:
    """Todorov's iterative solver: alternate forward (Kalman) and backward (control) passes.

    Starts from the filter gains that ignore the multiplicative noise being fed back through
    the controller (forward pass with zero feedback), i.e. a plain LQG initialisation.
    Stops when the relative change in expected cost falls below rel_tol.
    """
    p.validate()
    N = p.horizon
    n, m = p.B.shape
    K = forward_pass(p, np.zeros((N, m, n)))
    L, Sx, Se, s = backward_pass(p, K)
    cost = expected_cost(p, Sx, Se, s)
    costs = [cost]
    it = 1
    while it < max_iter:
        K = forward_pass(p, L)
        L, Sx, Se, s = backward_pass(p, K)
        new_cost = expected_cost(p, Sx, Se, s)
        costs.append(new_cost)
        it += 1
        converged = abs(cost - new_cost) <= rel_tol * max(abs(cost), 1e-300)
        cost = new_cost
        if converged:
            break
    return LQGSolution(L=L, K=K, Sx=Sx, Se=Se, s=s, cost=cost, costs=tuple(costs), iterations=it)


def lqr_gains(A: Array, B: Array, Q: Array, R: Array) -> tuple[Array, Array]:
    """Plain finite-horizon discrete LQR (Riccati recursion). Q is (N+1, n, n). Returns (L, S)."""
    N = Q.shape[0] - 1
    n, m = B.shape
    L = np.zeros((N, m, n))
    S_all = np.zeros((N + 1, n, n))
    S = Q[N].copy()
    S_all[N] = S
    for t in range(N - 1, -1, -1):
        Lt = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
        S = _sym(Q[t] + A.T @ S @ (A - B @ Lt))
        L[t] = Lt
        S_all[t] = S
    return L, S_all
