"""The emulated arm's shared state: robot, clock, sessions, notifications, servoing, control.

One ``EmulatorCore`` per emulator. Service modules (``kortex_emulator/services``) are thin
translations between Kortex messages and the calls here. All robot access happens under
``core.lock``; motion events from the robot are queued and published after each command and
each physics batch, so notification frames never go out while the lock is held.

Control rule with several sessions (documented in the README): any session may read; in
single-level servoing the last motion command wins, whichever session sends it, and the motion
it replaces ends with ACTION_ABORT; Stop and ApplyEmergencyStop are honoured from any session;
in low-level servoing only the session that switched to it, or a UDP session of the same user
from the same host (the 1 kHz channel Kinova's examples pair with their TCP session), may send
BaseCyclic commands (others get SESSION_NOT_IN_CONTROL) and high-level motion commands answer
WRONG_SERVOING_MODE.
"""
from __future__ import annotations

from dataclasses import replace

import contextlib
import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

from .clock import PhysicsClock
from .config import EmulatorConfig
from .device_runs import DeviceRuns
from .notifications import Notifier
from .sessions import Session, SessionRegistry
from neucf_hw.geometry import TABLE_SIZE_CM

log = logging.getLogger(__name__)

ACTION_TOPIC = uid("Base.OnNotificationActionTopic")
ARM_STATE_TOPIC = uid("Base.OnNotificationArmStateTopic")
SERVOING_TOPIC = uid("Base.OnNotificationServoingModeTopic")


@dataclass
class _ActiveAction:
    handle: Base_pb2.ActionHandle
    session_id: int


def motion_error(exc: Exception) -> KortexError:
    """Map the robot's MotionError / IKError to a Kortex error with its sub-code."""
    sub = getattr(exc, "sub_code", None) or "METHOD_FAILED"
    message = getattr(exc, "message", None) or str(exc)
    try:
        return KortexError(message, Errors_pb2.ERROR_DEVICE, sub)
    except ValueError:
        return KortexError(f"{sub}: {message}", Errors_pb2.ERROR_DEVICE, Errors_pb2.METHOD_FAILED)


