"""The Gen3-lite gripper: Base.SendGripperCommand, Base.GetMeasuredGripperMovement, gripper actions,
and the gripper's part of BaseCyclic (interconnect feedback, low-level commands).

Units as on the arm: SendGripperCommand positions are relative (0 = open, 1 = closed); speeds are
signed fractions of the rated speed, positive opening (Kinova's example 106 opens with +0.1 and
closes with -0.1); BaseCyclic uses percent (position 0-100, velocity 0-100 % of the rated speed,
force 0-100 %). What the emulator answers:
- GRIPPER_POSITION, GRIPPER_SPEED: served. GRIPPER_FORCE: the API documents it as "not
  implemented yet", so it answers UNSUPPORTED_OPTION, for commands and for measurements.
- a position outside [0, 1] or a speed outside [-1, 1] answers VALUE_IS_ABOVE_MAXIMUM /
  VALUE_IS_BELOW_MINIMUM and leaves the gripper as it was; so does a low-level command outside
  0-100 %. The Gen3-lite gripper has one actuated finger: more than one finger is INVALID_PARAM.
- high-level gripper commands in low-level servoing answer WRONG_SERVOING_MODE; after an e-stop,
  ROBOT_IN_FAULT. Stop and ApplyEmergencyStop also stop the gripper.
- a gripper command started by ExecuteAction (or a sequence task) ends (ACTION_END) when the
  finger is at rest: on the target, at an end of the stroke, or when its duration is over.
- low-level force is accepted as the grip-force limit; with nothing between the fingers it has no
  effect (the emulator has no contact model).
"""
from __future__ import annotations

import math
from typing import Optional

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import ServiceTable
from neucf_hw.pb import Base_pb2, Errors_pb2, InterconnectCyclicMessage_pb2

from ..core import EmulatorCore
from ..robot.gripper import RATED_SPEED, GripperState

FINGER_ID = 1  # the finger identifier Kinova's examples use
MOTOR_ID = 1


def _device_error(message: str, sub: int) -> KortexError:
    return KortexError(message, Errors_pb2.ERROR_DEVICE, sub)


def check_range(value: float, low: float, high: float, what: str) -> float:
    """``value`` if finite and in [low, high], else the arm's VALUE_IS_ABOVE/BELOW error."""
    if not math.isfinite(value):
        raise _device_error(f"{what} {value} is not a finite number", Errors_pb2.INVALID_PARAM)
    if value > high:
        raise _device_error(f"{what} {value:g} is above the maximum {high:g}", Errors_pb2.VALUE_IS_ABOVE_MAXIMUM)
    if value < low:
        raise _device_error(f"{what} {value:g} is below the minimum {low:g}", Errors_pb2.VALUE_IS_BELOW_MINIMUM)
    return float(value)


def _single_finger(gripper: Base_pb2.Gripper) -> float:
    if len(gripper.finger) != 1:
        raise _device_error(f"the Gen3-lite gripper has one finger to command, got {len(gripper.finger)}",
                            Errors_pb2.INVALID_PARAM)
    return gripper.finger[0].value


