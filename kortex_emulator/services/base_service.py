"""Base service: actions, motion commands, measurements, kinematics, limits, notifications.

Units as on the arm: poses in metres and degrees, joint angles in degrees reported in [0, 360),
twists linear m/s and angular deg/s, joint speeds deg/s.

Limit handling (README, "Emulator behaviour"): a twist above the linear limit is clamped to it
(direction kept), as the arm saturates twists; a reach or waypoint speed above the limit is
refused with CONTROL_LARGE_SPEED; a joint target outside the limits is refused with
CONTROL_JOINT_POSITION_LIMIT; an unreachable pose with CONTROL_OUTSIDE_WORKSPACE.
"""
from __future__ import annotations

import logging
import math
from typing import Callable

import numpy as np

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import Connection, ServiceTable
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2, ProductConfiguration_pb2

from ..core import ACTION_TOPIC, ARM_STATE_TOPIC, SERVOING_TOPIC, EmulatorCore
from ..robot import AngularWaypoint, CartesianWaypoint

log = logging.getLogger(__name__)

# Kinova's default actions (ids 1-3), REACH_JOINT_ANGLES, degrees in [0, 360)
DEFAULT_ACTIONS = {
    1: ("Retract", (357.01, 20.99, 144.96, 271.99, 320.00, 273.00)),
    2: ("Home", (0.0, 343.96, 75.00, 0.0, 300.01, 0.0)),
    3: ("Zero", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
}
ACTION_PERMISSION = 7


def wrap360(deg: np.ndarray) -> np.ndarray:
    out = np.mod(np.asarray(deg, dtype=float), 360.0)
    out[out >= 360.0 - 1e-9] = 0.0
    return out


def signed180(deg) -> np.ndarray:
    return np.mod(np.asarray(deg, dtype=float) + 180.0, 360.0) - 180.0


def pose_from(msg: Base_pb2.Pose) -> np.ndarray:
    return np.array([msg.x, msg.y, msg.z, msg.theta_x, msg.theta_y, msg.theta_z], dtype=float)


def fill_pose(msg: Base_pb2.Pose, pose) -> Base_pb2.Pose:
    msg.x, msg.y, msg.z, msg.theta_x, msg.theta_y, msg.theta_z = (float(v) for v in pose)
    return msg


def joint_angles_msg(angles_deg) -> Base_pb2.JointAngles:
    out = Base_pb2.JointAngles()
    for i, a in enumerate(wrap360(angles_deg)):
        out.joint_angles.add(joint_identifier=i, value=float(a))
    return out


MAX_WAYPOINTS = 1000  # in one waypoint list (the paper's paths have tens)


def invalid(message: str, sub: int = Errors_pb2.INVALID_PARAM) -> KortexError:
    return KortexError(message, Errors_pb2.ERROR_DEVICE, sub)


def angles_from(msg: Base_pb2.JointAngles, count: int = 6) -> np.ndarray:
    if len(msg.joint_angles) != count:
        raise invalid(f"expected {count} joint angles, got {len(msg.joint_angles)}",
                      Errors_pb2.CONTROL_ACTUATOR_COUNT_MISMATCH)
    values = np.array([ja.value for ja in msg.joint_angles], dtype=float)
    if not np.all(np.isfinite(values)):
        raise invalid("a joint angle is not a finite number")
    ids = [ja.joint_identifier for ja in msg.joint_angles]
    if sorted(ids) == list(range(count)):
        out = np.zeros(count)
        out[ids] = values
        return out
    # Kinova's own kinematics example leaves every joint_identifier at 0: take them by position
    return values


def check_finite(values, what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise invalid(f"{what} contains a value that is not a finite number")


class BaseService:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.arm = core.arm

    # ----------------------------------------------------------- actions
    def _stored_action(self, identifier: int) -> Base_pb2.Action:
        if identifier not in DEFAULT_ACTIONS:
            raise KortexError(f"no action with identifier {identifier}", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.ENTITY_NOT_FOUND)
        name, angles = DEFAULT_ACTIONS[identifier]
        action = Base_pb2.Action(name=name)
        action.handle.identifier = identifier
        action.handle.action_type = Base_pb2.REACH_JOINT_ANGLES
        action.handle.permission = ACTION_PERMISSION
        for i, a in enumerate(angles):
            action.reach_joint_angles.joint_angles.joint_angles.add(joint_identifier=i, value=a)
        return action

    def read_all_actions(self, conn, msg):
        req = msg.parse(Base_pb2.RequestedActionType)
        out = Base_pb2.ActionList()
        for identifier in DEFAULT_ACTIONS:
            action = self._stored_action(identifier)
            if req.action_type in (Base_pb2.UNSPECIFIED_ACTION, action.handle.action_type):
                out.action_list.append(action)
        return out

    def read_action(self, conn, msg):
        return self._stored_action(msg.parse(Base_pb2.ActionHandle).identifier)

    def execute_from_reference(self, conn, msg):
        handle = msg.parse(Base_pb2.ActionHandle)
        self._execute(conn, self._stored_action(handle.identifier))

    def execute_action(self, conn, msg):
        self._execute(conn, msg.parse(Base_pb2.Action))

    def _execute(self, conn: Connection, action: Base_pb2.Action):
        return self.run_action(self.core.sessions.require(conn), action)

    def run_action(self, session, action: Base_pb2.Action):
        """Start ``action`` for ``session``; returns its motion / run id (None for instant actions)."""
        kind = action.WhichOneof("action_parameters")
        handle = Base_pb2.ActionHandle()
        handle.CopyFrom(action.handle)
        if kind is None:
            raise invalid("the action has no parameters (set one of reach_pose, reach_joint_angles, ...)",
                          Errors_pb2.CONTROL_NO_ACTION)
        executor = self.core.action_executors.get(kind)
        if executor is not None:  # gripper, delay, sequence: served by their own modules
            return executor(session, action, handle)
        builders = self._builders()
        if kind in builders:
            return self.core.start_motion(session, builders[kind](getattr(action, kind)), handle)
        if kind == "execute_action":  # a stored action, by its handle
            return self.run_action(session, self._stored_action(action.execute_action.identifier))
        if kind == "stop_action":
            self.stop(None, None)
        elif kind == "apply_emergency_stop":
            self._estop()
        elif kind == "clear_faults":
            with self.core.lock:
                self.arm.clear_faults()
        else:  # wrench, admittance, snapshot, mappings, change_*, GPIO, pre-computed trajectories
            raise KortexError(f"action type {kind} is not supported by the emulator", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.UNSUPPORTED_ACTION)
        return None

    def _builders(self) -> dict[str, Callable]:
        """Arm motions by action kind: each validates its parameters and returns a start function."""
        return {"reach_joint_angles": self._joint_motion, "reach_pose": self._pose_motion,
                "execute_waypoint_list": self._waypoint_motion, "send_twist_command": self._twist_motion,
                "send_joint_speeds": self._joint_speed_motion}

    def check_action(self, action: Base_pb2.Action) -> None:
        """Validate an arm motion's parameters, or a stored action's existence, without running it."""
        kind = action.WhichOneof("action_parameters")
        builders = self._builders()
        if kind in builders:
            builders[kind](getattr(action, kind))
        elif kind == "execute_action":
            self._stored_action(action.execute_action.identifier)

    # ------------------------------------------------------ motion builders
    def _joint_motion(self, cja: Base_pb2.ConstrainedJointAngles) -> Callable[[], int]:
        # the arm reports [0, 360); the joints' range is about +-150 deg, so the target is signed
        target = signed180(angles_from(cja.joint_angles))
        speed = duration = None
        c = cja.constraint
        if c.type == Base_pb2.JOINT_CONSTRAINT_SPEED:
            if not c.value > 0:
                raise invalid(f"joint speed constraint {c.value} deg/s must be positive", Errors_pb2.CONTROL_INVALID_SPEED)
            speed = float(c.value)
        elif c.type == Base_pb2.JOINT_CONSTRAINT_DURATION:
            if not c.value > 0:
                raise invalid(f"duration constraint {c.value} s must be positive", Errors_pb2.CONTROL_INVALID_DURATION)
            duration = float(c.value)
        return lambda: self.arm.reach_joint_angles(target, speed_deg_s=speed, duration_s=duration)

    def _pose_motion(self, cp: Base_pb2.ConstrainedPose) -> Callable[[], int]:
        pose = pose_from(cp.target_pose)
        check_finite(pose, "target pose")
        translation = orientation = duration = None
        which = cp.constraint.WhichOneof("type")
        if which == "speed":
            translation = float(cp.constraint.speed.translation) or None
            orientation = float(cp.constraint.speed.orientation) or None
            if translation is not None and translation < 0 or orientation is not None and orientation < 0:
                raise invalid("speed constraints must not be negative", Errors_pb2.CONTROL_INVALID_SPEED)
        elif which == "duration":
            if not cp.constraint.duration > 0:
                raise invalid(f"duration constraint {cp.constraint.duration} s must be positive",
                              Errors_pb2.CONTROL_INVALID_DURATION)
            duration = float(cp.constraint.duration)
        return lambda: self.arm.reach_pose(pose, translation_speed=translation, orientation_speed=orientation,
                                           duration_s=duration)

    def _waypoints(self, wl: Base_pb2.WaypointList):
        if not wl.waypoints:
            raise invalid("the waypoint list is empty")
        if len(wl.waypoints) > MAX_WAYPOINTS:  # checked under the robot's lock: 40,000 held Stop up 1.8 s
            raise invalid(f"{len(wl.waypoints)} waypoints; at most {MAX_WAYPOINTS} in one list",
                          Errors_pb2.VALUE_IS_ABOVE_MAXIMUM)
        kinds = {w.WhichOneof("type_of_waypoint") for w in wl.waypoints}
        if None in kinds:
            raise invalid("a waypoint has neither angular_waypoint nor cartesian_waypoint")
        if len(kinds) > 1:
            raise invalid("a waypoint list may not mix angular and Cartesian waypoints")
        kind = "cartesian" if kinds == {"cartesian_waypoint"} else "angular"
        points = []
        for i, w in enumerate(wl.waypoints):
            if kind == "cartesian":
                cw = w.cartesian_waypoint
                pose = pose_from(cw.pose)
                check_finite(pose, f"waypoint {i} pose")
                if cw.reference_frame not in (Common_pb2.CARTESIAN_REFERENCE_FRAME_UNSPECIFIED,
                                              Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE):
                    raise invalid(f"waypoint {i}: only CARTESIAN_REFERENCE_FRAME_BASE is supported",
                                  Errors_pb2.UNSUPPORTED_OPTION)
                # 0 = unset = the arm's limit
                points.append(CartesianWaypoint(pose=pose, blending_radius=float(cw.blending_radius),
                                                max_linear_speed=float(cw.maximum_linear_velocity) or None,
                                                max_angular_speed=float(cw.maximum_angular_velocity) or None))
            else:
                aw = w.angular_waypoint
                if len(aw.angles) != 6:
                    raise invalid(f"waypoint {i} has {len(aw.angles)} angles, expected 6",
                                  Errors_pb2.CONTROL_ACTUATOR_COUNT_MISMATCH)
                check_finite(aw.angles, f"waypoint {i} angles")
                if len(aw.maximum_velocities):
                    raise invalid(f"waypoint {i}: maximum_velocities is not supported by the emulator",
                                  Errors_pb2.UNSUPPORTED_OPTION)
                points.append(AngularWaypoint(angles_deg=signed180(np.array(aw.angles, dtype=float)),
                                              duration_s=float(aw.duration) or None))
        return kind, points

    def _waypoint_motion(self, wl: Base_pb2.WaypointList) -> Callable[[], int]:
        kind, points = self._waypoints(wl)
        # play_waypoints validates and raises MotionError, which start_motion maps to a Kortex error
        return lambda: self.arm.play_waypoints(points, kind, use_optimal_blending=wl.use_optimal_blending)

    def _twist_motion(self, tc: Base_pb2.TwistCommand) -> Callable[[], int]:
        t = tc.twist
        values = (t.linear_x, t.linear_y, t.linear_z, t.angular_x, t.angular_y, t.angular_z)
        check_finite(values, "twist")  # (one per twist, 40 Hz: no np.r_, which costs more than the rest)
        linear, angular = np.array(values[:3], dtype=float), np.array(values[3:], dtype=float)
        frame = {Common_pb2.CARTESIAN_REFERENCE_FRAME_TOOL: "tool"}.get(tc.reference_frame, "base")
        return lambda: self.arm.set_twist(linear, angular, frame=frame)

    def _joint_speed_motion(self, js: Base_pb2.JointSpeeds) -> Callable[[], int]:
        speeds = np.zeros(6)
        if len(js.joint_speeds) > 6:
            raise invalid(f"{len(js.joint_speeds)} joint speeds given, the arm has 6",
                          Errors_pb2.CONTROL_ACTUATOR_COUNT_MISMATCH)
        for s in js.joint_speeds:
            if s.joint_identifier >= 6:
                raise invalid(f"joint identifier {s.joint_identifier} is out of range 0..5")
            if not math.isfinite(s.value):
                raise invalid(f"joint {s.joint_identifier} speed is not finite")
            speeds[s.joint_identifier] = s.value
        return lambda: self.arm.set_joint_speeds(speeds)

    # ------------------------------------------------------------ commands
    def _session(self, conn):
        return self.core.sessions.require(conn)

    def send_twist(self, conn, msg):
        self.core.start_motion(self._session(conn), self._twist_motion(msg.parse(Base_pb2.TwistCommand)))

    def send_joint_speeds(self, conn, msg):
        self.core.start_motion(self._session(conn), self._joint_speed_motion(msg.parse(Base_pb2.JointSpeeds)))

    def play_cartesian(self, conn, msg):
        handle = Base_pb2.ActionHandle(action_type=Base_pb2.REACH_POSE, permission=ACTION_PERMISSION)
        self.core.start_motion(self._session(conn), self._pose_motion(msg.parse(Base_pb2.ConstrainedPose)), handle)

    def play_joint(self, conn, msg):
        handle = Base_pb2.ActionHandle(action_type=Base_pb2.REACH_JOINT_ANGLES, permission=ACTION_PERMISSION)
        self.core.start_motion(self._session(conn), self._joint_motion(msg.parse(Base_pb2.ConstrainedJointAngles)),
                               handle)

    def execute_waypoints(self, conn, msg):
        wl = msg.parse(Base_pb2.WaypointList)
        handle = Base_pb2.ActionHandle(identifier=0, action_type=Base_pb2.EXECUTE_WAYPOINT_LIST,
                                       permission=ACTION_PERMISSION)
        self.core.start_motion(self._session(conn), self._waypoint_motion(wl), handle)

    def validate_waypoints(self, conn, msg):
        wl = msg.parse(Base_pb2.WaypointList)
        report = Base_pb2.WaypointValidationReport()
        try:
            kind, points = self._waypoints(wl)
            problems = self.arm.validate_waypoints(points, kind, use_optimal_blending=wl.use_optimal_blending)
        except KortexError as exc:
            problems = [(0, exc.sub_code_name, exc.message)]
        for index, sub, text in problems:
            e = report.trajectory_error_report.trajectory_error_elements.add()
            e.error_type = _trajectory_error_type(sub)
            e.waypoint_index = e.index = max(index, 0)  # the robot reports -1 for the whole list
            e.message = text
        return report

    def stop(self, conn, msg):
        with self.core.lock:
            self.arm.stop()
        self.core.run_stop_hooks("stop")

    def stop_action(self, conn, msg):
        return self.stop(conn, msg)

    def _estop(self) -> None:
        with self.core.lock:
            self.arm.estop()
        self.core.run_stop_hooks("estop")

    def estop(self, conn, msg):
        self._estop()

    def clear_faults(self, conn, msg):
        with self.core.lock:
            self.arm.clear_faults()
        self.core.publish_pending()

    # ---------------------------------------------------------- servoing
    def get_servoing(self, conn, msg):
        return Base_pb2.ServoingModeInformation(servoing_mode=self.core.servoing_mode)

    def set_servoing(self, conn, msg):
        session = self._session(conn)
        mode = msg.parse(Base_pb2.ServoingModeInformation).servoing_mode
        if mode not in (Base_pb2.SINGLE_LEVEL_SERVOING, Base_pb2.LOW_LEVEL_SERVOING):
            raise invalid(f"servoing mode {mode} is not supported (SINGLE_LEVEL_SERVOING or LOW_LEVEL_SERVOING)",
                          Errors_pb2.UNSUPPORTED_OPTION)
        core = self.core
        with core.lock:
            if mode == Base_pb2.LOW_LEVEL_SERVOING:
                if core.low_level_owner not in (None, session.id):
                    raise KortexError("another session holds low-level servoing", Errors_pb2.ERROR_DEVICE,
                                      Errors_pb2.SESSION_NOT_IN_CONTROL)
                if self.arm.busy:
                    self.arm.stop()
                self.arm.set_low_level(True)
                core.low_level_owner = session.id
            else:
                if core.servoing_mode == Base_pb2.LOW_LEVEL_SERVOING:
                    self.arm.set_low_level(False)
                core.low_level_owner = None
            changed = core.servoing_mode != mode
            core.servoing_mode = mode
        if changed:
            core.publish_servoing_mode()

    # ------------------------------------------------------- measurements
    def cartesian_pose(self, conn, msg):
        with self.core.lock:
            return fill_pose(Base_pb2.Pose(), self.arm.tool_pose())

    def joint_angles(self, conn, msg):
        with self.core.lock:
            return joint_angles_msg(self.arm.joint_positions_deg())

    def forward_kinematics(self, conn, msg):
        q = signed180(angles_from(msg.parse(Base_pb2.JointAngles)))
        with self.core.robot() as arm:
            return fill_pose(Base_pb2.Pose(), arm.forward_kinematics(q))

    def inverse_kinematics(self, conn, msg):
        data = msg.parse(Base_pb2.IKData)
        pose = pose_from(data.cartesian_pose)
        check_finite(pose, "IK target pose")
        guess = None
        if len(data.guess.joint_angles):
            guess = signed180(angles_from(data.guess))
        with self.core.robot() as arm:
            q = arm.inverse_kinematics(pose, guess_deg=guess)
        return joint_angles_msg(q)

    def arm_state(self, conn, msg):
        out = Base_pb2.ArmStateInformation(active_state=self.core.arm_state())
        return out

    def actuator_count(self, conn, msg):
        return Base_pb2.ActuatorInformation(count=6)

    def product_configuration(self, conn, msg):
        pc = ProductConfiguration_pb2.CompleteProductConfiguration()
        pc.kin = "EMULATED-GEN3-LITE"
        pc.model = ProductConfiguration_pb2.MODEL_ID_L31
        pc.degree_of_freedom = 6
        _set_enum(pc, "base_type", "BASE_TYPE_L31_FIXED")
        _set_enum(pc, "end_effector_type", "END_EFFECTOR_TYPE_L31_GRIPPER_2F")
        _set_enum(pc, "interface_module_type", "INTERFACE_MODULE_TYPE_L31")  # the gripper's interconnect
        _set_enum(pc, "vision_module_type", "VISION_MODULE_TYPE_NOT_INSTALLED")
        _set_enum(pc, "arm_laterality", "ARM_LATERALITY_NOT_APPLICABLE")
        _set_enum(pc, "wrist_type", "WRIST_TYPE_NOT_APPLICABLE")
        return pc

    def _joint_limits(self, values, kind) -> Base_pb2.JointsLimitationsList:
        out = Base_pb2.JointsLimitationsList()
        for i, v in enumerate(values):
            out.joints_limitations.add(joint_identifier=i, type=kind, value=float(v))
        return out

    def joint_speed_hard_limits(self, conn, msg):
        return self._joint_limits(self.arm.joint_speed_limits_deg_s, Base_pb2.VELOCITY_LIMITATION)

    def joint_speed_soft_limits(self, conn, msg):
        return self._joint_limits(self.arm.joint_speed_limits_deg_s, Base_pb2.VELOCITY_LIMITATION)

    def twist_hard_limits(self, conn, msg):
        cfg = self.arm.config
        return Base_pb2.TwistLimitation(linear=float(self.core.config.speed_limit),
                                        angular=float(cfg.angular_speed_limit))

    def twist_soft_limits(self, conn, msg):
        cfg = self.arm.config
        return Base_pb2.TwistLimitation(linear=float(self.core.soft_twist_linear),
                                        angular=float(cfg.angular_speed_limit))

    def trajectory_error_report(self, conn, msg):
        return Base_pb2.TrajectoryErrorReport()

    # ------------------------------------------------------- notifications
    def subscriber(self, topic_uid: int):
        def handler(conn, msg):
            self._session(conn)
            msg.parse(Common_pb2.NotificationOptions)
            handle = self.core.notifier.subscribe(conn, topic_uid)
            return Common_pb2.NotificationHandle(identifier=handle)

        return handler

    def unsubscribe(self, conn, msg):
        handle = msg.parse(Common_pb2.NotificationHandle).identifier
        if not self.core.notifier.unsubscribe(conn, handle):
            raise KortexError(f"no subscription with handle {handle} on this connection", Errors_pb2.ERROR_DEVICE,
                              Errors_pb2.ENTITY_NOT_FOUND)


def _set_enum(msg, field: str, value_name: str) -> None:
    enum = msg.DESCRIPTOR.fields_by_name[field].enum_type
    if enum is not None and value_name in enum.values_by_name:
        setattr(msg, field, enum.values_by_name[value_name].number)


def _trajectory_error_type(sub_name: str) -> int:
    mapping = {
        "CONTROL_OUTSIDE_WORKSPACE": "TRAJECTORY_ERROR_TYPE_OUTSIDE_WORKSPACE",
        "CONTROL_ACTUATOR_COUNT_MISMATCH": "TRAJECTORY_ERROR_TYPE_ACTUATOR_COUNT_MISMATCH",
        "CONTROL_INVALID_DURATION": "TRAJECTORY_ERROR_TYPE_INVALID_DURATION",
        "CONTROL_LARGE_SPEED": "TRAJECTORY_ERROR_TYPE_LARGE_SPEED",
        "CONTROL_INVALID_SPEED": "TRAJECTORY_ERROR_TYPE_INVALID_SPEED",
        "CONTROL_JOINT_POSITION_LIMIT": "TRAJECTORY_ERROR_TYPE_JOINT_POSITION_LIMIT",
        "CONTROL_WRONG_STARTING_POINT": "TRAJECTORY_ERROR_TYPE_WRONG_STARTING_POINT",
    }
    name = mapping.get(sub_name, "TRAJECTORY_ERROR_TYPE_INVALID_POSITION")
    try:
        return Base_pb2.TrajectoryErrorType.Value(name)
    except ValueError:
        return 0


def register(table: ServiceTable, core: EmulatorCore) -> None:
    s = BaseService(core)
    core.execute_action, core.check_action = s.run_action, s.check_action
    routes = {
        "ReadAllActions": s.read_all_actions,
        "ReadAction": s.read_action,
        "ExecuteActionFromReference": s.execute_from_reference,
        "ExecuteAction": s.execute_action,
        "StopAction": s.stop_action,
        "Stop": s.stop,
        "ApplyEmergencyStop": s.estop,
        "ClearFaults": s.clear_faults,
        "SendTwistCommand": s.send_twist,
        "SendJointSpeedsCommand": s.send_joint_speeds,
        "PlayCartesianTrajectory": s.play_cartesian,
        "PlayJointTrajectory": s.play_joint,
        "ExecuteWaypointTrajectory": s.execute_waypoints,
        "ValidateWaypointList": s.validate_waypoints,
        "GetServoingMode": s.get_servoing,
        "SetServoingMode": s.set_servoing,
        "GetMeasuredCartesianPose": s.cartesian_pose,
        "GetMeasuredJointAngles": s.joint_angles,
        "ComputeForwardKinematics": s.forward_kinematics,
        "ComputeInverseKinematics": s.inverse_kinematics,
        "GetArmState": s.arm_state,
        "GetActuatorCount": s.actuator_count,
        "GetProductConfiguration": s.product_configuration,
        "GetAllJointsSpeedHardLimitation": s.joint_speed_hard_limits,
        "GetAllJointsSpeedSoftLimitation": s.joint_speed_soft_limits,
        "GetTwistHardLimitation": s.twist_hard_limits,
        "GetTwistSoftLimitation": s.twist_soft_limits,
        "GetTrajectoryErrorReport": s.trajectory_error_report,
        "OnNotificationActionTopic": s.subscriber(ACTION_TOPIC),
        "OnNotificationArmStateTopic": s.subscriber(ARM_STATE_TOPIC),
        "OnNotificationServoingModeTopic": s.subscriber(SERVOING_TOPIC),
        "Unsubscribe": s.unsubscribe,
    }
    for name, handler in routes.items():
        table.register(uid(f"Base.{name}"), handler)
