"""Online generators: a joint velocity per control block from Ruckig's online velocity (or a
position law), for twists, joint speeds, low-level servoing and stops. Each implements
:class:`.motion_types.OnlineGenerator`; the arm ramps to its velocity after the governor. Units:
rad, rad/s, m, m/s, SI."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, Synchronization
from scipy.linalg.lapack import dposv as _dposv

from .kinematics import LWA, Kinematics
from .motion_types import Limits, OnlineGenerator

__all__ = ["TwistGenerator", "JointVelocityGenerator", "LowLevelGenerator", "braking_generator"]


class TwistGenerator:
    """Cartesian velocity reference (base frame) via Ruckig's velocity interface + CLIK.

    The tool's reference pose is integrated from the Ruckig velocity; the joint velocity is
    ``J^-1 (v + k e)`` with ``e`` the pose error of the joint reference, so the tool does not drift.
    """

    cartesian = True
    GAIN = 20.0  # 1/s, pose error feedback
    LAMBDA = 2e-3  # DLS damping

    def __init__(self, kin: Kinematics, lim: Limits, q: np.ndarray, qd: np.ndarray) -> None:
        self.kin, self.lim = kin, lim
        self._damp = self.LAMBDA**2 * np.eye(6)
        ref = kin.tool_se3(q)
        self.p = ref.translation.copy()
        self.r = ref.rotation.copy()
        tw = kin.jacobian(q) @ qd
        self.otg = Ruckig(6, lim.dt)
        self.inp = InputParameter(6)
        self.out = OutputParameter(6)
        self.inp.control_interface = ControlInterface.Velocity
        self.inp.current_position = [0.0] * 6
        self.inp.current_velocity = tw.tolist()
        self.inp.current_acceleration = [0.0] * 6
        self.inp.max_velocity = [1e3] * 6
        self.target = np.full(6, np.nan)
        self._target_list: list[float] = []
        self.finished = False
        self.v = tw.copy()
        self.error = np.zeros(6)
        self._e_lin, self._e_rot = self.error[:3], self.error[3:]
        self.jac = kin.jacobian(q)
        self.set_target(np.zeros(6))

    def set_target(self, twist: np.ndarray) -> None:
        """``twist``: (6,) linear m/s, angular rad/s, base frame, already within the limits."""
        tw = [float(x) for x in twist]
        if tw == self._target_list:
            return
        self._target_list = tw
        self.target = np.array(tw)
        dv = [a - b for a, b in zip(tw, self.inp.current_velocity)]
        lim = self.lim
        amax, jmax = [], []
        # Per-axis limits in proportion to the change: the velocity moves along a straight line.
        for part, a, j in ((dv[:3], lim.lin_a, lim.lin_j), (dv[3:], lim.ang_a, lim.ang_j)):
            n = math.sqrt(sum(x * x for x in part))
            for x in part:
                frac = abs(x) / n if n > 1e-12 else 1.0
                amax.append(max(a * frac, 1e-3 * a))
                jmax.append(max(j * frac, 1e-3 * j))
        # keep the current acceleration: a stream of changing twists (40 Hz) must not restart
        # from zero acceleration each time, or the arm accelerates far below its limit
        self.inp.max_acceleration = amax
        self.inp.max_jerk = jmax
        self.inp.target_velocity = tw
        self.inp.target_acceleration = [0.0] * 6
        self.finished = False
        self._target_zero = not any(tw)
        self._turning = True  # re-evaluated by commit()

    def qd_next(self, q: np.ndarray) -> np.ndarray:
        """Joint velocity for the next step; the arm then calls :meth:`commit` with its scale.
        Leaves the Jacobian at ``q`` in :attr:`jac` (the arm's governor reuses it) and the pose
        error in :attr:`error`. Written for few numpy calls: this runs every control block."""
        if self.otg.update(self.inp, self.out) == Result.Finished:
            self.finished = True
        self.out.pass_to_input(self.inp)
        v = self.v
        v[:] = self.out.new_velocity
        kin = self.kin
        # computeFrameJacobian also updates the frame placement.
        self.jac = jac = pin.computeFrameJacobian(kin.model, kin.data, q, kin.tool_id, LWA)
        cur = kin.data.oMf[kin.tool_id]
        e = self.error
        np.subtract(self.p, cur.translation, out=self._e_lin)
        self._e_rot[:] = pin.log3(self.r @ cur.rotation.T)
        rhs = self.GAIN * e
        rhs += v
        # Damped least squares with a small constant damping: exact away from singularities
        # (relative error lambda^2 / sigma^2), bounded joint speeds near them. J J^T + lambda^2 I
        # is symmetric positive definite: LAPACK's Cholesky solve, without numpy's wrapper cost.
        a = np.dot(jac, jac.T)
        a += self._damp
        _, x, info = _dposv(a, rhs, overwrite_a=1, overwrite_b=1)
        if info != 0:  # cannot happen with lambda > 0; keep a safe answer anyway
            x = np.linalg.lstsq(jac, rhs, rcond=None)[0]
            return x
        return np.dot(x, jac)

    def commit(self, scale: float) -> None:
        """Advance the Cartesian reference by the fraction of the step the governor allowed."""
        dt = self.lim.dt * scale
        v = self.v
        self.p += dt * v[:3]
        if self._turning:
            self.r = pin.exp3(v[3:] * dt) @ self.r
            self._turning = bool(v[3:].any() or self.target[3:].any())

    def sync(self, qd: np.ndarray) -> None:
        """Nothing to do: :meth:`commit` took the governor's scale; the pose error feedback does the rest."""

    @property
    def at_rest(self) -> bool:
        return self.finished and self._target_zero


class JointVelocityGenerator:
    """Joint velocity reference via Ruckig's velocity interface (phase-synchronised)."""

    cartesian = False

    def __init__(self, lim: Limits, qd: np.ndarray, qdd: np.ndarray, accel_scale: float = 1.0) -> None:
        self.lim = lim
        self.otg = Ruckig(6, lim.dt)
        self.inp = InputParameter(6)
        self.out = OutputParameter(6)
        self.inp.control_interface = ControlInterface.Velocity
        self.inp.synchronization = Synchronization.Phase
        self.inp.current_position = [0.0] * 6
        self.inp.current_velocity = np.asarray(qd, dtype=float).tolist()
        self.inp.current_acceleration = np.clip(qdd, -lim.qdd_max, lim.qdd_max).tolist()
        self.inp.max_velocity = lim.qd_max.tolist()
        self.inp.max_acceleration = (lim.qdd_max * accel_scale).tolist()
        self.inp.max_jerk = (lim.qddd_max * accel_scale).tolist()
        self.target = np.full(6, np.nan)
        self.finished = False
        self.set_target(np.zeros(6))

    def set_target(self, qd: np.ndarray) -> None:
        if np.array_equal(qd, self.target):
            return
        self.target = np.array(qd, dtype=float)
        self.inp.target_velocity = self.target.tolist()
        self.inp.target_acceleration = [0.0] * 6
        self.finished = False

    def qd_next(self, q: np.ndarray) -> np.ndarray:
        res = self.otg.update(self.inp, self.out)
        self.out.pass_to_input(self.inp)
        if res == Result.Finished:
            self.finished = True
        return np.array(self.out.new_velocity)

    def commit(self, scale: float) -> None:
        """Nothing to do: no reference besides Ruckig's velocity."""

    def sync(self, qd: np.ndarray) -> None:
        """Nothing to do: Ruckig continues from its own (ungoverned) state."""

    @property
    def at_rest(self) -> bool:
        return self.finished and not np.any(self.target)


class LowLevelGenerator:
    """Follows streamed joint position commands within the joint speed and acceleration limits.

    Velocity feed-forward (from successive commands) plus a square-root position law that can
    always brake in time: ``v = v_cmd + sign(e) min(K |e|, sqrt(2 a |e|))``, then the change of
    velocity per control period is bounded by the acceleration limit.
    """

    cartesian = False
    at_rest = False
    GAIN = 20.0  # 1/s

    def __init__(self, lim: Limits, q: np.ndarray, qd: np.ndarray) -> None:
        self.lim = lim
        self.target = np.array(q, dtype=float)
        self.vel = np.zeros(6)
        self.qd = np.array(qd, dtype=float)
        self._last: np.ndarray | None = None
        self._last_time = 0.0

    def command(self, q: np.ndarray, now: float) -> None:
        q = np.clip(np.asarray(q, dtype=float), self.lim.q_lower, self.lim.q_upper)
        vel = np.zeros(6)
        if self._last is not None and now - self._last_time > 1e-9:
            vel = np.clip((q - self._last) / (now - self._last_time), -0.9 * self.lim.qd_max, 0.9 * self.lim.qd_max)
            vel[(q <= self.lim.q_lower) | (q >= self.lim.q_upper)] = 0.0
        self._last, self._last_time = q, now
        self.target, self.vel = q, vel

    def qd_next(self, q: np.ndarray) -> np.ndarray:
        lim = self.lim
        e = self.target - q
        mag = np.minimum(self.GAIN * np.abs(e), np.sqrt(2.0 * lim.qdd_max * np.abs(e)))
        v = np.clip(self.vel + np.sign(e) * mag, -lim.qd_max, lim.qd_max)
        dv = np.clip(v - self.qd, -lim.qdd_max * lim.dt, lim.qdd_max * lim.dt)
        self.qd = self.qd + dv
        return self.qd.copy()

    def commit(self, scale: float) -> None:
        """Nothing to do: the position law follows the commands, whatever the governor allowed."""

    def sync(self, qd: np.ndarray) -> None:
        """The arm's governor may have scaled the velocity: continue from what it applied."""
        self.qd[:] = qd


def braking_generator(kin: Kinematics, lim: Limits, q: np.ndarray, qd: np.ndarray, cartesian: bool) -> OnlineGenerator:
    """A generator that brings the motion from (q, qd) to rest within ``lim``: a Cartesian one
    (a zero twist) brakes along the tool's path, a joint one stops all joints together."""
    if cartesian:
        return TwistGenerator(kin, lim, q, qd)
    return JointVelocityGenerator(lim, qd, np.zeros(6))
