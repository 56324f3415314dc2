import numpy as np

from kortex_emulator.robot.planar import (
    DEFAULT_TABLE,
    START_CM,
    TableFrame,
    base_to_table,
    reachable,
    start_joints_deg,
    table_to_base,
)


def test_table_transform_round_trip_and_reflection():
    for x, y in [(0, 0), (26, 4), (52, 47), (13.5, 30.2)]:
        xb, yb, zb = table_to_base(x, y)
        assert zb == DEFAULT_TABLE.plane_z_m
        assert np.allclose(base_to_table(xb, yb), (x, y))
    assert np.linalg.det(DEFAULT_TABLE.matrix[:, :2]) < 0  # W -> base is a reflection
    # W +y (away from the robot) is base +x (forward); W +x is base +y (robot's left).
    assert np.allclose(np.subtract(table_to_base(26, 10)[:2], table_to_base(26, 0)[:2]), [0.10, 0.0])
    assert np.allclose(np.subtract(table_to_base(36, 0)[:2], table_to_base(26, 0)[:2]), [0.0, 0.10])


def test_custom_transform_validation():
    import pytest

    with pytest.raises(ValueError):
        TableFrame(np.zeros((2, 2)))
    with pytest.raises(ValueError):
        TableFrame(np.zeros((2, 3)))


def test_start_pose_tool_down():
    from kortex_emulator.robot.kinematics import Kinematics

    q = start_joints_deg()
    pose = Kinematics().tool_pose(np.radians(q))
    assert np.allclose(pose[:3], table_to_base(*START_CM), atol=1e-6)
    r = Kinematics().tool_se3(np.radians(q)).rotation
    assert np.allclose(r[:, 2], [0, 0, -1], atol=1e-6)  # tool z axis points down


def test_used_region_reachable():
    for x in range(5, 48, 7):
        for y in range(6, 41, 7):
            assert reachable(x, y), (x, y)
    assert reachable(*START_CM)
    assert reachable(5, 40) and reachable(47, 40)
    assert not reachable(0, 47)  # far corner: beyond the reach with the tool down
    assert not reachable(26, 0)  # too close to the base
