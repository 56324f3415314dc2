"""``ArmDriver``: the one interface controllers and tools use to move the arm.

Backends are chosen by URL scheme (see ``neucf_hw.arm.open_arm``); today there is one, ``kortex``,
which reaches a real Gen3-lite or ``kortex_emulator`` through the same wire code. Positions in
the table frame W are centimetres, velocities cm/s; base-frame readings are Kortex units (m, deg).

Safety on the client side, whatever the caller asks:
- no target or path point outside the table with ``margin_cm`` (CONTROL_OUTSIDE_WORKSPACE);
- no speed above ``max_speed_cm_s`` (25 cm/s): reach speeds above it are refused
  (CONTROL_LARGE_SPEED), velocity commands are scaled down to it (direction kept);
- velocity commands that would carry the tool out of the table are cut to zero in that direction;
- a watchdog stops the arm when velocity commands stop coming for ``watchdog_ms``.
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Callable, Iterator, Optional, Sequence

from .table import TableFrame
from ..geometry import SPEED_LIMIT_CM_S

MAX_SPEED_CM_S = SPEED_LIMIT_CM_S


@dataclass(frozen=True)
class FeedbackSample:
    t: float  # time.monotonic() when received
    frame_id: int
    tool_pose: tuple[float, ...]  # base frame: x, y, z (m), theta_x, theta_y, theta_z (deg)
    tool_twist: tuple[float, ...]  # linear m/s, angular deg/s
    joints_deg: tuple[float, ...]  # [0, 360)
    joint_speeds_deg_s: tuple[float, ...]
    position_cm: tuple[float, float]  # tool in W
    velocity_cm_s: tuple[float, float]  # tool velocity in W
    arm_state: int
    gripper_position: Optional[float] = None  # 0 open .. 1 closed; None: no gripper reported

    @property
    def speed_cm_s(self) -> float:
        return math.hypot(*self.velocity_cm_s)


@dataclass(frozen=True)
class MotionResult:
    ok: bool  # ACTION_END
    event: str  # "end" | "abort"
    abort_sub_code: int = 0
    abort_reason: str = ""


@dataclass(frozen=True)
class ArmLimits:
    twist_linear_m_s: float
    twist_angular_deg_s: float
    joint_speeds_deg_s: tuple[float, ...]
    joint_accelerations_deg_s2: tuple[float, ...]


@dataclass(frozen=True)
class ArmInfo:
    model: str  # e.g. "MODEL_ID_L31" (Gen3-lite)
    degrees_of_freedom: int
    actuator_count: int
    serial: str

    @property
    def is_gen3_lite(self) -> bool:
        return self.model == "MODEL_ID_L31" and self.degrees_of_freedom == 6


class ArmDriver(abc.ABC):
    """The driver contract. ``tests/arm/test_driver_contract.py`` checks every backend against it."""

    table: TableFrame
    max_speed_cm_s: float = MAX_SPEED_CM_S
    margin_cm: float = 1.0
    cyclic_transport: str = "tcp"  # "udp" where the backend has a cyclic (BaseCyclic over UDP) channel

    # ----------------------------------------------------------- lifecycle
    @abc.abstractmethod
    def close(self) -> None:
        """Stop any velocity stream, close the session and the connection (always safe to call)."""

    def __enter__(self) -> "ArmDriver":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------- reading
    @abc.abstractmethod
    def info(self) -> ArmInfo: ...

    @abc.abstractmethod
    def limits(self) -> ArmLimits: ...

    @abc.abstractmethod
    def arm_state(self) -> str:
        """Kortex ArmState name, e.g. 'ARMSTATE_SERVOING_READY' or 'ARMSTATE_IN_FAULT'."""

    @abc.abstractmethod
    def servoing_mode(self) -> str: ...

    @abc.abstractmethod
    def pose(self) -> tuple[float, ...]:
        """Tool pose in the base frame (m, deg)."""

    @abc.abstractmethod
    def joint_angles(self) -> tuple[float, ...]:
        """Joint angles in degrees, [0, 360)."""

    def position_cm(self) -> tuple[float, float]:
        """Tool position in the table frame W (cm)."""
        p = self.pose()
        return self.table.to_table(p[0], p[1])

    @abc.abstractmethod
    def feedback(self) -> FeedbackSample:
        """One cyclic feedback sample (UDP when available, TCP otherwise)."""

    @abc.abstractmethod
    def iter_feedback(self, rate_hz: float = 100.0, duration_s: Optional[float] = None) -> Iterator[FeedbackSample]:
        """Feedback samples at up to ``rate_hz`` (at most 1000) for ``duration_s`` (None: until closed)."""

    @abc.abstractmethod
    def on_feedback(self, callback: Callable[[FeedbackSample], None], rate_hz: float = 100.0) -> Callable[[], None]:
        """Call ``callback`` from a background thread at up to ``rate_hz``; returns a function that stops it."""

    # -------------------------------------------------------------- motion
    @abc.abstractmethod
    def home(self, timeout_s: float = 60.0) -> MotionResult: ...

    @abc.abstractmethod
    def move_to(self, x_cm: float, y_cm: float, speed_cm_s: float = 10.0, wait: bool = True,
                timeout_s: float = 60.0) -> Optional[MotionResult]:
        """Straight-line reach to W (x, y) at the plane height, tool down."""

    @abc.abstractmethod
    def move_joints(self, angles_deg: Sequence[float], speed_deg_s: float = 20.0, wait: bool = True,
                    timeout_s: float = 60.0) -> Optional[MotionResult]:
        """Joint-space reach (degrees, any equivalent of [0, 360)); the tool path is not a line."""

    @abc.abstractmethod
    def follow_path(self, points_cm: Sequence[tuple[float, float]], speed_cm_s: float = 10.0,
                    blending_radius_cm: float = 0.0, wait: bool = True,
                    timeout_s: float = 120.0) -> Optional[MotionResult]:
        """Cartesian waypoints in W, each reached at up to ``speed_cm_s``."""

    @abc.abstractmethod
    def set_velocity(self, vx_cm_s: float, vy_cm_s: float) -> tuple[float, float]:
        """Stream a planar velocity (W, cm/s); returns the velocity actually sent after the safety limits."""

    def track(self, x_cm: float, y_cm: float, vx_cm_s: float = 0.0, vy_cm_s: float = 0.0,
              measured_cm: Optional[tuple[float, float]] = None) -> tuple[float, float]:
        """Position streaming: one step toward a moving reference (W, cm) with its velocity as
        feed-forward, v = v_ref + K (p_ref - p) (K: the backend's tracking gain), sent with
        ``set_velocity`` and so under the same limits; the reference is kept on the table.
        ``measured_cm``: the tool position the reference was made from (p), so that a reference
        "where the hand is" adds nothing even when a newer sample has arrived since; without
        it, the backend's latest sample (``tracked_position_cm``)."""
        w, h = self.table.table_size_cm
        m = self.margin_cm
        rx, ry = min(max(x_cm, m), w - m), min(max(y_cm, m), h - m)
        px, py = self.tracked_position_cm() if measured_cm is None else measured_cm
        k = self.track_gain_per_s
        return self.set_velocity(vx_cm_s + k * (rx - px), vy_cm_s + k * (ry - py))

    track_gain_per_s: float = 4.0

    def tracked_position_cm(self) -> tuple[float, float]:
        """The tool position ``track`` closes its loop on (a backend may serve its latest sample)."""
        return self.position_cm()

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate to rest (within limits)."""

    @abc.abstractmethod
    def estop(self) -> None:
        """Emergency stop: halt now; the arm stays in fault until clear_faults()."""

    @abc.abstractmethod
    def clear_faults(self) -> None: ...

    @abc.abstractmethod
    def wait_motion(self, timeout_s: float = 60.0) -> MotionResult:
        """Wait until the last started motion ends or aborts."""