class GripperService:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.gripper = core.gripper

    def _check_ready(self) -> None:
        if self.core.servoing_mode == Base_pb2.LOW_LEVEL_SERVOING:
            raise _device_error("the arm is in low-level servoing: command the gripper through BaseCyclic "
                                "(interconnect.gripper_command) or set SINGLE_LEVEL_SERVOING",
                                Errors_pb2.WRONG_SERVOING_MODE)
        if self.core.arm.in_fault:
            raise _device_error("the arm is in fault (emergency stop): call ClearFaults first", Errors_pb2.ROBOT_IN_FAULT)

    def start(self, session, cmd: Base_pb2.GripperCommand, handle: Optional[Base_pb2.ActionHandle]) -> int:
        """Validate and start a gripper command; returns its run id."""
        self._check_ready()
        value = _single_finger(cmd.gripper)
        now = self.core.arm.time
        if cmd.mode == Base_pb2.GRIPPER_POSITION:
            self.gripper.move_to(check_range(value, 0.0, 1.0, "gripper position"), now=now)
        elif cmd.mode == Base_pb2.GRIPPER_SPEED:
            self.gripper.run(check_range(value, -1.0, 1.0, "gripper speed"), float(cmd.duration), now=now)
        elif cmd.mode == Base_pb2.GRIPPER_FORCE:
            raise _device_error("GRIPPER_FORCE is not implemented (Kortex documents it as a future mode)",
                                Errors_pb2.UNSUPPORTED_OPTION)
        else:
            raise _device_error(f"gripper mode {cmd.mode} is not GRIPPER_POSITION or GRIPPER_SPEED",
                                Errors_pb2.INVALID_PARAM)

        def poll() -> Optional[str]:
            return None if self.gripper.state().moving else "end"

        return self.core.start_run(session, "gripper", poll, handle,
                                   on_abort=lambda: self.gripper.stop(now=self.core.arm.time))

    def send(self, conn, msg):
        self.start(self.core.sessions.require(conn), msg.parse(Base_pb2.GripperCommand), None)

    def execute(self, session, action: Base_pb2.Action, handle: Base_pb2.ActionHandle) -> int:
        return self.start(session, action.send_gripper_command, handle)

    def measured(self, conn, msg):
        mode = msg.parse(Base_pb2.GripperRequest).mode
        state = self.gripper.state(self.core.arm.time)
        out = Base_pb2.Gripper()
        if mode == Base_pb2.GRIPPER_POSITION:
            out.finger.add(finger_identifier=FINGER_ID, value=float(state.position))
        elif mode == Base_pb2.GRIPPER_SPEED:
            out.finger.add(finger_identifier=FINGER_ID, value=float(state.speed_fraction))
        elif mode == Base_pb2.GRIPPER_FORCE:
            raise _device_error("the Gen3-lite gripper measures no force", Errors_pb2.UNSUPPORTED_OPTION)
        else:
            raise _device_error(f"gripper mode {mode} is not GRIPPER_POSITION or GRIPPER_SPEED",
                                Errors_pb2.INVALID_PARAM)
        return out


# ------------------------------------------------------------------ BaseCyclic (interconnect)
def fill_interconnect(fb: InterconnectCyclicMessage_pb2.Feedback, state: GripperState, frame_id: int) -> None:
    """The interconnect part of BaseCyclic.Feedback: the gripper in percent."""
    fb.feedback_id.identifier = frame_id
    fb.voltage, fb.temperature_core, fb.imu_acceleration_z = 24.0, 38.0, 9.81
    g = fb.gripper_feedback
    g.feedback_id.identifier = frame_id
    m = g.motor.add(motor_id=MOTOR_ID)
    m.position = float(100.0 * state.position)
    m.velocity = float(100.0 * abs(state.velocity) / RATED_SPEED)
    m.current_motor = 0.35 if state.moving else 0.05
    m.voltage, m.temperature_motor = 24.0, 32.0


def low_level_command(cmd: InterconnectCyclicMessage_pb2.Command) -> Optional[tuple[float, float]]:
    """(position 0-1, speed 0-1) of a low-level gripper command, validated; None when there is none."""
    if cmd.WhichOneof("tool_command") != "gripper_command" or not cmd.gripper_command.motor_cmd:
        return None
    motor = cmd.gripper_command.motor_cmd[0]
    position = check_range(motor.position, 0.0, 100.0, "gripper position (%)")
    velocity = check_range(motor.velocity, 0.0, 100.0, "gripper velocity (%)")
    check_range(motor.force, 0.0, 100.0, "gripper force (%)")
    return position / 100.0, velocity / 100.0


def apply_low_level(core: EmulatorCore, command: tuple[float, float]) -> None:
    position, speed = command
    now = core.arm.time
    core.device_runs.abort("gripper", "LOW_LEVEL_SERVOING")
    if speed > 0.0:
        core.gripper.move_to(position, speed, now=now)
    else:
        core.gripper.stop(now=now)


def register(table: ServiceTable, core: EmulatorCore) -> None:
    s = GripperService(core)
    core.action_executors["send_gripper_command"] = s.execute
    table.register(uid("Base.SendGripperCommand"), s.send)
    table.register(uid("Base.GetMeasuredGripperMovement"), s.measured)
