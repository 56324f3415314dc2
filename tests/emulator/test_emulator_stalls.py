"""The emulator's cyclic path never waits for the robot lock, and its stall log times what could
hold that path up (UDP queue and serve times, physics batches, GC pauses)."""
from __future__ import annotations

import gc
import logging
import threading
import time

import numpy as np
import pytest

from kortex_emulator.config import EmulatorConfig
from kortex_emulator.emulator import Emulator, loopback_config
from kortex_emulator.stalls import StallLog
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.router import Router
from neucf_hw.kortex.session import SessionManager
from neucf_hw.kortex.transport import UdpTransport
from neucf_hw.pb import BaseCyclic_pb2, Common_pb2


def _udp_client(emu: Emulator) -> tuple[Router, SessionManager]:
    router = Router(UdpTransport("127.0.0.1", emu.udp_port))
    session = SessionManager(router)
    session.create("admin", "admin", 60000, 5000)
    return router, session


def _feedback(router: Router, timeout: float = 2.0) -> BaseCyclic_pb2.Feedback:
    return router.call(uid("BaseCyclic.RefreshFeedback"), None, BaseCyclic_pb2.Feedback, timeout=timeout)


def _tool_xyz(fb: BaseCyclic_pb2.Feedback) -> np.ndarray:
    return np.array([fb.base.tool_pose_x, fb.base.tool_pose_y, fb.base.tool_pose_z])


@pytest.fixture
def emu():
    with Emulator(loopback_config(scene_port=None)) as emulator:
        yield emulator


def test_stall_log_counts_every_event_and_logs_those_over_the_threshold(caplog):
    stalls = StallLog(0.005)
    with caplog.at_level(logging.WARNING, logger="kortex_emulator.stalls"):
        stalls.record("udp serve", 0.001)
        stalls.record("udp serve", 0.012, "detail")
        stalls.record("physics", 0.002)
    s = stalls.kinds["udp serve"]
    assert (s.count, s.over) == (2, 1) and s.worst_s == pytest.approx(0.012)
    assert stalls.kinds["physics"].over == 0
    assert [r.getMessage() for r in caplog.records] == ["stall: udp serve 12.0 ms (detail)"]
    assert "udp serve: 2 timed, 1 over 5 ms (together 12 ms), worst 12.0 ms" in stalls.summary()
    with pytest.raises(ValueError):
        StallLog(0.0)


def test_stall_log_times_garbage_collections():
    stalls = StallLog(10.0)
    stalls.install_gc_timing()
    try:
        gc.collect()
    finally:
        stalls.remove_gc_timing()
    assert stalls.kinds["gc"].count >= 1
    assert stalls._on_gc not in gc.callbacks


def test_cyclic_feedback_is_answered_while_the_robot_lock_is_held(emu):
    router, session = _udp_client(emu)
    try:
        emu.core.arm.set_twist([0.05, 0.0, 0.0], [0.0, 0.0, 0.0])
        emu.core.clock.advance(0.3)
        published = emu.core.clock.latest
        held = threading.Event()

        def hold() -> None:
            with emu.core.lock:
                held.set()
                time.sleep(1.5)

        holder = threading.Thread(target=hold)
        holder.start()
        held.wait(2.0)
        t0 = time.monotonic()
        fb = _feedback(router, timeout=1.0)
        waited = time.monotonic() - t0
        holder.join()
        assert waited < 1.0  # answered from the published state, not after the holder let go
        expected = emu.core.arm.kin.tool_pose(published.q)[:3]
        assert np.allclose(_tool_xyz(fb), expected, atol=1e-6)
    finally:
        session.close()
        router.close()


def test_cyclic_feedback_reads_the_current_state_when_the_lock_is_free(emu):
    router, session = _udp_client(emu)
    try:
        emu.core.arm.set_twist([0.0, 0.05, 0.0], [0.0, 0.0, 0.0])
        emu.core.clock.advance(0.5)
        with emu.core.lock:
            emu.core.arm.estop()  # changes the state without a physics step
        fb = _feedback(router)
        assert np.allclose(_tool_xyz(fb), emu.core.arm.tool_pose()[:3], atol=1e-6)
        assert all(abs(a.velocity) < 1e-9 for a in fb.actuators)
        assert fb.base.active_state == Common_pb2.ARMSTATE_IN_FAULT
    finally:
        session.close()
        router.close()


def test_the_physics_clock_publishes_its_state_after_each_batch(emu):
    clock = emu.core.clock
    before = clock.latest.time
    clock.advance(0.05)
    assert clock.latest.time == pytest.approx(before + 0.05)
    assert np.array_equal(clock.latest.q, emu.core.arm.dyn.q)
    assert clock.latest.q is not emu.core.arm.dyn.q  # a copy, not a view of the live state


def test_the_stall_log_times_udp_replies_and_physics_batches():
    with Emulator(loopback_config(scene_port=None, stall_ms=1000.0)) as emulator:
        router, session = _udp_client(emulator)
        try:
            _feedback(router)
            emulator.core.clock.advance(0.1)
        finally:
            session.close()
            router.close()
        kinds = emulator.stall_log.kinds
        assert kinds["udp queue"].count >= 2 and kinds["udp serve"].count >= 2  # CreateSession, feedback
        assert 0 <= kinds["udp serve"].worst_s < 1.0
        assert kinds["physics"].count == 5  # lockstep advances in batches of 20 steps


def test_stall_ms_is_validated():
    with pytest.raises(ValueError, match="stall_ms"):
        EmulatorConfig(stall_ms=-1.0).validate()
    assert Emulator(loopback_config(scene_port=None)).stall_log is None


def test_a_cyclic_reader_runs_the_physics_steps_due_in_real_time(monkeypatch):
    from kortex_emulator.clock import MAX_BATCH_STEPS, PhysicsClock

    monkeypatch.setattr(PhysicsClock, "_run", lambda self: self._stop.wait())  # the clock thread idles
    with Emulator(loopback_config(lockstep=False, scene_port=None)) as emulator:
        router, session = _udp_client(emulator)  # CreateSession is not a cyclic read: no steps
        try:
            arm = emulator.core.arm
            assert arm.time == 0.0
            time.sleep(0.03)
            _feedback(router)
            assert 0.0 < arm.time <= MAX_BATCH_STEPS * arm.dt + 1e-12  # one batch per read at most
            for _ in range(30):
                _feedback(router)
            assert arm.time >= 0.03  # readers alone keep the physics going
            assert emulator.core.clock.latest.time == arm.time
        finally:
            session.close()
            router.close()


def test_the_command_line_sets_the_stall_threshold():
    from kortex_emulator.cli import build_parser, config_from_args

    assert config_from_args(build_parser().parse_args(["--stall-ms", "5"])).stall_ms == 5.0
    assert config_from_args(build_parser().parse_args([])).stall_ms == 0.0
    with pytest.raises(ValueError, match="stall_ms"):
        config_from_args(build_parser().parse_args(["--stall-ms", "-2"]))
