"""Forward kinematics, Jacobian and inverse kinematics of the tool frame.

Pose convention (Kortex ``Pose``): x, y, z in metres in the base frame, theta_x, theta_y, theta_z in
degrees, extrinsic XYZ Euler angles, i.e. ``R = Rz(theta_z) @ Ry(theta_y) @ Rx(theta_x)``.
Angles here are radians unless a name says ``_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv as _dposv

from .model import JOINTS, TOOL_FRAME, build_model, reach_bound_m

__all__ = [
    "IKError",
    "Kinematics",
    "LWA",
    "pose_to_se3",
    "se3_to_pose",
    "rotation_from_euler_deg",
    "euler_deg_from_rotation",
]

#: The frame of every tool Jacobian: origin at the tool, axes of the base.
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def rotation_from_euler_deg(theta_deg) -> np.ndarray:
    """R = Rz(tz) Ry(ty) Rx(tx) (Kortex / extrinsic XYZ)."""
    tx, ty, tz = np.radians(np.asarray(theta_deg, dtype=float))
    return pin.rpy.rpyToMatrix(float(tx), float(ty), float(tz))


def euler_deg_from_rotation(rot: np.ndarray) -> np.ndarray:
    return np.degrees(pin.rpy.matrixToRpy(rot))


def pose_to_se3(pose) -> pin.SE3:
    p = np.asarray(pose, dtype=float)
    if p.shape != (6,):
        raise ValueError(f"pose must have 6 values (x, y, z, theta_x, theta_y, theta_z), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"pose has non-finite values: {p}")
    return pin.SE3(rotation_from_euler_deg(p[3:]), p[:3].copy())


def se3_to_pose(tf: pin.SE3) -> np.ndarray:
    out = np.empty(6)
    out[:3] = tf.translation
    out[3:] = euler_deg_from_rotation(tf.rotation)
    return out


@dataclass
class IKError(Exception):
    """IK failure. ``reason``: unreachable | joint_limit | singular | not_converged."""

    reason: str
    sub_code: str
    message: str

    def __str__(self) -> str:
        return f"{self.sub_code} ({self.reason}): {self.message}"


_SUB_CODES = {
    "unreachable": "CONTROL_OUTSIDE_WORKSPACE",
    "singular": "CONTROL_OUTSIDE_WORKSPACE",
    "not_converged": "CONTROL_OUTSIDE_WORKSPACE",
    "joint_limit": "CONTROL_JOINT_POSITION_LIMIT",
}


def ik_error(reason: str, message: str) -> IKError:
    return IKError(reason, _SUB_CODES[reason], message)


# Fixed extra starting points: zero, Home, and two tool-down configurations (near and far).
_STRUCTURED_SEEDS = [
    np.zeros(6),
    np.radians([0.0, -16.0, 75.0, 0.0, -60.0, 0.0]),
    np.radians([20.0, -33.0, 138.0, -90.0, -8.0, 20.0]),
    np.radians([8.0, -73.0, 39.0, -90.0, -68.0, 8.0]),
]


class Kinematics:
    """Tool-frame kinematics over the shared (immutable) model with a private Data."""

    POS_TOL = 1e-7  # m
    ROT_TOL = 1e-6  # rad

    def __init__(self, model: pin.Model | None = None, seed: int = 7) -> None:
        self.model = model if model is not None else build_model()
        self.data = self.model.createData()
        self.tool_id = self.model.getFrameId(TOOL_FRAME)
        self.lower = np.array([j.lower for j in JOINTS])
        self.upper = np.array([j.upper for j in JOINTS])
        self._seed = seed
        # Shoulder pitch (J1) origin height; used for a quick "out of reach" test.
        self._shoulder_z = JOINTS[0].xyz[2] + JOINTS[1].xyz[2]
        self._shoulder_offset = abs(JOINTS[1].xyz[1])
        self._reach = reach_bound_m()

    # -- forward ---------------------------------------------------------------------------
    def tool_se3(self, q: np.ndarray) -> pin.SE3:
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tool_id).copy()

    def tool_pose(self, q: np.ndarray) -> np.ndarray:
        return se3_to_pose(self.tool_se3(q))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, 6) tool Jacobian, rows = linear (m/s), angular (rad/s), base-aligned axes."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.tool_id, LWA)

    def tool_twist(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.jacobian(q) @ qd

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # -- inverse ---------------------------------------------------------------------------
    def _error(self, target: pin.SE3, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        cur = pin.updateFramePlacement(self.model, self.data, self.tool_id)
        e = np.empty(6)
        e[:3] = target.translation - cur.translation
        e[3:] = pin.log3(target.rotation @ cur.rotation.T)
        return e

    def _solve(self, target: pin.SE3, q0: np.ndarray, clamp: bool, iters: int = 150):
        """Damped least squares from q0. Returns (q, error vector)."""
        q = q0.copy()
        e = self._error(target, q)
        for _ in range(iters):
            if np.linalg.norm(e[:3]) < self.POS_TOL and np.linalg.norm(e[3:]) < self.ROT_TOL:
                break
            jac = self.jacobian(q)
            lam2 = 1e-6 + 0.01 * float(e @ e)
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), e)
            big = np.max(np.abs(dq))
            if big > 0.5:
                dq *= 0.5 / big
            q = q + dq
            if clamp:
                np.minimum(np.maximum(q, self.lower), self.upper, out=q)
            e = self._error(target, q)
        return q, e

    def _converged(self, e: np.ndarray) -> bool:
        return bool(np.linalg.norm(e[:3]) < 10 * self.POS_TOL and np.linalg.norm(e[3:]) < 10 * self.ROT_TOL)

    def _seeds(self, guess: np.ndarray | None, restarts: int) -> list[np.ndarray]:
        seeds = []
        if guess is not None:
            seeds.append(np.asarray(guess, dtype=float).copy())
        seeds.extend(_STRUCTURED_SEEDS)
        rng = np.random.default_rng(self._seed)
        for _ in range(restarts):
            seeds.append(rng.uniform(0.8 * self.lower, 0.8 * self.upper))
        return seeds

    def ik(self, target: pin.SE3, guess: np.ndarray | None = None, restarts: int = 8) -> np.ndarray:
        """Joint angles (rad, within limits) putting the tool at ``target``; raises IKError.

        The solution nearest the guess wins (first seed is the guess). Failure reasons:
        ``unreachable`` (too far, or no solution from any seed), ``joint_limit`` (a solution
        exists only outside the joint limits), ``singular`` (the best attempt sits at a
        singularity), ``not_converged`` (close but not within tolerance).
        """
        rel = target.translation - np.array([0.0, 0.0, self._shoulder_z])
        if np.linalg.norm(rel) > self._reach + self._shoulder_offset:
            raise ik_error(
                "unreachable",
                f"target {np.round(target.translation, 4).tolist()} m is "
                f"{np.linalg.norm(rel):.3f} m from the shoulder; reach is {self._reach:.3f} m",
            )
        seeds = self._seeds(guess, restarts)
        best_q, best_e = None, None
        for s in seeds:
            q, e = self._solve(target, np.clip(s, self.lower, self.upper), clamp=True)
            if self._converged(e):
                return q
            if best_e is None or np.linalg.norm(e) < np.linalg.norm(best_e):
                best_q, best_e = q, e
        # A solution outside the limits? (wrap angles: 2*pi-shifted copies may fit).
        for s in seeds[:4]:
            q, e = self._solve(target, s, clamp=False)
            if self._converged(e):
                q = (q + np.pi) % (2 * np.pi) - np.pi
                if self.within_limits(q):
                    return q
                bad = [i for i in range(6) if not self.lower[i] <= q[i] <= self.upper[i]]
                raise ik_error(
                    "joint_limit",
                    f"the pose needs joint(s) {bad} at {np.round(np.degrees(q[bad]), 1).tolist()} deg, "
                    "outside the joint limits",
                )
        assert best_q is not None and best_e is not None
        sv = np.linalg.svd(self.jacobian(best_q), compute_uv=False)
        pos_err = float(np.linalg.norm(best_e[:3]))
        if sv[-1] < 1e-3 and pos_err < 0.05:
            raise ik_error("singular", f"best attempt is at a singularity (sigma_min {sv[-1]:.2e})")
        if pos_err < 1e-3 and np.linalg.norm(best_e[3:]) < 1e-2:
            raise ik_error("not_converged", f"residual {pos_err:.2e} m after {len(seeds)} starts")
        raise ik_error("unreachable", f"no solution from {len(seeds)} starts (best residual {pos_err:.3f} m)")

    def track(self, target: pin.SE3, q: np.ndarray, iters: int = 3) -> tuple[np.ndarray, float]:
        """Newton steps from a nearby q (path following). Returns (q, residual norm).
        Path planning calls it at every knot: one Jacobian call per iteration (it also places
        the frame), a LAPACK Cholesky solve of the lightly regularised normal equations."""
        model, data, fid = self.model, self.data, self.tool_id
        tp, tr = target.translation, target.rotation
        e = np.empty(6)
        q = np.array(q, dtype=float)
        reg = 1e-10 * np.eye(6)
        for it in range(iters + 1):
            jac = pin.computeFrameJacobian(model, data, q, fid, LWA)
            cur = data.oMf[fid]
            e[:3] = tp - cur.translation
            e[3:] = pin.log3(tr @ cur.rotation.T)
            ex, ey, ez, rx, ry, rz = e.tolist()
            if (ex * ex + ey * ey + ez * ez < self.POS_TOL**2 and rx * rx + ry * ry + rz * rz < self.ROT_TOL**2) or it == iters:
                break
            a = np.dot(jac.T, jac)
            a += reg
            _, dq, info = _dposv(a, np.dot(e, jac))
            if info != 0:
                dq = np.linalg.lstsq(jac, e, rcond=None)[0]
            q += dq
        return q, float(np.linalg.norm(e))
