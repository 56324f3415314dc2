"""Rigid-body simulation of the arm at a fixed step with its joint-level controller.

Controller: computed torque, i.e. gravity/Coriolis compensation plus feed-forward of the reference
acceleration plus PD on the tracking error, ``tau = RNEA(q, qd, qdd_ref + Kp e + Kd de)``, clamped
to the joint effort limits. Plant: Pinocchio forward dynamics (ABA) with those torques,
semi-implicit Euler (``qd += dt qdd; q += dt qd``), joint velocities clamped to the speed limits and
positions to the position limits (a joint that hits its limit stops).

Because the reference generators in :mod:`.motion` produce references that obey the same discrete
integration, a reference that starts on the state is tracked exactly (up to rounding) as long as
no torque saturates.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .model import EFFORT_LIMITS_NM, JOINTS

__all__ = ["JointDynamics"]


class JointDynamics:
    """State (q, qd in rad, rad/s) of the arm plus one control+integration step."""

    def __init__(self, model: pin.Model, q0: np.ndarray, dt: float = 1e-3, omega: float = 60.0) -> None:
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.model = model
        self.data = model.createData()
        self.dt = float(dt)
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(model.nv)
        self.qdd = np.zeros(model.nv)
        self.tau = pin.computeGeneralizedGravity(model, self.data, self.q).copy()
        self.kp = omega * omega
        self.kd = 2.0 * omega
        self.effort = EFFORT_LIMITS_NM.copy()
        self.lower = np.array([j.lower for j in JOINTS])
        self.upper = np.array([j.upper for j in JOINTS])
        self.vmax = np.array([j.velocity for j in JOINTS])
        self._a = np.zeros(model.nv)

    def step(self, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> None:
        """One step toward the reference of the step's END (time t + dt).

        The PD acts on the reference at the current time, recovered from the end-of-step one by
        the same semi-implicit Euler relation the generators use.
        """
        q, qd, a, dt = self.q, self.qd, self._a, self.dt
        qd_now = qd_ref - dt * qdd_ref
        np.subtract(q_ref - dt * qd_ref, q, out=a)
        a *= self.kp
        a += qdd_ref
        a += self.kd * (qd_now - qd)
        tau = pin.rnea(self.model, self.data, q, qd, a)
        np.minimum(tau, self.effort, out=self.tau)
        np.maximum(self.tau, -self.effort, out=self.tau)
        qdd = pin.aba(self.model, self.data, q, qd, self.tau)
        self.qdd[:] = qdd
        qd += dt * qdd
        np.minimum(qd, self.vmax, out=qd)
        np.maximum(qd, -self.vmax, out=qd)
        q += dt * qd
        if q.min() < -2.5 or q.max() > 2.5:  # cheap pre-test; limits are >= 2.53 rad
            self._clamp_position()

    def _clamp_position(self) -> None:
        lo = self.q < self.lower
        hi = self.q > self.upper
        if lo.any() or hi.any():
            self.q[lo] = self.lower[lo]
            self.q[hi] = self.upper[hi]
            self.qd[lo | hi] = 0.0

    def halt(self) -> None:
        """Stop dead (emergency stop: brakes)."""
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
