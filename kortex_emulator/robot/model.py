"""Kinova Gen3-lite (6 DoF) model parameters and the Pinocchio model built from them.

The numbers are facts taken from Kinova's public description of the arm (ros_kortex,
``kortex_description/arms/gen3_lite/6dof``): joint origins, axes and link inertials as in the
GEN3-LITE URDF; joint position limits as in ``gen3_lite_macro.xacro`` (the URDF file's
+-2.76/2.67 rad are wider than the arm's documented +-153.6..145 deg, so the stricter xacro values
are used); joint speed limits 1.6 rad/s (J0-J4) and 3.2 rad/s (J5) as in that xacro.

The "tool" point that the Kortex pose reports is the tool frame of the arm fitted with the
Gen3-lite 2F gripper: 0.13 m along the z axis of the last joint's frame (the URDF's fixed
``END_EFFECTOR`` joint; the gripper macro puts its ``tool_frame`` at the same 0.130 m). The gripper's
own mass is not included (the URDF has none for it).

Pinocchio's split is kept: :func:`build_model` returns a Model that callers must treat as
immutable; every user keeps its own ``Data``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

__all__ = [
    "JointSpec",
    "LinkSpec",
    "BASE_LINK",
    "JOINTS",
    "LINKS",
    "TOOL_OFFSET_XYZ",
    "TOOL_FRAME",
    "HOME_DEG",
    "RETRACT_DEG",
    "ZERO_DEG",
    "JOINT_SPEED_LIMITS_DEG_S",
    "JOINT_ACCEL_LIMITS_DEG_S2",
    "JOINT_LIMITS_DEG",
    "EFFORT_LIMITS_NM",
    "ARMATURE_KG_M2",
    "build_model",
]


@dataclass(frozen=True)
class LinkSpec:
    """Rigid body: mass (kg), centre of mass (m, link frame), inertia about the CoM (kg m^2)."""

    name: str
    mass: float
    com: tuple[float, float, float]
    # ixx, ixy, ixz, iyy, iyz, izz
    inertia: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class JointSpec:
    """Revolute joint: placement in the parent link frame, axis, limits (rad, rad/s, N m)."""

    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    velocity: float
    effort: float
    child: LinkSpec


BASE_LINK = LinkSpec(
    "BASE", 1.14608471, (0.00244324, 0.00015573, 0.08616742),
    (0.00335854, 3.9e-07, 0.00010989, 0.003311, 1.91e-06, 0.00077158),
)

JOINTS: tuple[JointSpec, ...] = (
    JointSpec(
        "J0", (0.0, 0.0, 0.12825), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), -2.68, 2.68, 1.6, 10.0,
        LinkSpec("SHOULDER", 0.95974404, (2.477e-05, 0.02213531, 0.09937686),
                 (0.00165947, 2e-08, 3.6e-07, 0.00140355, 0.00034927, 0.00089493)),
    ),
    JointSpec(
        "J1", (0.0, -0.03, 0.115), (1.5708, 0.0, 0.0), (0.0, 0.0, 1.0), -2.61, 2.61, 1.6, 14.0,
        LinkSpec("ARM", 1.17756164, (0.02998299, 0.21154808, 0.0453031),
                 (0.01149277, 1e-06, 1.6e-07, 0.00102851, 0.00140765, 0.01133492)),
    ),
    JointSpec(
        "J2", (0.0, 0.28, 0.0), (-3.1416, 0.0, 0.0), (0.0, 0.0, 1.0), -2.61, 2.61, 1.6, 10.0,
        LinkSpec("FOREARM", 0.59767669, (0.0301559, 0.09502206, 0.0073555),
                 (0.00163256, 7.11e-06, 1.54e-06, 0.00029798, 9.587e-05, 0.00169091)),
    ),
    JointSpec(
        "J3", (0.0, -0.14, 0.02), (1.5708, 0.0, 0.0), (0.0, 0.0, 1.0), -2.60, 2.60, 1.6, 7.0,
        LinkSpec("LOWER_WRIST", 0.52693412, (0.00575149, 0.01000443, 0.08719207),
                 (0.00069098, 2.4e-07, 0.00016483, 0.00078519, 7.4e-07, 0.00034115)),
    ),
    JointSpec(
        "J4", (0.0285, 0.0, 0.105), (0.0, 1.5708, 0.0), (0.0, 0.0, 1.0), -2.53, 2.53, 1.6, 7.0,
        LinkSpec("UPPER_WRIST", 0.58097325, (0.08056517, 0.00980409, 0.01872799),
                 (0.00021268, 5.21e-06, 2.91e-06, 0.00106371, 1.1e-07, 0.00108465)),
    ),
    JointSpec(
        "J5", (-0.105, 0.0, 0.0285), (0.0, -1.5708, 0.0), (0.0, 0.0, 1.0), -2.60, 2.60, 3.2, 7.0,
        # The last link carries no inertial data in the description (gripper not modelled).
        LinkSpec("END_EFFECTOR", 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    ),
)
LINKS: tuple[LinkSpec, ...] = (BASE_LINK,) + tuple(j.child for j in JOINTS)

#: Tool frame (2F gripper tool point) in the END_EFFECTOR (last joint) frame.
TOOL_OFFSET_XYZ: tuple[float, float, float] = (0.0, 0.0, 0.13)
TOOL_FRAME = "tool_frame"

# Kortex default actions (Kinova's simulation builds them from the MoveIt named targets), degrees.
HOME_DEG = np.degrees([0.0, -0.28, 1.309, 0.0, -1.047, 0.0])
RETRACT_DEG = np.degrees([-0.0522, 0.3664, 2.53, -1.536, -0.6981, -1.5184])
ZERO_DEG = np.zeros(6)

JOINT_LIMITS_DEG = np.degrees([[j.lower, j.upper] for j in JOINTS])
JOINT_SPEED_LIMITS_DEG_S = np.degrees([j.velocity for j in JOINTS])
EFFORT_LIMITS_NM = np.array([j.effort for j in JOINTS])
#: Joint acceleration limits used for joint-space motions and joint-space stops (our choice:
#: 5 rad/s^2 for J0-J4, 10 rad/s^2 for J5 as in Kinova's ROS simulation; the simulation's
#: 0.4..1 rad/s^2 for J0-J3 would make a stop from 25 cm/s take more than a second).
JOINT_ACCEL_LIMITS_DEG_S2 = np.degrees([5.0, 5.0, 5.0, 5.0, 5.0, 10.0])
#: Reflected actuator (rotor) inertia per joint, kg m^2. Our estimate; the public description has
#: none. It keeps the mass matrix regular (the last link carries no inertia).
ARMATURE_KG_M2 = (0.01, 0.01, 0.01, 0.005, 0.005, 0.005)


def _inertia(link: LinkSpec) -> pin.Inertia:
    ixx, ixy, ixz, iyy, iyz, izz = link.inertia
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return pin.Inertia(link.mass, np.array(link.com), tensor)


def _placement(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz, dtype=float))


def _joint_model(axis: tuple[float, float, float]) -> pin.JointModel:
    ax = np.array(axis, dtype=float)
    for i, cls in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
        unit = np.zeros(3)
        unit[i] = 1.0
        if np.allclose(ax, unit):
            return cls()
    return pin.JointModelRevoluteUnaligned(ax / np.linalg.norm(ax))


@lru_cache(maxsize=1)
def build_model() -> pin.Model:
    """The Gen3-lite as a Pinocchio Model (gravity -z, fixed base). Do not mutate the result."""
    model = pin.Model()
    model.name = "gen3_lite"
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]))
    model.appendBodyToJoint(0, _inertia(BASE_LINK), pin.SE3.Identity())
    parent_joint, parent_frame = 0, model.addBodyFrame(BASE_LINK.name, 0, pin.SE3.Identity(), 0)
    for spec in JOINTS:
        jid = model.addJoint(
            parent_joint, _joint_model(spec.axis), _placement(spec.xyz, spec.rpy), spec.name,
            np.array([spec.effort]), np.array([spec.velocity]),
            np.array([spec.lower]), np.array([spec.upper]),
        )
        joint_frame = model.addJointFrame(jid, parent_frame)
        model.appendBodyToJoint(jid, _inertia(spec.child), pin.SE3.Identity())
        parent_frame = model.addBodyFrame(spec.child.name, jid, pin.SE3.Identity(), joint_frame)
        parent_joint = jid
    tool = pin.SE3(np.eye(3), np.array(TOOL_OFFSET_XYZ))
    model.addFrame(pin.Frame(TOOL_FRAME, parent_joint, parent_frame, tool, pin.FrameType.OP_FRAME))
    model.armature = np.array(ARMATURE_KG_M2)
    return model


def reach_bound_m() -> float:
    """Upper bound of the distance from the J1 (shoulder pitch) origin to the tool point."""
    links = [np.linalg.norm(j.xyz) for j in JOINTS[2:]]
    return float(sum(links) + np.linalg.norm(TOOL_OFFSET_XYZ))
