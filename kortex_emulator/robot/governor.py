"""The speed governor of online motions (twists, joint speeds, low level, stops).

Once per control block the arm asks the generator for the next joint velocity and passes it
through, in this order: the joint speed limits (uniform scaling), the tool linear speed at the
block's start and predicted end (the reference velocity ramps linearly over the block, so both
ends bound it; at most ``TOOL_SPEED_MARGIN`` of the limit), and a bound on the change of velocity
over the block (keeps torques feasible; both ends satisfy the speed limits, so the ramp does).

Hot path: reductions over 6-vectors run on Python lists, cheaper than numpy's per-call overhead
at this size.
"""

from __future__ import annotations

import math

import numpy as np

from .kinematics import Kinematics
from .motion_types import Limits, OnlineGenerator
from .online import TwistGenerator

__all__ = ["SpeedGovernor", "TOOL_SPEED_MARGIN"]

TOOL_SPEED_MARGIN = 0.98  # online tool speeds stay below this fraction of the limit
PREDICT_ABOVE = 0.9  # of the margin: above it the block's end speed is predicted too
ONLINE_ACCEL_FACTOR = 4.0  # online reference accelerations up to this times the joint limits


class SpeedGovernor:
    def __init__(self, kin: Kinematics, lim: Limits, ctl_dt: float) -> None:
        """``lim``: the joint limits (speeds, accelerations); ``ctl_dt``: the control block (s)."""
        self.kin = kin
        self.ctl_dt = ctl_dt
        self._inv_qd_max = (1.0 / lim.qd_max).tolist()
        online_dqd = ONLINE_ACCEL_FACTOR * lim.qdd_max * ctl_dt  # bound on a block's velocity change
        self._inv_online_dqd = (1.0 / online_dqd).tolist()

    def limit_speeds(self, gen: OnlineGenerator, lim: Limits, q_ref: np.ndarray, qd_ref: np.ndarray,
                     qd: np.ndarray) -> tuple[np.ndarray, float]:
        """``qd`` (scaled in place) within the joint speed and tool speed limits, and the scale
        applied. ``lim``: the current limits (its ``lin_v`` follows ``set_speed_limit``)."""
        scale = 1.0
        r = max([abs(a) * b for a, b in zip(qd.tolist(), self._inv_qd_max)])
        if r > 1.0:
            scale = 1.0 / r
            qd *= scale
        # The twist generator left the Jacobian at q_ref behind.
        jac = gen.jac if isinstance(gen, TwistGenerator) else self.kin.jacobian(q_ref)
        vx, vy, vz = (jac[:3] @ qd).tolist()
        v = math.sqrt(vx * vx + vy * vy + vz * vz)
        vmax = TOOL_SPEED_MARGIN * lim.lin_v
        if v > PREDICT_ABOVE * vmax:
            q_end = q_ref + (0.5 * self.ctl_dt) * (qd_ref + qd)
            vx, vy, vz = (self.kin.jacobian(q_end)[:3] @ qd).tolist()
            v = max(v, math.sqrt(vx * vx + vy * vy + vz * vz))
        if v > vmax:
            qd *= vmax / v
            scale *= vmax / v
        return qd, scale

    def limit_acceleration(self, qd_ref: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``qd``, or a velocity on the way from ``qd_ref`` to it, within the block's velocity change."""
        dqd = qd - qd_ref
        big = max([abs(a) * b for a, b in zip(dqd.tolist(), self._inv_online_dqd)])
        if big > 1.0:
            qd = qd_ref + dqd / big
        return qd
