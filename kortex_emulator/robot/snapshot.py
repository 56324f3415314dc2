"""``ArmSnapshot``: the arm's state at one instant, copied out of the simulation, and the tool
readings derived from it with a reader's own kinematics, so a reader (the cyclic feedback
service) never waits for the physics or shares its Pinocchio data."""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from .kinematics import Kinematics


@dataclass(frozen=True)
class ArmSnapshot:
    time: float  # emulator time, s
    q: np.ndarray  # joint positions, rad
    qd: np.ndarray  # joint velocities, rad/s
    tau: np.ndarray  # joint torques, N m
    q_ref: np.ndarray  # reference (commanded) joint positions, rad


@dataclass(frozen=True)
class ToolReading:
    pose: np.ndarray  # x, y, z (m), theta_x, theta_y, theta_z (deg)
    twist: np.ndarray  # linear (m/s), angular (deg/s), base axes
    commanded_pose: np.ndarray  # the pose of the reference joint positions


class SnapshotReader:
    """Tool readings of snapshots through a private Kinematics (thread-safe)."""

    def __init__(self, model) -> None:
        self._kin = Kinematics(model)
        self._lock = threading.Lock()

    def tool(self, snap: ArmSnapshot) -> ToolReading:
        kin = self._kin
        with self._lock:
            pose = kin.tool_pose(snap.q)
            twist = kin.jacobian(snap.q) @ snap.qd
            commanded = kin.tool_pose(snap.q_ref)
        twist[3:] = np.degrees(twist[3:])
        return ToolReading(pose, twist, commanded)
