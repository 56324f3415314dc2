import numpy as np

from kortex_emulator.robot.dynamics import JointDynamics
from kortex_emulator.robot.model import build_model


def _run(always_aba: bool) -> np.ndarray:
    dyn = JointDynamics(build_model(), np.radians([0, -16, 75, 0, -60, 0]), always_aba=always_aba)
    q_ref = dyn.q.copy()
    qd_ref = np.zeros(6)
    for k in range(500):  # smooth reference: 0.3 rad/s^2 on every joint, then hold
        acc = np.full(6, 0.3) if k < 250 else np.zeros(6)
        q_now, qd_now = q_ref.copy(), qd_ref.copy()
        qd_ref = qd_ref + 0.001 * acc
        q_ref = q_ref + 0.001 * qd_ref
        dyn.step(q_now, qd_now, acc)
    return np.concatenate([dyn.q, dyn.qd, [np.abs(dyn.q - q_ref).max()]])


def test_shortcut_equals_aba_and_tracks_exactly():
    fast, exact = _run(False), _run(True)
    assert np.allclose(fast[:12], exact[:12], atol=1e-10)
    assert fast[12] < 1e-9  # a reference obeying the integrator is tracked exactly


def test_torque_saturation_uses_aba():
    dyn = JointDynamics(build_model(), np.zeros(6))
    dyn.step(np.zeros(6), np.zeros(6), np.full(6, 1e3))  # absurd acceleration: torques saturate
    assert dyn.saturated_steps == 1
    assert np.all(np.abs(dyn.tau) <= dyn.effort + 1e-12)
