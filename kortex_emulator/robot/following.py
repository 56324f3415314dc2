"""The physics following the reference: rows of a planned motion, or an online control block over
which the reference velocity ramps linearly to the governed value.

Fast path: while the state tracks its reference exactly (see :mod:`.dynamics`), a run of steps
along a plan, or the rest of an online block, is one jump to its end state; otherwise every step is
simulated. So a planned motion costs O(1) per ``ArmSim.step(n)`` call and an online one O(1) per
control block.
"""

from __future__ import annotations

import functools

import numpy as np

from .dynamics import JointDynamics
from .motion_types import PlannedMotion

__all__ = ["ReferenceState", "OnlineBlock", "follow_plan", "block_coefficients", "TORQUE_STRIDE"]

TORQUE_STRIDE = 8  # fast path: torques along a plan are checked every this many steps


class ReferenceState:
    """The arm's reference [q, qd] (one 12-vector ``x``; ``q`` and ``qd`` are views, compared with
    the physics state) and the reference acceleration ``qdd``."""

    def __init__(self, q0: np.ndarray) -> None:
        self.x = np.concatenate([q0, np.zeros(6)])
        self.q = self.x[:6]
        self.qd = self.x[6:]
        self.qdd = np.zeros(6)


@functools.lru_cache(maxsize=1024)
def block_coefficients(dt: float, L: int, t0: int, m: int) -> np.ndarray:
    """Online control block of L steps, velocity after step j = qd0 + (j / L) dqd: the rows
    [q, qd after step t0+m; q, qd before it] = coefficients @ [q after step t0; qd0; dqd]."""
    s = dt * (m * t0 + 0.5 * m * (m + 1)) / L
    c_end = (t0 + m) / L
    coef = np.array([[1.0, dt * m, s], [0.0, 1.0, c_end],
                     [1.0, dt * (m - 1), s - dt * c_end], [0.0, 1.0, c_end - 1.0 / L]])
    coef.flags.writeable = False
    return coef


def follow_plan(dyn: JointDynamics, plan: PlannedMotion, k: int, m: int) -> None:
    """Physics for steps k .. k+m-1 of a planned motion."""
    qn, qdn, qdd = plan.q_now, plan.qd_now, plan.qdd
    if dyn.on_reference(qn[k], qdn[k]):
        last = k + m - 1
        tau = dyn.reference_torque(qn[last], qdn[last], qdd[last])
        j = last - TORQUE_STRIDE
        while tau is not None and j >= k:
            if dyn.reference_torque(qn[j], qdn[j], qdd[j]) is None:
                tau = None
            j -= TORQUE_STRIDE
        if tau is not None:
            dyn.jump(plan.q[last], plan.qd[last], tau)
            return
    step = dyn.step
    for j in range(k, k + m):
        step(qn[j], qdn[j], qdd[j])


class OnlineBlock:
    """The current online control block: ``length`` steps over which the reference velocity moves
    linearly from ``qd0`` by ``dqd``; ``tick`` steps of it are done (0: a new block is due)."""

    def __init__(self, dyn: JointDynamics, ref: ReferenceState, dt: float, steps: int) -> None:
        self.dyn, self.ref, self.dt = dyn, ref, dt
        self.tick = 0
        self.length = steps
        self._w = np.zeros((3, 6))  # rows: scratch (q), block start velocity, its change
        self.qd0 = self._w[1]
        self.dqd = self._w[2]

    def begin(self, length: int, qd_next: np.ndarray) -> None:
        """A new block of ``length`` steps ramping the reference velocity to ``qd_next``."""
        ref = self.ref
        self.length = length
        self.qd0[:] = ref.qd
        np.subtract(qd_next, ref.qd, out=self.dqd)
        np.multiply(self.dqd, 1.0 / (length * self.dt), out=ref.qdd)

    def follow(self, m: int) -> None:
        """Reference and physics for the next ``m`` steps of the block: after step j of the block
        the reference velocity is qd0 + (j / L) dqd, and q integrates it."""
        dyn, dt, L, t0 = self.dyn, self.dt, self.length, self.tick
        q_ref, qd_ref, qdd_ref = self.ref.q, self.ref.qd, self.ref.qdd
        self.tick = t0 + m
        if dyn.on_reference(q_ref, qd_ref):
            # End state and the state before the last step, as rows of C @ [q_ref; qd0; dqd].
            w = self._w
            w[0] = q_ref
            r = np.dot(block_coefficients(dt, L, t0, m), w)
            tau = dyn.reference_torque(r[2], r[3], qdd_ref)
            if tau is not None:
                dyn.jump(r[0], r[1], tau)
                self.ref.x[:] = dyn.x  # bit-identical reference and state
                return
        qd0, dqd = self.qd0, self.dqd
        for j in range(t0 + 1, t0 + m + 1):
            dyn.step(q_ref, qd_ref, qdd_ref)
            np.multiply(dqd, j / L, out=qd_ref)
            qd_ref += qd0
            q_ref += dt * qd_ref