class EmulatorCore:
    def __init__(self, config: EmulatorConfig) -> None:
        from .robot.arm import ArmSim, RobotConfig

        self.config = config
        robot_kwargs = dict(speed_limit=config.speed_limit, physics_dt=config.physics_dt)
        robot_config = RobotConfig(**robot_kwargs)
        if config.table_to_base is not None or config.plane_z_m is not None:
            robot_config = replace(robot_config, table_to_base=config.table_frame())
        #: The one robot lock: the arm's own (ArmSim holds it in every public method), the
        #: physics clock's and the services'. One lock, so no lock order can be inverted.
        self.lock = threading.RLock()
        self.arm = ArmSim(robot_config, lock=self.lock)
        self.clock = PhysicsClock(self.arm, self.lock, config.lockstep, config.physics_dt)
        self.notifier = Notifier()
        from .users import UserStore

        self.users = UserStore(config.credentials)
        #: Called with ("login" | "logout", session) when a session opens or closes (services.users).
        self.session_hooks: list[Callable] = []
        self.sessions = SessionRegistry(self.users, on_connection_timeout=self._connection_timeout,
                                        on_session_closed=self._session_closed, rng_seed=config.seed or None)
        self.servoing_mode = Base_pb2.SINGLE_LEVEL_SERVOING
        self.low_level_owner: Optional[int] = None
        self.motion_owner: Optional[int] = None  # session id that started the running motion
        self.soft_twist_linear = config.speed_limit
        self._actions: dict[int, _ActiveAction] = {}  # motion id -> action handle
        self._events: list = []
        self._events_lock = threading.Lock()
        self._last_arm_state: Optional[int] = None
        self.started_wall = time.monotonic()
        self.arm.add_listener(self._on_motion_event)
        from .robot.gripper import GripperSim

        self.gripper = GripperSim(config.gripper_position)
        self.device_runs = DeviceRuns(self._on_motion_event)
        #: Base action kinds served outside base_service (gripper, delay, sequence): kind ->
        #: fn(session, action, handle) returning the run or motion id.
        self.action_executors: dict[str, Callable] = {}
        #: Called with every motion / run event after it is published (e.g. a playing sequence).
        self.motion_watchers: list[Callable] = []
        #: Called with "stop" or "estop" when the arm is stopped by Stop / ApplyEmergencyStop.
        self.stop_hooks: list[Callable[[str], None]] = [self._stop_devices]
        #: ExecuteAction's own path (set by base_service): fn(session, action) -> motion/run id or None,
        #: and its parameter check without running: fn(action).
        self.execute_action: Optional[Callable] = None
        self.check_action: Optional[Callable] = None
        self.sequence_playing = False  # arm state SERVOING_PLAYING_SEQUENCE (services.sequences)
        self.protection_zones = None  # services.protection_zones.ProtectionZones (its event history)
        self.clock.on_advance(self._tick_devices)
        self.clock.on_advance(self.publish_pending)

    # ------------------------------------------------------------------ life
    def start(self) -> None:
        self.sessions.start_watchdog()
        self.clock.start()

    def stop(self) -> None:
        self.clock.stop()
        self.sessions.stop()
        with self.lock:
            if self.arm.busy:
                self.arm.stop()
        self.notifier.close()

    # --------------------------------------------------------------- control
    def check_can_move(self, session: Session) -> None:
        """Gate for every high-level motion command."""
        if self.servoing_mode == Base_pb2.LOW_LEVEL_SERVOING:
            raise KortexError("the arm is in low-level servoing: set SINGLE_LEVEL_SERVOING for high-level commands",
                              Errors_pb2.ERROR_DEVICE, Errors_pb2.WRONG_SERVOING_MODE)
        if self.arm.in_fault:
            raise KortexError("the arm is in fault (emergency stop): call ClearFaults first",
                              Errors_pb2.ERROR_DEVICE, Errors_pb2.ROBOT_IN_FAULT)

    def in_low_level_control(self, session: Session) -> bool:
        """May ``session`` send BaseCyclic commands (see the module docstring)?"""
        if self.low_level_owner == session.id:
            return True
        owner = self.sessions.get(self.low_level_owner) if self.low_level_owner is not None else None
        return (owner is not None and session.conn.kind == "udp" and session.username == owner.username
                and session.conn.peer[0] == owner.conn.peer[0])

    def start_motion(self, session: Session, start, handle: Optional[Base_pb2.ActionHandle] = None) -> int:
        """Run ``start()`` (an ArmSim call returning a motion id) under the lock, record its owner."""
        self.check_can_move(session)
        with self.robot():
            motion_id = start()
            self.motion_owner = session.id
            if handle is not None:
                self._actions[motion_id] = _ActiveAction(handle, session.id)
        self.publish_pending()
        return motion_id

    def start_run(self, session: Session, device: str, poll, handle: Optional[Base_pb2.ActionHandle] = None,
                  on_abort=lambda: None) -> int:
        """Start a device run (gripper, delay) that reports like a motion; see device_runs."""
        run_id = self.device_runs.start(device, poll, on_abort)
        if handle is not None:
            self._actions[run_id] = _ActiveAction(handle, session.id)
        self.publish_pending()
        return run_id

    def _tick_devices(self) -> None:
        self.gripper.advance_to(self.arm.time)
        self.device_runs.poll()

    def _stop_devices(self, why: str) -> None:
        self.gripper.stop(now=self.arm.time)
        sub = "ROBOT_IN_EMERGENCY_STOP" if why == "estop" else "CONTROL_MANUAL_STOP"
        self.device_runs.abort(sub_code=sub)

    def run_stop_hooks(self, why: str) -> None:
        for hook in list(self.stop_hooks):
            hook(why)
        self.publish_pending()

    def _connection_timeout(self, session: Session) -> None:
        """The robot stops any movement the silent session started: its motion, and what services
        run for it (a playing sequence, through the session hooks' "silent" event)."""
        self._release(session, "went silent")
        self.run_session_hooks("silent", session)

    def _release(self, session: Session, why: str) -> None:
        """Stop the motion ``session`` started and give back low-level control it held."""
        with self.lock:
            if self.motion_owner == session.id and self.arm.busy:
                log.warning("%s %s: stopping the motion it started", session.label, why)
                self.arm.stop()
                self.motion_owner = None
            if self.low_level_owner == session.id:
                self.arm.set_low_level(False)
                self.low_level_owner = None
                self.servoing_mode = Base_pb2.SINGLE_LEVEL_SERVOING
        self.publish_pending()

    def _session_closed(self, session: Session, reason: str) -> None:
        self.notifier.drop_connection(session.conn)
        self._release(session, f"closed ({reason})")
        self.run_session_hooks("logout", session)

    def run_session_hooks(self, event: str, session: Session) -> None:
        for hook in list(self.session_hooks):
            try:
                hook(event, session)
            except Exception:
                log.exception("session hook failed on %s of %s", event, session.label)

    # ----------------------------------------------------------- notifications
    def _on_motion_event(self, event) -> None:
        with self._events_lock:
            self._events.append(event)

    def publish_pending(self) -> None:
        with self._events_lock:
            events, self._events = self._events, []
        for event in events:
            action = self._actions.get(event.motion_id)
            if action is not None:
                self._publish_action(action, event)
            for watcher in list(self.motion_watchers):
                try:
                    watcher(event)
                except Exception:
                    log.exception("motion watcher failed on %s", event)
        self._publish_arm_state()

    def _publish_action(self, action: _ActiveAction, event) -> None:
        note = Base_pb2.ActionNotification()
        note.handle.CopyFrom(action.handle)
        note.timestamp.sec, note.timestamp.usec = self.timestamp()
        if event.kind == "start":
            note.action_event = Base_pb2.ACTION_START
        elif event.kind == "end":
            note.action_event = Base_pb2.ACTION_END
            self._actions.pop(event.motion_id, None)
        elif event.kind == "abort":
            note.action_event = Base_pb2.ACTION_ABORT
            sub = event.abort_sub_code or "CONTROL_MANUAL_STOP"
            try:
                note.abort_details = Errors_pb2.SubErrorCodes.Value(sub)
            except ValueError:
                note.abort_details = Errors_pb2.METHOD_FAILED
            info = getattr(event, "info", None)
            if info:
                note.trajectory_info.add(trajectory_info_type=Base_pb2.TrajectoryInfoType.Value(info))
            self._actions.pop(event.motion_id, None)
        else:
            return
        self.notifier.publish(ACTION_TOPIC, note)

    def arm_state(self) -> int:
        if self.arm.in_fault:
            return Common_pb2.ARMSTATE_IN_FAULT
        if self.servoing_mode == Base_pb2.LOW_LEVEL_SERVOING:
            return Common_pb2.ARMSTATE_SERVOING_LOW_LEVEL
        if self.sequence_playing:
            return Common_pb2.ARMSTATE_SERVOING_PLAYING_SEQUENCE
        return Common_pb2.ARMSTATE_SERVOING_READY

    def _publish_arm_state(self) -> None:
        state = self.arm_state()
        if state == self._last_arm_state:
            return
        self._last_arm_state = state
        note = Base_pb2.ArmStateNotification(active_state=state)
        note.timestamp.sec, note.timestamp.usec = self.timestamp()
        self.notifier.publish(ARM_STATE_TOPIC, note)

    def publish_servoing_mode(self) -> None:
        note = Base_pb2.ServoingModeNotification(servoing_mode=self.servoing_mode)
        note.timestamp.sec, note.timestamp.usec = self.timestamp()
        self.notifier.publish(SERVOING_TOPIC, note)
        self._publish_arm_state()

    def robot_snapshot(self):
        """The arm's state (``ArmSnapshot``) without waiting for the robot lock: in real time the
        physics is first caught up to now; read now when the lock is free, else the state the
        physics clock published after its last batch of steps (in real time at most a few
        milliseconds old). Cyclic feedback reads this, so a physics batch, a command or a stalled
        thread holding the lock never holds up a UDP reply."""
        if self.clock.catch_up(reader=True) and self.lock.acquire(blocking=False):
            try:
                return self.arm.snapshot()
            finally:
                self.lock.release()
        return self.clock.latest

    @contextlib.contextmanager
    def robot(self):
        """Hold the robot lock; the robot's MotionError / IKError leave as Kortex errors with their sub-code."""
        from .robot.arm import IKError, MotionError

        with self.lock:
            try:
                yield self.arm
            except (MotionError, IKError) as exc:
                raise motion_error(exc) from None

    # ---------------------------------------------------------------- scene
    @property
    def table(self):
        from .robot.planar import DEFAULT_TABLE

        return getattr(self.arm.config, "table_to_base", None) or DEFAULT_TABLE

    def end_effector_cm(self) -> tuple[float, float]:
        """The tool position projected into the table frame W (cm)."""
        pose = self.arm.tool_pose()
        return self.table.to_table(float(pose[0]), float(pose[1]))

    def marker_cm(self) -> Optional[tuple[float, float, float]]:
        """The calibration marker (config.marker) in W: x, y (cm) and its height above the table
        plane (cm); None when the marker is off. It sits on the tool axis, offset_m behind the tool
        point, so with the tool pointing down it is straight above the tool point."""
        marker = self.config.marker
        if not marker.enabled:
            return None
        from .robot.kinematics import rotation_from_euler_deg

        pose = self.arm.tool_pose()
        point = np.asarray(pose[:3]) - rotation_from_euler_deg(pose[3:]) @ np.array([0.0, 0.0, marker.offset_m])
        x_cm, y_cm = self.table.to_table(float(point[0]), float(point[1]))
        return x_cm, y_cm, (float(point[2]) - self.table.plane_z_m) * 100.0

    def make_scene(self):
        from .scene.render import CameraModel, Marker, RenderOptions
        from .scene.scene import SceneModel

        cam = self.config.camera
        camera = CameraModel(width=cam.width, height=cam.height, fx=1400.0 * cam.width / 1920.0,
                             fy=1400.0 * cam.width / 1920.0, height_cm=cam.height_above_table_m * 100.0,
                             yaw_deg=cam.yaw_deg, tilt_deg=cam.tilt_deg)
        options = RenderOptions(noise_sigma=cam.noise_sigma, shadows=True, seed=self.config.seed)
        table = self.table

        def ee():
            with self.lock:
                return self.end_effector_cm()

        marker = self.config.marker

        def cap() -> Optional[Marker]:
            with self.lock:
                where = self.marker_cm()
            return None if where is None else Marker(*where, diameter_cm=marker.diameter_cm, bgr=tuple(marker.bgr))

        def gripper():
            with self.lock:
                return self.gripper_in_table()

        return SceneModel(TABLE_SIZE_CM, camera, options, ee, table.to_table(0.0, 0.0), fps=cam.fps, marker=cap,
                          gripper=gripper)

    def gripper_in_table(self) -> tuple[float, float]:
        """(finger pad gap cm, direction in W of the tool y axis, along which the fingers open, deg)."""
        import math

        from .robot.gripper import finger_gap_cm

        pose = self.arm.tool_pose()
        q = np.radians(self.arm.joint_positions_deg())
        y_axis = self.arm.kin.tool_se3(q).rotation[:, 1]
        x0, y0 = self.table.to_table(float(pose[0]), float(pose[1]))
        x1, y1 = self.table.to_table(float(pose[0] + 0.01 * y_axis[0]), float(pose[1] + 0.01 * y_axis[1]))
        axis_deg = math.degrees(math.atan2(y1 - y0, x1 - x0))
        return finger_gap_cm(self.gripper.state(self.arm.time).position), axis_deg

    def timestamp(self) -> tuple[int, int]:
        t = self.arm.time
        return int(t), int((t - int(t)) * 1e6)
