import numpy as np
import pytest

from kortex_emulator.robot.kinematics import IKError, Kinematics, pose_to_se3, se3_to_pose


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def test_euler_convention_is_extrinsic_xyz():
    tx, ty, tz = 30.0, -20.0, 75.0
    r = pose_to_se3([0, 0, 0, tx, ty, tz]).rotation

    def rx(a):
        a = np.radians(a)
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        a = np.radians(a)
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        a = np.radians(a)
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    assert np.allclose(r, rz(tz) @ ry(ty) @ rx(tx))
    assert np.allclose(se3_to_pose(pose_to_se3([0.1, 0.2, 0.3, tx, ty, tz])), [0.1, 0.2, 0.3, tx, ty, tz])


def test_pose_validation():
    with pytest.raises(ValueError):
        pose_to_se3([0, 0, 0])
    with pytest.raises(ValueError):
        pose_to_se3([0, 0, np.nan, 0, 0, 0])


def test_ik_round_trip_from_near_guess(kin):
    rng = np.random.default_rng(11)
    for _ in range(15):
        q = rng.uniform(0.85 * kin.lower, 0.85 * kin.upper)
        target = kin.tool_se3(q)
        sol = kin.ik(target, guess=q + rng.normal(0, 0.2, 6))
        assert kin.within_limits(sol)
        assert np.allclose(kin.tool_se3(sol).homogeneous, target.homogeneous, atol=1e-6)


def test_ik_round_trip_without_guess(kin):
    rng = np.random.default_rng(5)
    for _ in range(8):
        q = rng.uniform(0.7 * kin.lower, 0.7 * kin.upper)
        target = kin.tool_se3(q)
        sol = kin.ik(target, restarts=16)
        assert np.allclose(kin.tool_se3(sol).homogeneous, target.homogeneous, atol=1e-6)


def test_ik_unreachable(kin):
    with pytest.raises(IKError) as err:
        kin.ik(pose_to_se3([2.0, 0.0, 0.3, 180, 0, 0]))
    assert err.value.reason == "unreachable"
    assert err.value.sub_code == "CONTROL_OUTSIDE_WORKSPACE"


def test_ik_joint_limit(kin):
    # J4 at 170 deg (limit 145): the pose exists only outside the limits.
    target = kin.tool_se3(np.radians([0, 0, 0, 0, 170, 0]))
    with pytest.raises(IKError) as err:
        kin.ik(target)
    assert err.value.reason == "joint_limit"
    assert err.value.sub_code == "CONTROL_JOINT_POSITION_LIMIT"


def test_ik_singular(kin):
    # Arm straight up (singular), rotated beyond J0's limit.
    target = kin.tool_se3(np.radians([170, 0, 0, 0, 0, 0]))
    with pytest.raises(IKError) as err:
        kin.ik(target)
    assert err.value.reason in ("singular", "joint_limit")
