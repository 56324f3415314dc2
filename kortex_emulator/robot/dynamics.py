"""Rigid-body simulation of the arm at a fixed step with its joint-level controller.

Controller: computed torque, i.e. gravity/Coriolis compensation plus feed-forward of the reference
acceleration plus PD on the tracking error, ``tau = RNEA(q, qd, qdd_ff + Kp e + Kd de)``, clamped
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
    """State (q, qd in rad, rad/s) of the arm plus one control+integration step.

    ``q`` and ``qd`` are views of one 12-vector ``x`` so the limit clamps are one call each: the
    step is the emulator's inner loop. Forward dynamics: when no torque saturates, ABA of the
    computed torque returns the commanded acceleration exactly (RNEA and ABA are inverse maps), so
    the step uses it directly; with a saturated torque it calls ``pin.aba``. ``always_aba=True``
    calls ABA every step (same result up to rounding; used by the tests).
    """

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
        a = self.kp * (q_now - q)
        a += self.kd * (qd_now - qd)
        a += qdd_ff
        tau = pin.rnea(self.model, self.data, q, qd, a)
        if not self.always_aba and (np.abs(tau) <= self.effort).all():
            self.tau = tau
            qdd = a
        else:
            if not (np.abs(tau) <= self.effort).all():
                self.saturated_steps += 1
            np.minimum(tau, self.effort, out=tau)
            np.maximum(tau, -self.effort, out=tau)
            self.tau = tau
            qdd = pin.aba(self.model, self.data, q, qd, tau)
        qd += dt * qdd
        q += dt * qd
        # Safety net (references keep within the limits): clamp positions and velocities.
        np.minimum(self.x, self._xmax, out=self.x)
        np.maximum(self.x, self._xmin, out=self.x)

    def halt(self) -> None:
        """Stop dead (emergency stop: brakes)."""
        self.qd[:] = 0.0
