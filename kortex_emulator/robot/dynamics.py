"""Rigid-body simulation of the arm at a fixed step with its joint-level controller.

Controller: computed torque, i.e. gravity/Coriolis compensation plus feed-forward of the reference
acceleration plus PD on the tracking error, ``tau = RNEA(q, qd, qdd_ff + Kp e + Kd de)``, clamped
to the joint effort limits. Plant: Pinocchio forward dynamics (ABA) with those torques,
semi-implicit Euler (``qd += dt qdd; q += dt qd``), joint velocities clamped to the speed limits and
positions to the position limits (a joint that hits its limit stops).

Because the reference generators (:mod:`.motion_types`) produce references that obey the same discrete
integration, a reference that starts on the state is tracked exactly (up to rounding) as long as
no torque saturates. The arm uses that for its fast path (:meth:`JointDynamics.jump`): when the
state sits on the reference (within ``ON_REF_Q`` / ``ON_REF_QD``) and the torques along the
segment stay below ``TAU_MARGIN`` of the effort limits, many steps collapse into one assignment of
the segment's end state (the per-step loop would reach the same state up to rounding).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .model import EFFORT_LIMITS_NM, JOINTS

__all__ = ["JointDynamics"]


class JointDynamics:
    """State (q, qd in rad, rad/s) of the arm plus one control+integration step.

    ``q`` and ``qd`` are views of one 12-vector ``x`` so the limit clamps are one call each: the
    step is the emulator's inner loop. Forward dynamics: when no torque saturates, ABA of the
    computed torque returns the commanded acceleration exactly (RNEA and ABA are inverse maps), so
    the step uses it directly; with a saturated torque it calls ``pin.aba``. ``always_aba=True``
    calls ABA every step (same result up to rounding; used by the tests).
    """

    #: On-reference tolerances of the fast path (rad, rad/s): a full step from such an error moves
    #: the state by less than this, so snapping it onto the reference changes nothing observable.
    ON_REF_Q = 1e-9
    ON_REF_QD = 1e-7
    #: Fast-path torques must stay below this fraction of the effort limits (torques are checked
    #: every few steps; between checks they change by far less than the remaining 10 %).
    TAU_MARGIN = 0.9

    def __init__(self, model: pin.Model, q0: np.ndarray, dt: float = 1e-3, omega: float = 60.0,
                 always_aba: bool = False) -> None:
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        nv = model.nv
        self.model = model
        self.data = model.createData()
        self.dt = float(dt)
        self.x = np.zeros(2 * nv)
        self.q = self.x[:nv]
        self.qd = self.x[nv:]
        self.q[:] = q0
        self.tau = pin.computeGeneralizedGravity(model, self.data, self.q).copy()
        self.kp = omega * omega
        self.kd = 2.0 * omega
        self.effort = EFFORT_LIMITS_NM.copy()
        self._tau_fast = (self.TAU_MARGIN * self.effort).tolist()
        self._effort_list = self.effort.tolist()
        self.lower = np.array([j.lower for j in JOINTS])
        self.upper = np.array([j.upper for j in JOINTS])
        self.vmax = np.array([j.velocity for j in JOINTS])
        self.always_aba = always_aba
        self.saturated_steps = 0
        self._set_bounds()

    def _set_bounds(self) -> None:
        self._xmax = np.concatenate([self.upper, self.vmax])
        self._xmin = -np.concatenate([-self.lower, self.vmax])

    def set_speed_limits(self, vmax: np.ndarray) -> None:
        self.vmax = np.asarray(vmax, dtype=float).copy()
        self._set_bounds()

    def step(self, q_now: np.ndarray, qd_now: np.ndarray, qdd_ff: np.ndarray) -> None:
        """One step: PD on the reference at the current time plus the step's feed-forward
        acceleration (generators produce references obeying the same semi-implicit Euler)."""
        q, qd, dt = self.q, self.qd, self.dt
        a = np.subtract(q_now, q)
        a *= self.kp
        e = np.subtract(qd_now, qd)
        e *= self.kd
        a += e
        a += qdd_ff
        tau = pin.rnea(self.model, self.data, q, qd, a)
        # (Python floats: cheaper than three numpy calls on 6-vectors.)
        within = all(-lim <= t <= lim for t, lim in zip(tau.tolist(), self._effort_list))
        if within and not self.always_aba:
            self.tau = tau
            qdd = a
        else:
            if not within:
                self.saturated_steps += 1
            np.minimum(tau, self.effort, out=tau)
            np.maximum(tau, -self.effort, out=tau)
            self.tau = tau
            qdd = pin.aba(self.model, self.data, q, qd, tau)
        qdd *= dt
        qd += qdd
        q += dt * qd
        # Safety net (references keep within the limits): clamp positions and velocities.
        np.minimum(self.x, self._xmax, out=self.x)
        np.maximum(self.x, self._xmin, out=self.x)

    def on_reference(self, q_now: np.ndarray, qd_now: np.ndarray) -> bool:
        """True if the state sits on the reference (fast path allowed)."""
        if self.always_aba:
            return False
        if self.q.tobytes() == q_now.tobytes() and self.qd.tobytes() == qd_now.tobytes():
            return True  # the usual case after a jump: bit-identical, and cheap to test
        return bool(np.abs(self.q - q_now).max() <= self.ON_REF_Q and np.abs(self.qd - qd_now).max() <= self.ON_REF_QD)

    def reference_torque(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray | None:
        """Torque of an exactly tracked reference step, or None if it comes near the effort limits."""
        tau = pin.rnea(self.model, self.data, q, qd, qdd)
        for t, lim in zip(tau.tolist(), self._tau_fast):
            if abs(t) > lim:
                return None
        return tau  # (pin.rnea returns a new array)

    def jump(self, q_end: np.ndarray, qd_end: np.ndarray, tau: np.ndarray) -> None:
        """Fast path: put the state at the end of an exactly tracked reference segment whose last
        step needs the torque ``tau`` (from :meth:`reference_torque`)."""
        self.q[:] = q_end
        self.qd[:] = qd_end
        np.minimum(self.x, self._xmax, out=self.x)
        np.maximum(self.x, self._xmin, out=self.x)
        self.tau = tau

    def halt(self) -> None:
        """Stop dead (emergency stop: brakes)."""
        self.qd[:] = 0.0
