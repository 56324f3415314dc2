"""The ``kortex://`` backend: a Gen3-lite (real or emulated) through the Kortex wire layer."""
from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from typing import Callable, Iterator, Optional, Sequence

from google.protobuf.message import Message as PbMessage

from ..geometry import CARTESIAN_ACCEL_CM_S2
from ..kortex import interrupts
from ..kortex.errors import KortexConnectionError, KortexError
from ..kortex.ids import BASE, uid
from ..kortex.router import Router
from ..kortex.session import SessionManager
from ..kortex.transport import TcpTransport, UdpTransport
from ..pb import Base_pb2, BaseCyclic_pb2, Common_pb2, ControlConfig_pb2, Errors_pb2, ProductConfiguration_pb2
from .driver import ArmDriver, ArmInfo, ArmLimits, FeedbackSample, MotionResult, MAX_SPEED_CM_S
from .errors import ArmCommandError, ArmError, check_timeout, finite, ArmConnectionError, ArmTimeoutError, ArmMotionAborted, translate
from .gripper import Gripper, gripper_position_from_feedback
from .monitor import CommandMonitor
from .table import TableFrame
from .url import ArmUrl

log = logging.getLogger(__name__)
UDP_FALLBACK_LOG = logging.getLogger(__name__ + ".udp_fallback")  # the one warning a checklist reports itself

HOME_ACTION = "Home"
_handle_ids = itertools.count(20000)


def _pose_tuple(p: Base_pb2.Pose) -> tuple[float, ...]:
    return (p.x, p.y, p.z, p.theta_x, p.theta_y, p.theta_z)


PLANE_TOLERANCE_CM = 0.5  # how far below the table's plane a joint target may put the tool
CLEAR_OF_TABLE_CM = 5.0  # above the plane by less, a joint target must put the tool over the table
MAX_BLENDING_RADIUS_CM = 20.0  # rounds a corner of the path; more than the table's scale is a mistake


