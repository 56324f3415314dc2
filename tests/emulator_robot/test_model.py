import numpy as np
import pinocchio as pin

from kortex_emulator.robot.model import (
    HOME_DEG,
    JOINT_LIMITS_DEG,
    RETRACT_DEG,
    TOOL_FRAME,
    build_model,
)


def test_fk_matches_urdf(urdf_path):
    ours = build_model()
    ref = pin.buildModelFromUrdf(str(urdf_path))
    d1, d2 = ours.createData(), ref.createData()
    tool, dummy = ours.getFrameId(TOOL_FRAME), ref.getFrameId("DUMMY")
    rng = np.random.default_rng(3)
    for _ in range(8):
        q = rng.uniform(-2.6, 2.6, 6)
        pin.framesForwardKinematics(ours, d1, q)
        pin.framesForwardKinematics(ref, d2, q)
        assert np.allclose(d1.oMf[tool].homogeneous, d2.oMf[dummy].homogeneous, atol=1e-12)
        for j in range(1, 7):
            assert np.allclose(d1.oMi[j].homogeneous, d2.oMi[j].homogeneous, atol=1e-12)


def test_inertias_match_urdf(urdf_path):
    ours = build_model()
    ref = pin.buildModelFromUrdf(str(urdf_path))
    assert ours.nq == ref.nq == 6
    for j in range(ours.njoints):
        assert np.allclose(ours.inertias[j].matrix(), ref.inertias[j].matrix(), atol=1e-12), j
        assert ours.names[j] == ref.names[j]


def test_limits_and_default_actions():
    lim = JOINT_LIMITS_DEG
    assert np.allclose(lim[:, 1], [153.55, 149.54, 149.54, 148.97, 144.96, 148.97], atol=0.05)
    assert np.allclose(lim[:, 0], -lim[:, 1])
    assert np.allclose(HOME_DEG % 360, [0, 343.96, 75.00, 0, 300.01, 0], atol=0.01)
    assert np.allclose(RETRACT_DEG % 360, [357.01, 20.99, 144.96, 271.99, 320.00, 273.00], atol=0.01)
    for q in (HOME_DEG, RETRACT_DEG):
        assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])


def test_dynamics_is_regular():
    m = build_model()
    d = m.createData()
    q = np.array([0.1, -0.5, 1.2, 0.3, -0.4, 0.2])
    v = np.array([0.1, 0.2, -0.1, 0.3, 0.2, 0.1])
    a = np.arange(1.0, 7.0)
    tau = pin.rnea(m, d, q, v, a).copy()
    assert np.allclose(pin.aba(m, d, q, v, tau), a, atol=1e-9)
