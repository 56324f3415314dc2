"""The Gen3-lite's two-finger gripper, from the driver: ``arm.gripper``.

    arm.gripper(0.4)              # relative position: 0 = open, 1 = closed; waits until the fingers stop
    arm.gripper.open()            # fully open
    arm.gripper.close()           # fully closed (or stopped on an object)
    arm.gripper.state()           # GripperReading(position, speed)
    arm.feedback().gripper_position

``arm.gripper`` is a helper object (callable) rather than methods on the driver, because
``arm.close()`` already closes the connection.

Commands go through ``Base.SendGripperCommand`` (GRIPPER_POSITION). Waiting polls
``Base.GetMeasuredGripperMovement``: a command is done when the finger is at rest within
``tolerance`` of the target, or when it has not moved for ``STALL_S`` (it closed on an object:
``reached`` False).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional

from ..pb import Base_pb2, BaseCyclic_pb2
from .errors import ArmCommandError, ArmTimeoutError, check_timeout, finite

GRIPPER_OPEN = 0.0
GRIPPER_CLOSED = 1.0
POSITION_TOLERANCE = 0.01  # 1 % of the stroke
STALL_S = 0.3  # no motion for this long: the fingers are blocked (an object) or done
POLL_S = 0.02
FINGER_ID = 1


@dataclass(frozen=True)
class GripperReading:
    position: float  # 0 open .. 1 closed
    speed: float  # fraction of the rated speed, positive opening (Kortex's sign)


@dataclass(frozen=True)
class GripperResult:
    reached: bool  # within the tolerance of the target
    position: float
    seconds: float


def gripper_position_from_feedback(fb: BaseCyclic_pb2.Feedback) -> Optional[float]:
    """The relative gripper position in a BaseCyclic feedback (percent there), None without a gripper."""
    if fb.interconnect.WhichOneof("tool_feedback") != "gripper_feedback" or not fb.interconnect.gripper_feedback.motor:
        return None
    return fb.interconnect.gripper_feedback.motor[0].position / 100.0


def _position_error(position) -> ArmCommandError:
    number = isinstance(position, (int, float)) and not isinstance(position, bool)
    sub = "INVALID_PARAM"
    if number and position > 1.0:
        sub = "VALUE_IS_ABOVE_MAXIMUM"
    elif number and position < 0.0:
        sub = "VALUE_IS_BELOW_MINIMUM"
    return ArmCommandError(f"gripper position {position!r} must be a number in [0, 1] (0 open, 1 closed)",
                           sub_code=sub)


class Gripper:
    """Gripper commands through a driver's ``call(name, request=None, response_type=None)``."""

    def __init__(self, call: Callable) -> None:
        self._call = call

    def __call__(self, position: float, wait: bool = True, timeout_s: float = 10.0,
                 tolerance: float = POSITION_TOLERANCE) -> Optional[GripperResult]:
        """Move the fingers to ``position`` (0 open .. 1 closed) at the gripper's rated speed."""
        if not (finite(position)
                and 0.0 <= position <= 1.0):
            raise _position_error(position)
        if wait:
            check_timeout(timeout_s)  # before the fingers move
        cmd = Base_pb2.GripperCommand(mode=Base_pb2.GRIPPER_POSITION)
        cmd.gripper.finger.add(finger_identifier=FINGER_ID, value=float(position))
        t0 = time.monotonic()
        self._call("Base.SendGripperCommand", cmd)
        return self._wait_gripper(float(position), t0, timeout_s, tolerance) if wait else None

    def open(self, wait: bool = True, timeout_s: float = 10.0) -> Optional[GripperResult]:
        return self(GRIPPER_OPEN, wait, timeout_s)

    def close(self, wait: bool = True, timeout_s: float = 10.0) -> Optional[GripperResult]:
        return self(GRIPPER_CLOSED, wait, timeout_s)

    def state(self) -> GripperReading:
        pos = self._call("Base.GetMeasuredGripperMovement", Base_pb2.GripperRequest(mode=Base_pb2.GRIPPER_POSITION),
                         Base_pb2.Gripper)
        speed = self._call("Base.GetMeasuredGripperMovement", Base_pb2.GripperRequest(mode=Base_pb2.GRIPPER_SPEED),
                           Base_pb2.Gripper)
        if not pos.finger:
            raise ArmCommandError("the arm reports no gripper finger", sub_code="DEVICE_DISCONNECTED",
                                  hint="Check that the gripper is installed (product configuration end_effector_type)")
        return GripperReading(pos.finger[0].value, speed.finger[0].value if speed.finger else 0.0)

    def _wait_gripper(self, target: float, t0: float, timeout_s: float, tolerance: float) -> GripperResult:
        last, still_since = None, time.monotonic()
        while True:
            reading = self.state()
            position, now = reading.position, time.monotonic()
            on_target = abs(position - target) <= tolerance
            if on_target and abs(reading.speed) < 1e-3:
                return GripperResult(True, position, now - t0)
            if last is None or abs(position - last) > 1e-3:
                last, still_since = position, now
            elif now - still_since >= STALL_S:
                return GripperResult(on_target, position, now - t0)
            if now - t0 > timeout_s:
                raise ArmTimeoutError(f"the gripper did not reach {target:.2f} within {timeout_s:g} s "
                                      f"(at {position:.3f})", sub_code="METHOD_TIMEOUT")
            time.sleep(POLL_S)
