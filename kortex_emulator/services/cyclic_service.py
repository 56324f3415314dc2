"""BaseCyclic: RefreshFeedback, Refresh, RefreshCommand, over TCP or UDP.

Feedback is assembled from the robot state at the moment of the call, or, while the robot lock
is taken, from the state the physics published after its last batch (``core.robot_snapshot``): a
feedback request never waits for the physics. The gripper goes in its interconnect part. Commands
are accepted only in LOW_LEVEL_SERVOING and only from the session that switched to it (or its UDP
partner, see core); actuator positions are degrees ([0, 360) as reported, any equivalent
accepted) and go to ``ArmSim.low_level_command``, which rate-limits them so the safety limits hold
whatever the client sends; ``interconnect.gripper_command`` drives the gripper (services.gripper).
"""
from __future__ import annotations

import math
import threading

import numpy as np

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import ServiceTable
from neucf_hw.pb import Base_pb2, BaseCyclic_pb2, Common_pb2, Errors_pb2

from ..core import EmulatorCore
from ..robot.snapshot import SnapshotReader
from .base_service import signed180, wrap360
from .gripper import apply_low_level, fill_interconnect, low_level_command


def _feedback_template() -> BaseCyclic_pb2.Feedback:
    """The fields of every feedback that the emulator keeps constant (supply, temperatures, IMU)."""
    fb = BaseCyclic_pb2.Feedback()
    b = fb.base
    b.arm_voltage, b.arm_current = 24.0, 0.8
    b.temperature_cpu, b.temperature_ambient = 45.0, 25.0
    b.imu_acceleration_z = 9.81
    for _ in range(6):
        a = fb.actuators.add()
        a.voltage, a.temperature_motor, a.temperature_core = 24.0, 35.0, 40.0
    return fb


_FEEDBACK_TEMPLATE = _feedback_template()


class CyclicService:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.arm = core.arm
        self._frame_lock = threading.Lock()
        self._reader = SnapshotReader(core.arm.model)
        self._frame_id = 0

    def feedback(self, frame_id: int | None = None) -> BaseCyclic_pb2.Feedback:
        snap = self.core.robot_snapshot()  # never waits for the robot lock
        tool = self._reader.tool(snap)
        fb = BaseCyclic_pb2.Feedback()
        fb.CopyFrom(_FEEDBACK_TEMPLATE)  # the constant fields, copied in C: much faster than setting them
        with self._frame_lock:
            self._frame_id = (self._frame_id + 1) & 0xFFFFFFFF
            fb.frame_id = self._frame_id if frame_id is None else frame_id
        b = fb.base
        b.active_state = self.core.arm_state()
        (b.tool_pose_x, b.tool_pose_y, b.tool_pose_z,
         b.tool_pose_theta_x, b.tool_pose_theta_y, b.tool_pose_theta_z) = tool.pose.tolist()
        (b.tool_twist_linear_x, b.tool_twist_linear_y, b.tool_twist_linear_z,
         b.tool_twist_angular_x, b.tool_twist_angular_y, b.tool_twist_angular_z) = tool.twist.tolist()
        (b.commanded_tool_pose_x, b.commanded_tool_pose_y, b.commanded_tool_pose_z,
         b.commanded_tool_pose_theta_x, b.commanded_tool_pose_theta_y,
         b.commanded_tool_pose_theta_z) = tool.commanded_pose.tolist()
        q, qd = wrap360(np.degrees(snap.q)).tolist(), np.degrees(snap.qd).tolist()
        for a, position, velocity, torque in zip(fb.actuators, q, qd, snap.tau.tolist()):
            a.position, a.velocity, a.torque, a.current_motor = position, velocity, torque, abs(torque) * 0.1
        fill_interconnect(fb.interconnect, self.core.gripper.state(snap.time), fb.frame_id)
        return fb

    def _command(self, conn, cmd: BaseCyclic_pb2.Command) -> None:
        session = self.core.sessions.require(conn)
        core = self.core
        if core.servoing_mode != Base_pb2.LOW_LEVEL_SERVOING:
            raise KortexError("BaseCyclic commands need LOW_LEVEL_SERVOING (Base.SetServoingMode)",
                              Errors_pb2.ERROR_DEVICE, Errors_pb2.WRONG_SERVOING_MODE)
        if not core.in_low_level_control(session):
            raise KortexError("another session holds low-level servoing", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.SESSION_NOT_IN_CONTROL)
        if len(cmd.actuators) != 6:
            raise KortexError(f"expected 6 actuator commands, got {len(cmd.actuators)}", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.CONTROL_ACTUATOR_COUNT_MISMATCH)
        q = np.array([a.position for a in cmd.actuators], dtype=float)
        if not all(math.isfinite(v) for v in q):
            raise KortexError("an actuator position is not a finite number", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.INVALID_PARAM)
        gripper = low_level_command(cmd.interconnect)  # validated before anything moves
        with core.robot() as arm:
            arm.low_level_command(signed180(q))
        if gripper is not None:
            apply_low_level(core, gripper)

    def refresh(self, conn, msg):
        cmd = msg.parse(BaseCyclic_pb2.Command)
        self._command(conn, cmd)
        return self.feedback(cmd.frame_id)

    def refresh_command(self, conn, msg):
        self._command(conn, msg.parse(BaseCyclic_pb2.Command))
        return Common_pb2.Empty()

    def refresh_feedback(self, conn, msg):
        return self.feedback()


def register(table: ServiceTable, core: EmulatorCore) -> CyclicService:
    s = CyclicService(core)
    table.register(uid("BaseCyclic.Refresh"), s.refresh)
    table.register(uid("BaseCyclic.RefreshCommand"), s.refresh_command)
    table.register(uid("BaseCyclic.RefreshFeedback"), s.refresh_feedback)
    return s
