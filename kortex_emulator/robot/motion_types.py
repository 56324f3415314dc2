"""What every motion is made of: its error, the limits it is planned within, its kind, and the
protocols of the reference generators that drive it.

Two sorts of generator feed the joint controller one reference per physics step:

* :class:`PlannedMotion`: precomputed rows (q, qd, qdd) at every step, built at command time by
  :mod:`.joint_plans` and :mod:`.cartesian_plans`, so that every refusal (limits, workspace, speed)
  happens before the arm moves.
* online generators (:mod:`.online`, the :class:`OnlineGenerator` protocol): a joint velocity per
  control block, from Ruckig's online interfaces; the arm ramps to it after its governor
  (:mod:`.governor`).

Units: rad, rad/s, m, m/s, SI.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["MotionError", "Limits", "MotionKind", "MotionGenerator", "OnlineGenerator", "PlannedMotion"]


class MotionError(Exception):
    """A refused or failed motion; ``sub_code`` is a Kortex SubErrorCodes name."""

    def __init__(self, sub_code: str, message: str) -> None:
        super().__init__(f"{sub_code}: {message}")
        self.sub_code = sub_code
        self.message = message


@dataclass(frozen=True)
class Limits:
    dt: float  # the generator's step: the physics step for plans, the control block for online ones
    q_lower: np.ndarray
    q_upper: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray
    qddd_max: np.ndarray
    lin_v: float  # tool linear speed limit, m/s
    lin_a: float
    lin_j: float
    ang_v: float  # tool angular speed limit, rad/s
    ang_a: float
    ang_j: float


class MotionKind(enum.Enum):
    """What the arm is running (the state of ``ArmSim``'s state machine besides IDLE).

    ``planned``: a PlannedMotion. ``guarded``: an online motion the arm aborts and brakes when it
    heads into a joint limit, a protection zone or the workspace boundary (a stop already brakes;
    low-level commands are the client's)."""

    #          label              planned guarded
    JOINT_REACH = ("joint reach", True, False)  # reach_joint_angles
    CARTESIAN_REACH = ("Cartesian reach", True, False)  # reach_pose
    WAYPOINTS = ("waypoints", True, False)  # play_waypoints
    TWIST = ("twist", False, True)  # set_twist: a TwistGenerator
    JOINT_SPEEDS = ("joint speeds", False, True)  # set_joint_speeds: a JointVelocityGenerator
    LOW_LEVEL = ("low level", False, False)  # low-level servoing: a LowLevelGenerator, no motion id
    STOPPING = ("stopping", False, False)  # braking to rest after stop() or an abort; no motion id

    def __init__(self, label: str, planned: bool, guarded: bool) -> None:
        self.label = label
        self.planned = planned  # plain attributes: read once per control block
        self.guarded = guarded


@runtime_checkable
class MotionGenerator(Protocol):
    """What the arm asks of every generator, planned or online."""

    #: The tool follows a Cartesian reference: stops brake along the path at the tool's linear
    #: limits (else all joints stop together), and a stop continues with a Cartesian generator.
    cartesian: bool


@runtime_checkable
class OnlineGenerator(MotionGenerator, Protocol):
    """A joint velocity per control block (``Limits.dt`` of the generator = the block's length).

    The arm calls, once per block: ``qd_next`` (the wanted velocity), its speed governor, then
    ``commit`` with the scale the governor applied, its acceleration bound, then ``sync`` with the
    velocity the block will ramp to; the motion ends when ``at_rest``."""

    def qd_next(self, q: np.ndarray) -> np.ndarray: ...

    def commit(self, scale: float) -> None:
        """The governor let ``scale`` (<= 1) of the step through: advance internal references by it."""

    def sync(self, qd: np.ndarray) -> None:
        """The joint velocity the arm will reach at the end of the block (after every bound)."""

    @property
    def at_rest(self) -> bool: ...


class PlannedMotion:
    """Precomputed reference: row k of q, qd is the reference at (k + 1) dt after the start,
    qdd[k] the acceleration over step k; q_now / qd_now are the references at k dt. qd and qdd
    are the backward differences of q, so the joint controller tracks them exactly."""

    def __init__(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, cartesian: bool,
                 q0: np.ndarray, qd0: np.ndarray) -> None:
        self.q, self.qd, self.qdd = q, qd, qdd
        self.q_now = np.vstack([q0[None, :], q[:-1]])
        self.qd_now = np.vstack([qd0[None, :], qd[:-1]])
        self.cartesian = cartesian
        self.k = 0  # next row to follow
        self.n = len(q)
        #: (row at which to brake, zone id) for a protection zone on the path (see .braking)
        self.zone_stop: tuple[int, int] | None = None