class KortexArm(ArmDriver):
    def __init__(self, url: ArmUrl, table: Optional[TableFrame] = None, margin_cm: float = 1.0,
                 max_speed_cm_s: float = MAX_SPEED_CM_S, connect: bool = True) -> None:
        if not 0 < max_speed_cm_s <= MAX_SPEED_CM_S:
            raise ValueError(f"max_speed_cm_s {max_speed_cm_s} must be in (0, {MAX_SPEED_CM_S}]")
        self.url = url
        self.table = table or TableFrame()
        self.margin_cm = margin_cm
        self.max_speed_cm_s = max_speed_cm_s
        self.options = url.options
        self._lock = threading.RLock()
        self._router: Optional[Router] = None
        self._session: Optional[SessionManager] = None
        self._udp_router: Optional[Router] = None
        self._udp_session: Optional[SessionManager] = None
        self._action_sub: Optional[int] = None
        self._events = threading.Condition()
        self._last_event: dict[int, Base_pb2.ActionNotification] = {}
        self._motion_handle: Optional[int] = None
        self._lost: Optional[BaseException] = None
        self._closed = False
        # velocity streaming and its watchdog
        self._last_velocity_t = 0.0
        self._streaming = False
        self._stream_lost = False  # the connection was lost under a velocity stream (set_velocity says so)
        self.monitor = CommandMonitor(self.options.accel_limit_cm_s2)
        self._watchdog_stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="arm-watchdog", daemon=True)
        self._position_cache: tuple[float, tuple[float, float]] = (0.0, (math.nan, math.nan))
        self._held_feedback: Optional[bytes] = None  # see hold_feedback
        self.udp_error: Optional[KortexError] = None  # why the UDP session could not be made, if so
        self.gripper = Gripper(self._call)  # arm.gripper(0.5), arm.gripper.open(), .close(), .state()
        if connect:
            self._connect()
        self._watchdog.start()

    # ========================================================= connection
    def _connect(self) -> None:
        url = self.url
        try:
            router = Router(TcpTransport(url.host, url.port, connect_timeout=self.options.rpc_timeout_s),
                            spin_s=self.options.spin_us * 1e-6)
        except KortexError as exc:
            raise translate(exc, f"connecting to {url.redacted()}") from None
        session = SessionManager(router)
        try:
            session.create(url.username, url.password, self.options.session_timeout_ms,
                           self.options.connection_timeout_ms, timeout=self.options.rpc_timeout_s)
        except KortexError as exc:
            router.close()
            raise translate(exc, f"opening a session on {url.redacted()}") from None
        router.on_connection_lost = self._on_lost
        self._router, self._session, self._lost = router, session, None
        self._subscribe_actions()
        if self.options.udp_port:
            self._open_udp()

    def _open_udp(self) -> None:
        self.udp_error = None
        try:
            udp = Router(UdpTransport(self.url.host, self.options.udp_port), spin_s=self.options.spin_us * 1e-6)
            session = SessionManager(udp)
            session.create(self.url.username, self.url.password, self.options.session_timeout_ms,
                           self.options.connection_timeout_ms, timeout=min(1.0, self.options.rpc_timeout_s))
        except KortexError as exc:
            self.udp_error = exc
            UDP_FALLBACK_LOG.warning("no UDP session on %s:%s (%s); cyclic feedback will use TCP", self.url.host,
                                     self.options.udp_port, exc)
            try:
                udp.close()
            except Exception:
                pass
            return
        self._udp_router, self._udp_session = udp, session

    def _subscribe_actions(self) -> None:
        handle = self._router.call(uid("Base.OnNotificationActionTopic"),
                                   Common_pb2.NotificationOptions(type=Common_pb2.NOTIFICATION_TYPE_EVENT),
                                   Common_pb2.NotificationHandle, timeout=self.options.rpc_timeout_s)
        self._action_sub = handle.identifier
        self._router.subscribe(BASE, handle.identifier, self._on_action)

    def _on_action(self, payload: bytes) -> None:
        note = Base_pb2.ActionNotification()
        try:
            note.ParseFromString(payload)
        except Exception:
            log.warning("undecodable action notification dropped")
            return
        with self._events:
            self._last_event[note.handle.identifier] = note
            self._events.notify_all()

    def _on_lost(self, exc: BaseException) -> None:
        self._lost = exc
        self._stream_lost = self._stream_lost or self._streaming  # said at the next command
        log.error("connection to %s lost: %s", self.url.redacted(), exc)

    def _reconnect(self) -> None:
        """After a lost connection: reconnect (with retries) and stop the arm before anything else.
        The back-off waits happen outside the driver's lock (other threads keep their answers);
        a thread that finds the connection already restored by another one returns at once."""
        last: Optional[BaseException] = None
        for attempt in range(self.options.retries):
            time.sleep(0.2 * (2 ** attempt))
            with self._lock:
                if self._router is not None and self._router.connected:
                    return
                try:
                    self._teardown()
                    self._connect()
                    self._router.call(uid("Base.Stop"), timeout=self.options.rpc_timeout_s)
                    log.warning("reconnected to %s and stopped the arm", self.url.redacted())
                    self._end_stream()  # the stream starts again from rest, as the arm now is
                    return
                except KortexError as exc:
                    last = exc
                    log.warning("reconnect attempt %d to %s failed: %s", attempt + 1, self.url.redacted(), exc)
        raise ArmConnectionError(
            f"lost the connection to {self.url.redacted()} and could not reconnect after "
            f"{self.options.retries} attempts ({last or self._lost})", sub_code="DEVICE_DISCONNECTED",
            hint="The arm's own watchdog stops any motion after the connection timeout; check the network")

    def _live_router(self, name: str, motion: bool) -> Router:
        """The connected router; a lost connection is restored first (and a motion is not sent on it)."""
        with self._lock:
            router = self._router
        if router is not None and router.connected:
            return router
        self._reconnect()
        if motion:
            raise ArmConnectionError(
                f"{name} not sent: the connection had been lost; it is restored and the arm was stopped",
                sub_code="DEVICE_DISCONNECTED", hint="Re-issue the command")
        return self._router

    def _call(self, name: str, request: Optional[PbMessage] = None, response_type=None,
              timeout: Optional[float] = None, motion: bool = False):
        """One RPC with the driver's error vocabulary; reconnects after a lost connection. Every
        failure, a second one after reconnecting included, comes out as an ArmError."""
        if self._closed:
            raise ArmConnectionError(f"{name}: the driver is closed", sub_code="DEVICE_DISCONNECTED")
        self._held_feedback = None  # the arm may change from this call on
        timeout = self.options.rpc_timeout_s if timeout is None else timeout
        router = self._live_router(name, motion)
        try:
            return router.call(uid(name), request, response_type, timeout=timeout)
        except KortexConnectionError as exc:
            lost = exc
        except KortexError as exc:
            raise translate(exc, name) from None
        self._reconnect()
        if motion:
            raise ArmConnectionError(f"{name}: {lost.message}; the connection is restored and the arm was stopped",
                                     lost.error_code, lost.sub_code, hint="Re-issue the command")
        try:
            return self._router.call(uid(name), request, response_type, timeout=timeout)
        except KortexError as exc:
            raise translate(exc, name) from None

    def _teardown(self) -> None:
        for session, router in ((self._udp_session, self._udp_router), (self._session, self._router)):
            if session is not None:
                session.close(timeout=0.5)
            if router is not None:
                router.close()
        self._router = self._session = self._udp_router = self._udp_session = None

    def close(self) -> None:
        if self._closed:
            return
        self._watchdog_stop.set()
        if self._streaming and self._router is not None and self._router.connected:
            try:
                self._router.call(uid("Base.Stop"), timeout=1.0)
            except KortexError:
                pass
        self._end_stream()
        self._closed = True
        if self._router is not None and self._router.connected and self._action_sub:
            try:
                self._router.call(uid("Base.Unsubscribe"), Common_pb2.NotificationHandle(identifier=self._action_sub),
                                  timeout=1.0)
            except KortexError:
                pass
        self._teardown()

    # ============================================================ reading
    @property
    def cyclic_transport(self) -> str:
        """Where cyclic feedback comes from: "udp" (BaseCyclic on the UDP port) or "tcp" (fallback)."""
        return "udp" if self._udp_router is not None else "tcp"

    def info(self) -> ArmInfo:
        pc = self._call("Base.GetProductConfiguration", response_type=ProductConfiguration_pb2.CompleteProductConfiguration)
        count = self._call("Base.GetActuatorCount", response_type=Base_pb2.ActuatorInformation).count
        model = ProductConfiguration_pb2.ModelId.Name(pc.model) if pc.model in ProductConfiguration_pb2.ModelId.values() \
            else str(pc.model)
        return ArmInfo(model=model, degrees_of_freedom=pc.degree_of_freedom, actuator_count=count, serial=pc.kin)

    def limits(self) -> ArmLimits:
        lim = self._call("ControlConfig.GetKinematicHardLimits", response_type=ControlConfig_pb2.KinematicLimits)
        return ArmLimits(lim.twist_linear, lim.twist_angular, tuple(lim.joint_speed_limits),
                         tuple(lim.joint_acceleration_limits))

    def arm_state(self) -> str:
        state = self._call("Base.GetArmState", response_type=Base_pb2.ArmStateInformation).active_state
        return Common_pb2.ArmState.Name(state) if state in Common_pb2.ArmState.values() else str(state)

    def servoing_mode(self) -> str:
        mode = self._call("Base.GetServoingMode", response_type=Base_pb2.ServoingModeInformation).servoing_mode
        return Base_pb2.ServoingMode.Name(mode) if mode in Base_pb2.ServoingMode.values() else str(mode)

    def set_servoing_mode(self, mode: str) -> None:
        value = Base_pb2.ServoingMode.Value(mode)
        self._call("Base.SetServoingMode", Base_pb2.ServoingModeInformation(servoing_mode=value))

    def pose(self) -> tuple[float, ...]:
        p = _pose_tuple(self._call("Base.GetMeasuredCartesianPose", response_type=Base_pb2.Pose))
        self._position_cache = (time.monotonic(), self.table.to_table(p[0], p[1]))
        return p

    def joint_angles(self) -> tuple[float, ...]:
        ja = self._call("Base.GetMeasuredJointAngles", response_type=Base_pb2.JointAngles)
        return tuple(a.value for a in sorted(ja.joint_angles, key=lambda a: a.joint_identifier))

    def feedback(self, deadline_s: Optional[float] = None) -> FeedbackSample:
        """One sample. Without ``deadline_s`` a UDP request that fails is repeated over TCP; with it
        (a cyclic loop's deadline) the sample comes over UDP within it or ``ArmTimeoutError`` is
        raised (METHOD_TIMEOUT), since a sample fetched after the deadline is of no use to the loop.
        A sample given to ``hold_feedback`` since the last call is returned instead, once."""
        held, self._held_feedback = self._held_feedback, None
        if held is not None:
            return self._sample(BaseCyclic_pb2.Feedback.FromString(held))
        router = self._udp_router if self._udp_router is not None and self._udp_router.connected else None
        if deadline_s is not None:
            return self._sample(self._feedback_by(router, deadline_s))
        if router is not None:
            try:
                fb = router.call(uid("BaseCyclic.RefreshFeedback"), None, BaseCyclic_pb2.Feedback,
                                 timeout=min(0.5, self.options.rpc_timeout_s))
            except KortexError as exc:
                log.debug("UDP feedback failed (%s); using TCP", exc)
                fb = self._call("BaseCyclic.RefreshFeedback", response_type=BaseCyclic_pb2.Feedback)
        else:
            fb = self._call("BaseCyclic.RefreshFeedback", response_type=BaseCyclic_pb2.Feedback)
        return self._sample(fb)

    def hold_feedback(self, payload: bytes) -> None:
        """Keep a serialized BaseCyclic.Feedback that reached the caller another way, for the next
        ``feedback()`` to return instead of asking the arm: a lockstep emulator's advance answers
        the arm's state at its end, and while its clock stands still that state cannot change.
        Any RPC to the arm first drops it (the arm may change from then on); an empty payload
        holds nothing."""
        self._held_feedback = payload or None

    def _feedback_by(self, udp: Optional[Router], deadline_s: float) -> BaseCyclic_pb2.Feedback:
        if not (finite(deadline_s) and deadline_s > 0):
            raise ValueError(f"feedback deadline {deadline_s} s must be a positive number")
        if udp is None:
            return self._call("BaseCyclic.RefreshFeedback", response_type=BaseCyclic_pb2.Feedback, timeout=deadline_s)
        try:
            return udp.call(uid("BaseCyclic.RefreshFeedback"), None, BaseCyclic_pb2.Feedback, timeout=deadline_s)
        except KortexError as exc:
            raise translate(exc, "BaseCyclic.RefreshFeedback over UDP") from None

    def _sample(self, fb: BaseCyclic_pb2.Feedback) -> FeedbackSample:
        b = fb.base
        pose = (b.tool_pose_x, b.tool_pose_y, b.tool_pose_z, b.tool_pose_theta_x, b.tool_pose_theta_y,
                b.tool_pose_theta_z)
        twist = (b.tool_twist_linear_x, b.tool_twist_linear_y, b.tool_twist_linear_z, b.tool_twist_angular_x,
                 b.tool_twist_angular_y, b.tool_twist_angular_z)
        pos = self.table.to_table(pose[0], pose[1])
        now = time.monotonic()
        self._position_cache = (now, pos)
        return FeedbackSample(
            t=now, frame_id=fb.frame_id, tool_pose=pose, tool_twist=twist,
            joints_deg=tuple(a.position for a in fb.actuators), joint_speeds_deg_s=tuple(a.velocity for a in fb.actuators),
            position_cm=pos, velocity_cm_s=self.table.velocity_to_table(twist[0], twist[1]), arm_state=b.active_state,
            gripper_position=gripper_position_from_feedback(fb))

    def iter_feedback(self, rate_hz: float = 100.0, duration_s: Optional[float] = None) -> Iterator[FeedbackSample]:
        if not 0 < rate_hz <= 1000:
            raise ValueError(f"feedback rate {rate_hz} Hz must be in (0, 1000]")
        period = 1.0 / rate_hz
        start = next_t = time.monotonic()
        while not self._closed and (duration_s is None or time.monotonic() - start < duration_s):
            yield self.feedback()
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -period:  # behind: do not burst to catch up
                next_t = time.monotonic()

    def on_feedback(self, callback: Callable[[FeedbackSample], None], rate_hz: float = 100.0) -> Callable[[], None]:
        stop = threading.Event()

        def run() -> None:
            try:
                for sample in self.iter_feedback(rate_hz):
                    if stop.is_set():
                        return
                    callback(sample)
            except KortexError as exc:
                log.error("feedback stream ended: %s", exc)

        thread = threading.Thread(target=run, name="arm-feedback", daemon=True)
        thread.start()

        def cancel() -> None:
            stop.set()
            thread.join(timeout=2.0)

        return cancel

    # ============================================================= motion
    def _check_target(self, x_cm: float, y_cm: float, what: str = "target") -> None:
        if not (finite(x_cm) and finite(y_cm)):
            raise ArmCommandError(f"{what} ({x_cm}, {y_cm}) is not a finite position", sub_code="INVALID_PARAM")
        if not self.table.inside(x_cm, y_cm, self.margin_cm):
            w, h = self.table.table_size_cm
            raise ArmCommandError(
                f"{what} ({x_cm:.1f}, {y_cm:.1f}) cm is outside the table workspace "
                f"[{self.margin_cm:g}, {w - self.margin_cm:g}] x [{self.margin_cm:g}, {h - self.margin_cm:g}] cm",
                sub_code="CONTROL_OUTSIDE_WORKSPACE", hint="Targets must lie on the table, away from its edges")

    def _check_joint_target(self, target: Base_pb2.JointAngles) -> None:
        """Where joint angles put the tool, by the arm's own forward kinematics: never below the
        table's plane, and near its height only over the table (joint angles had no check at all:
        a move_joints ended 32.5 cm below the plane, another off the table)."""
        pose = self._call("Base.ComputeForwardKinematics", target, Base_pb2.Pose)
        x, y = self.table.to_table(pose.x, pose.y)
        below_cm = 100.0 * (self.table.plane_z_m - pose.z)
        if below_cm > PLANE_TOLERANCE_CM:
            raise ArmCommandError(f"those joint angles put the tool {below_cm:.1f} cm below the table's plane",
                                  sub_code="CONTROL_OUTSIDE_WORKSPACE", hint="The tool would meet the table")
        if -below_cm < CLEAR_OF_TABLE_CM and not self.table.inside(x, y, self.margin_cm):
            raise ArmCommandError(f"those joint angles put the tool at table ({x:.1f}, {y:.1f}) cm, off the table "
                                  f"at its height", sub_code="CONTROL_OUTSIDE_WORKSPACE",
                                  hint=f"Off the table the tool must be {CLEAR_OF_TABLE_CM:g} cm above its plane")

    def _check_speed(self, speed_cm_s: float) -> None:
        if not (finite(speed_cm_s) and speed_cm_s > 0):
            raise ArmCommandError(f"speed {speed_cm_s} cm/s must be a positive number", sub_code="CONTROL_INVALID_SPEED")
        if speed_cm_s > self.max_speed_cm_s + 1e-9:
            raise ArmCommandError(f"speed {speed_cm_s:.1f} cm/s is above the limit {self.max_speed_cm_s:g} cm/s",
                                  sub_code="CONTROL_LARGE_SPEED",
                                  hint="The Gen3-lite moves its end-effector at most 25 cm/s")

    def _new_handle(self, action_type: int) -> Base_pb2.ActionHandle:
        handle = Base_pb2.ActionHandle(identifier=next(_handle_ids) & 0xFFFFFFFF, action_type=action_type, permission=7)
        with self._events:
            self._last_event.pop(handle.identifier, None)
            self._motion_handle = handle.identifier
        return handle

    def _execute(self, action: Base_pb2.Action, wait: bool, timeout_s: float) -> Optional[MotionResult]:
        check_timeout(timeout_s)
        self._end_stream()
        try:
            self._call("Base.ExecuteAction", action, motion=True)
        except ArmError:  # refused: there is no motion to wait for (wait_motion said so only after its timeout)
            with self._events:
                if self._motion_handle == action.handle.identifier:
                    self._motion_handle = None
            raise
        return self.wait_motion(timeout_s) if wait else None

    def home(self, timeout_s: float = 60.0) -> MotionResult:
        self._end_stream()
        actions = self._call("Base.ReadAllActions", Base_pb2.RequestedActionType(action_type=Base_pb2.REACH_JOINT_ANGLES),
                             Base_pb2.ActionList)
        home = next((a for a in actions.action_list if a.name == HOME_ACTION), None)
        if home is None:
            raise ArmCommandError("the arm has no action named 'Home'", sub_code="ENTITY_NOT_FOUND")
        with self._events:
            self._last_event.pop(home.handle.identifier, None)
            self._motion_handle = home.handle.identifier
        self._call("Base.ExecuteActionFromReference", home.handle, motion=True)
        return self.wait_motion(timeout_s)

    def move_to(self, x_cm: float, y_cm: float, speed_cm_s: float = 10.0, wait: bool = True,
                timeout_s: float = 60.0) -> Optional[MotionResult]:
        self._check_target(x_cm, y_cm)
        self._check_speed(speed_cm_s)
        action = Base_pb2.Action(name="neucf move_to")
        action.handle.CopyFrom(self._new_handle(Base_pb2.REACH_POSE))
        p = action.reach_pose.target_pose
        p.x, p.y, p.z, p.theta_x, p.theta_y, p.theta_z = self.table.pose(x_cm, y_cm)
        action.reach_pose.constraint.speed.translation = speed_cm_s / 100.0
        return self._execute(action, wait, timeout_s)

    def move_joints(self, angles_deg: Sequence[float], speed_deg_s: float = 20.0, wait: bool = True,
                    timeout_s: float = 60.0) -> Optional[MotionResult]:
        angles = list(angles_deg) if isinstance(angles_deg, (list, tuple)) or hasattr(angles_deg, "tolist") else []
        if len(angles) != 6 or not all(finite(a) for a in angles):
            raise ArmCommandError(f"move_joints needs 6 finite angles, got {angles_deg!r}",
                                  sub_code="CONTROL_ACTUATOR_COUNT_MISMATCH")
        if not (finite(speed_deg_s) and speed_deg_s > 0):
            raise ArmCommandError(f"joint speed {speed_deg_s} deg/s must be positive", sub_code="CONTROL_INVALID_SPEED")
        target = Base_pb2.JointAngles()
        for i, a in enumerate(angles):
            target.joint_angles.add(joint_identifier=i, value=float(a) % 360.0)
        self._check_joint_target(target)
        action = Base_pb2.Action(name="neucf move_joints")
        action.handle.CopyFrom(self._new_handle(Base_pb2.REACH_JOINT_ANGLES))
        cja = action.reach_joint_angles
        cja.joint_angles.CopyFrom(target)
        cja.constraint.type = Base_pb2.JOINT_CONSTRAINT_SPEED
        cja.constraint.value = speed_deg_s
        return self._execute(action, wait, timeout_s)

    def move_to_pose(self, pose: Sequence[float], speed_m_s: float = 0.1, wait: bool = True,
                     timeout_s: float = 60.0) -> Optional[MotionResult]:
        """Reach a base-frame pose (m, deg); the table workspace check does not apply (bring-up use)."""
        if len(pose) != 6 or not all(finite(v) for v in pose):  # NaN went to the arm
            raise ArmCommandError(f"pose {list(pose)!r} must be 6 finite numbers (x, y, z m; theta_x, theta_y, "
                                  f"theta_z deg)", sub_code="INVALID_PARAM")
        self._check_speed(speed_m_s * 100.0)
        action = Base_pb2.Action(name="neucf move_to_pose")
        action.handle.CopyFrom(self._new_handle(Base_pb2.REACH_POSE))
        p = action.reach_pose.target_pose
        p.x, p.y, p.z, p.theta_x, p.theta_y, p.theta_z = (float(v) for v in pose)
        action.reach_pose.constraint.speed.translation = speed_m_s
        return self._execute(action, wait, timeout_s)

    def follow_path(self, points_cm: Sequence[tuple[float, float]], speed_cm_s: float = 10.0,
                    blending_radius_cm: float = 0.0, wait: bool = True, timeout_s: float = 120.0) -> Optional[MotionResult]:
        if not len(points_cm):
            raise ValueError("follow_path needs at least one point")
        if not (isinstance(blending_radius_cm, (int, float)) and 0.0 <= blending_radius_cm <= MAX_BLENDING_RADIUS_CM):
            raise ArmCommandError(f"blending_radius_cm {blending_radius_cm!r} must be a length in [0, "
                                  f"{MAX_BLENDING_RADIUS_CM:g}] cm", sub_code="INVALID_PARAM")
        self._check_speed(speed_cm_s)
        for i, (x, y) in enumerate(points_cm):
            self._check_target(x, y, what=f"path point {i}")
        action = Base_pb2.Action(name="neucf follow_path")
        action.handle.CopyFrom(self._new_handle(Base_pb2.EXECUTE_WAYPOINT_LIST))
        wl = action.execute_waypoint_list
        n = len(points_cm)
        for i, (x, y) in enumerate(points_cm):
            w = wl.waypoints.add(name=f"p{i}")
            cw = w.cartesian_waypoint
            p = cw.pose
            p.x, p.y, p.z, p.theta_x, p.theta_y, p.theta_z = self.table.pose(x, y)
            cw.reference_frame = Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE
            cw.maximum_linear_velocity = speed_cm_s / 100.0
            cw.blending_radius = 0.0 if i in (0, n - 1) else blending_radius_cm / 100.0
        return self._execute(action, wait, timeout_s)

    def set_velocity(self, vx_cm_s: float, vy_cm_s: float) -> tuple[float, float]:
        if not (finite(vx_cm_s) and finite(vy_cm_s)):
            raise ArmCommandError(f"velocity ({vx_cm_s}, {vy_cm_s}) is not finite", sub_code="INVALID_PARAM")
        speed = math.hypot(vx_cm_s, vy_cm_s)
        if speed > self.max_speed_cm_s:
            scale = self.max_speed_cm_s / speed
            vx_cm_s, vy_cm_s = vx_cm_s * scale, vy_cm_s * scale
        asked = self.monitor.apply((vx_cm_s, vy_cm_s))
        vx_cm_s, vy_cm_s = self._keep_on_table(*asked)
        if (vx_cm_s, vy_cm_s) != asked:
            self.monitor.reset((vx_cm_s, vy_cm_s))
        self._raise_if_stream_lost()
        cmd = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
        cmd.twist.linear_x, cmd.twist.linear_y = self._base_velocity(vx_cm_s, vy_cm_s)
        # live before it is sent: an answer that comes late (or a Ctrl-C meanwhile) leaves the
        # watchdog and close() to stop an arm that took the command
        self._last_velocity_t = time.monotonic()
        self._streaming = self._streaming or vx_cm_s != 0.0 or vy_cm_s != 0.0
        self._call("Base.SendTwistCommand", cmd, motion=True)
        self._last_velocity_t = time.monotonic()
        self._streaming = vx_cm_s != 0.0 or vy_cm_s != 0.0
        return vx_cm_s, vy_cm_s

    def _base_velocity(self, vx_cm_s: float, vy_cm_s: float) -> tuple[float, float]:
        """A table-frame velocity in the base frame (m/s), within the speed cap there too (a table
        frame may stretch by a few per cent)."""
        vx, vy = self.table.velocity_to_base(vx_cm_s, vy_cm_s)
        speed, cap = math.hypot(vx, vy), self.max_speed_cm_s / 100.0
        return (vx * cap / speed, vy * cap / speed) if speed > cap else (vx, vy)

    def _raise_if_stream_lost(self) -> None:
        """A velocity stream the connection was lost under is not picked up again in silence."""
        if self._stream_lost:
            self._stream_lost = False
            raise ArmConnectionError("the connection was lost while velocities streamed; it is restored and the "
                                     "arm was stopped", sub_code="DEVICE_DISCONNECTED",
                                     hint="Re-issue the stream: it starts again from rest")

    @property
    def track_gain_per_s(self) -> float:
        return self.options.track_gain_per_s

    def tracked_position_cm(self) -> tuple[float, float]:
        """The latest feedback sample's position when it is fresh (the caller's own, typically)."""
        t, (x, y) = self._position_cache
        if time.monotonic() - t > 0.1 or not math.isfinite(x):
            return self.position_cm()
        return x, y

    def _keep_on_table(self, vx: float, vy: float, horizon_s: float = 0.25) -> tuple[float, float]:
        """Zero the velocity components that would carry the tool past the table edge (with margin):
        where it would be after ``horizon_s`` (the feedback's age, the command's way to the arm)
        and the braking distance at the arm's deceleration."""
        x, y = self.tracked_position_cm()
        w, h = self.table.table_size_cm
        m = self.margin_cm
        ex, ey = x + self._stopping_cm(vx, horizon_s), y + self._stopping_cm(vy, horizon_s)
        if (ex < m and vx < 0) or (ex > w - m and vx > 0):
            vx = 0.0
        if (ey < m and vy < 0) or (ey > h - m and vy > 0):
            vy = 0.0
        return vx, vy

    def _stopping_cm(self, v: float, horizon_s: float) -> float:
        """How far (signed) the tool goes along one axis at ``v`` before it can be at rest."""
        accel = self.options.accel_limit_cm_s2 or CARTESIAN_ACCEL_CM_S2
        return v * horizon_s + v * abs(v) / (2.0 * accel)

    def _watch(self) -> None:
        """Stop the arm once a velocity stream has had no command for ``watchdog_ms``. It sleeps
        until the latest command's deadline (a stream that starts meanwhile has a later one), not
        polling: a busy control loop would otherwise wake it fifty times a second for nothing."""
        period = self.options.watchdog_ms / 1000.0
        while not self._watchdog_stop.wait(self._watch_delay(period)):
            if self._streaming and time.monotonic() - self._last_velocity_t > period:
                self._end_stream()
                self._held_feedback = None
                log.warning("no velocity command for %.0f ms: stopping the arm", self.options.watchdog_ms)
                try:
                    if self._router is not None and self._router.connected:
                        self._router.call(uid("Base.Stop"), timeout=1.0)
                except KortexError as exc:
                    log.error("watchdog could not stop the arm: %s", exc)

    def _watch_delay(self, period: float) -> float:
        """Until just past the stream's deadline while it streams (at least 1 ms), else ``period``."""
        if not self._streaming:
            return period
        return min(max(self._last_velocity_t + period - time.monotonic() + 1e-3, 1e-3), period)

    def _end_stream(self) -> None:
        """No velocity stream any more: the arm is brought to rest by what follows (Stop, an action)."""
        self._streaming = False
        self.monitor.reset()

    def stop(self) -> None:
        self._end_stream()
        self._call("Base.Stop")
        self._stream_lost = False  # the caller has dealt with the arm: nothing left to say

    def estop(self) -> None:
        self._end_stream()
        self._call("Base.ApplyEmergencyStop")
        self._stream_lost = False

    def clear_faults(self) -> None:
        self._call("Base.ClearFaults")

    def catch_up(self, timeout_s: float = 5.0) -> None:
        """Return once every notification the arm sent before this call has been handled: one round
        trip on the notifications' connection (they arrive before its answer), then their callbacks.
        A lockstep world calls it after an advance that produced notifications, so what the arm
        reported during the advance is known without a wall-clock wait."""
        self.arm_state()
        with self._lock:
            router = self._router
        if router is not None and not router.notifications_handled(timeout_s):
            raise ArmTimeoutError(f"notifications not handled within {timeout_s:g} s", sub_code="METHOD_TIMEOUT")

    def wait_motion(self, timeout_s: float = 60.0) -> MotionResult:
        check_timeout(timeout_s)
        handle = self._motion_handle
        if handle is None:
            raise ArmCommandError("no motion has been started", sub_code="CONTROL_NO_ACTION")
        deadline = time.monotonic() + timeout_s
        router = self._router
        if router is not None and router.connected:
            router.pump()  # a notification that came in since the last call is dispatched now
        held = interrupts.hold()  # a Ctrl-C comes between waits, never inside Condition.wait
        try:
            with self._events:
                while True:
                    note = self._last_event.get(handle)
                    if note is not None and note.action_event in (Base_pb2.ACTION_END, Base_pb2.ACTION_ABORT):
                        break
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        raise ArmTimeoutError(f"motion did not finish within {timeout_s:g} s",
                                              sub_code="METHOD_TIMEOUT", hint="Stop the arm and check what blocks it")
                    self._events.wait(min(remaining, interrupts.SLICE_S))
                    interrupts.check()
        finally:
            interrupts.release(held)
        if note.action_event == Base_pb2.ACTION_END:
            return MotionResult(True, "end")
        sub = note.abort_details
        name = Errors_pb2.SubErrorCodes.Name(sub) if sub in Errors_pb2.SubErrorCodes.values() else str(sub)
        return MotionResult(False, "abort", sub, name)

    def wait_motion_ok(self, timeout_s: float = 60.0) -> None:
        """wait_motion, raising ArmMotionAborted on ACTION_ABORT."""
        result = self.wait_motion(timeout_s)
        if not result.ok:
            raise ArmMotionAborted(f"motion aborted: {result.abort_reason}", sub_code=result.abort_sub_code)
