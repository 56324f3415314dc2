"""One scene exchange per control period (issue 13): an Advance brings the camera frame when due,
frames through shared memory on loopback, and what the arm reported during an advance is known
when the world's wait() returns (no wall-clock wait)."""
from __future__ import annotations

import numpy as np
import pytest

from kortex_emulator.config import CameraConfig
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.camera.sources import SourceError, open_source
from neucf_hw.experiments.scenarios import BeaconEvent
from neucf_hw.experiments.world import EmulatorWorld
from neucf_hw.beacons import BeaconKind
from neucf_hw.frame_ring import FrameRing, RingReader
from neucf_hw.pb import neucf_scene_pb2 as pb


@pytest.fixture
def emu():
    cam = CameraConfig(width=320, height=180, fps=15.0, noise_sigma=0.0)  # no noise: renders compare exactly
    with Emulator(loopback_config(camera=cam)) as e:
        yield e


@pytest.fixture
def world(emu):
    w = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
    yield w
    w.close()


def test_shared_memory_frames_equal_raw_frames(emu, world) -> None:
    raw = open_source(f"emulator://127.0.0.1:{emu.scene_port}?encoding=raw")
    try:
        emu.scene.place("target", 20.0, 30.0)
        a, b = world.source.read(), raw.read()
        assert world.source.request.encoding == pb.SHARED_MEMORY
        assert world.arm.cyclic_transport == "udp"  # feedback over BaseCyclic/UDP, as on the real arm
        assert a.image.shape == (180, 320, 3) and np.array_equal(a.image, b.image) and a.index + 1 == b.index
    finally:
        raw.close()


def test_an_advance_brings_the_frame_when_due_and_a_scene_change_drops_it(emu, world) -> None:
    world.reset()
    world.beacons()  # the runner looks: from now on frames come with advances
    renders = emu.scene.frame_index
    world.wait(0.025)  # not a camera period yet (1/15 s): no frame rendered
    assert emu.scene.frame_index == renders
    world.wait(0.05)
    assert emu.scene.frame_index == renders + 1
    t = world.now()
    assert world._lockstep.frame_at(t) is not None  # rendered at the instant the runner looks
    world.wait(0.075)
    world.apply(BeaconEvent(0.0, "place", 7, BeaconKind.TARGET, (25.0, 30.0)))  # after the frame, same instant
    before = emu.scene.frame_index
    states = world.beacons()
    assert emu.scene.frame_index == before + 1  # taken afresh: the frame must show the new ball
    assert [round(b.table_cm[0]) for b in states] == [25]


def test_a_motion_end_during_an_advance_is_known_when_wait_returns(emu, monkeypatch) -> None:
    """In every advance: the driver has the motion's end exactly when the emulator has ended it,
    even when its notification callbacks are slow (a loaded machine)."""
    import time

    from neucf_hw.arm import ArmTimeoutError
    from neucf_hw.arm.kortex_arm import KortexArm

    handle = KortexArm._on_action
    monkeypatch.setattr(KortexArm, "_on_action", lambda self, payload: (time.sleep(0.03), handle(self, payload)))
    world = EmulatorWorld(emu.url, f"127.0.0.1:{emu.scene_port}", camera_fps=15.0)
    try:
        arm = world.arm
        x, y = arm.position_cm()
        arm.move_to(x + 3.0, y + 3.0, speed_cm_s=10.0, wait=False)
        for _ in range(200):
            world.wait(0.05)
            ended = not emu.core.arm.busy
            try:
                result = arm.wait_motion(timeout_s=0.0)  # no wall-clock wait
            except ArmTimeoutError:
                assert not ended, "the emulator ended the motion but the driver did not know yet"
                continue
            assert ended and result.ok
            return
        pytest.fail("the reach never ended")
    finally:
        world.close()


def test_the_ring_refuses_a_frame_that_was_overwritten(tmp_path) -> None:
    ring = FrameRing(12, slots=2, folder=tmp_path)
    reader = RingReader()
    try:
        first = ring.put(np.arange(12, dtype=np.uint8), index=1)
        assert list(reader.read(*first, index=1)) == list(range(12))
        ring.put(np.zeros(12, np.uint8), index=2)
        ring.put(np.ones(12, np.uint8), index=3)  # two slots: frame 3 took frame 1's
        with pytest.raises(LookupError, match="overwritten"):
            reader.read(*first, index=1)
        with pytest.raises(ValueError):
            ring.put(np.zeros(5, np.uint8), index=4)
    finally:
        reader.close()
        ring.close()
    assert not list(tmp_path.iterdir())  # the file is removed


def test_a_borrowed_slot_is_used_in_place_and_knows_when_it_was_overwritten(tmp_path) -> None:
    ring = FrameRing(12, slots=2, folder=tmp_path)
    reader = RingReader()
    try:
        first = ring.put(np.arange(12, dtype=np.uint8), index=1)
        view = reader.view(*first, index=1)
        assert list(view) == list(range(12)) and not view.flags.writeable
        assert reader.holds(first[0], first[1], 1)
        ring.put(np.zeros(12, np.uint8), index=2)
        assert reader.holds(first[0], first[1], 1)  # the other slot: frame 1 is still there
        ring.put(np.ones(12, np.uint8), index=3)  # frame 3 takes frame 1's slot: the view now shows it
        assert not reader.holds(first[0], first[1], 1) and list(view) == [1] * 12
        with pytest.raises(LookupError, match="overwritten"):
            reader.check(first[0], first[1], 1)
        with pytest.raises(LookupError, match="overwritten"):
            reader.view(*first, index=1)
    finally:
        reader.close()
        ring.close()


def test_lockstep_frames_are_borrowed_and_one_overwritten_while_read_is_taken_again(emu, world, monkeypatch,
                                                                                  caplog) -> None:
    """The runner detects on the emulator's shared memory in place (no 1.5 MB copy per frame). If
    the slot is written again while it is read (another client taking frames from the same
    emulator), the tracker keeps nothing of it and the world takes a fresh frame."""
    world.reset()
    emu.scene.place("target", 20.0, 30.0)
    world.beacons()
    world.wait(0.075)
    frame = world._lockstep._frame
    assert frame is not None and frame.lease is not None and frame.lease()
    assert not frame.image.flags.writeable
    other = open_source(f"emulator://127.0.0.1:{emu.scene_port}?encoding=shm")
    detect = world.pipeline.detector.detect
    updates = []
    monkeypatch.setattr(world.pipeline.tracker, "update",
                        lambda dets, t, _u=world.pipeline.tracker.update: updates.append(t) or _u(dets, t))

    def detect_while_others_read(image):
        for _ in range(4):  # frame_ring.SLOTS frames later the borrowed slot is written again
            other.read()
        return detect(image)

    monkeypatch.setattr(world.pipeline.detector, "detect", detect_while_others_read)
    try:
        states = world.beacons()
    finally:
        other.close()
    assert "overwritten in shared memory" in caplog.text
    assert len(updates) == 1  # the fresh frame reached the tracker, the overwritten one never did
    assert world.last_frame.index > frame.index and world.last_frame.lease is None  # the fresh frame, a copy
    assert [round(b.table_cm[0]) for b in states] == [20]


def test_shared_memory_from_another_host_is_a_clear_error(emu) -> None:
    src = open_source(f"emulator://127.0.0.1:{emu.scene_port}?encoding=shm")
    try:
        msg = pb.CameraFrame(width=2, height=1, encoding=pb.SHARED_MEMORY, index=1)
        msg.shared_memory.path, msg.shared_memory.size = "/nonexistent/neucf-frames-1-x", 6
        with pytest.raises(SourceError, match="needs the emulator on this host"):
            src.frame_of(msg)
    finally:
        src.close()


def test_the_clock_has_its_own_socket_and_answers_what_grpc_answers(emu, world) -> None:
    """The advance goes over the clock's own socket (SceneState.clock_port), not gRPC; its answer
    is the scene state gRPC gives, and a refused advance is a clear error on both."""
    import grpc

    from neucf_hw.experiments.lockstep import ClockLink

    state = world.scene.GetState(pb.Empty(), timeout=5.0)
    assert state.clock_port > 0 and world._lockstep._link is not None
    steps = emu.core.clock.steps
    world.wait(0.025)
    assert emu.core.clock.steps == steps + 25 and world.now() == pytest.approx(state.time_s + 0.025)
    via_grpc = world.scene.GetState(pb.Empty(), timeout=5.0)
    link = ClockLink("127.0.0.1", state.clock_port)
    try:
        via_socket = link.exchange(pb.AdvanceRequest(seconds=0.0))
        assert via_socket.time_s == via_grpc.time_s and via_socket.physics_steps == via_grpc.physics_steps
        with pytest.raises(RuntimeError, match=r"refused the advance: seconds -1.0 is not in \[0, 3600\]"):
            link.exchange(pb.AdvanceRequest(seconds=-1.0))
        with pytest.raises(grpc.RpcError):
            world.scene.Advance(pb.AdvanceRequest(seconds=-1.0), timeout=5.0)
        assert link.exchange(pb.AdvanceRequest(seconds=0.001)).physics_steps == via_grpc.physics_steps + 1
    finally:
        link.close()


def test_the_clock_socket_answers_garbage_with_an_error_and_keeps_serving(emu) -> None:
    import socket

    from neucf_hw import clock_wire
    from neucf_hw.kortex.framing import TcpFrameReader, encode_tcp

    reader = TcpFrameReader()

    def exchange(s, data: bytes) -> pb.AdvanceReply:
        s.sendall(data)
        frames: list[bytes] = []
        while not frames:
            frames = reader.feed(s.recv(1 << 16))
        return clock_wire.unpack(clock_wire.REPLY, frames[0], pb.AdvanceReply)

    with socket.create_connection(("127.0.0.1", emu._scene_servicer.clock_port), timeout=5.0) as s:
        assert "not an AdvanceRequest" in exchange(s, encode_tcp(bytes((clock_wire.REQUEST,)) + b"\xff\xff")).error
        assert "kind 1, got kind 7" in exchange(s, encode_tcp(b"\x07")).error
        reply = exchange(s, clock_wire.pack(clock_wire.REQUEST, pb.AdvanceRequest(seconds=0.002)))
        assert not reply.error and reply.state.time_s == pytest.approx(0.002)


def test_a_real_time_emulator_has_no_clock_socket() -> None:
    with Emulator(loopback_config(lockstep=False)) as e:
        import grpc

        from neucf_hw.pb import neucf_scene_pb2_grpc as pbg

        with grpc.insecure_channel(f"127.0.0.1:{e.scene_port}") as ch:
            assert pbg.SceneStub(ch).GetState(pb.Empty(), timeout=5.0).clock_port == 0


def test_the_advance_brings_the_feedback_a_udp_request_then_gets(emu, world) -> None:
    """The driver's next feedback() after a wait is the arm's state at the end of the advance,
    exactly what BaseCyclic.RefreshFeedback over UDP answers at that instant (but the frame id);
    a call to the arm in between drops it, and the next sample comes over UDP again."""
    arm = world.arm
    udp = arm._udp_router
    arm.set_velocity(2.0, 1.0)
    world.wait(0.1)
    sent = udp.last_tx
    held = arm.feedback()
    assert udp.last_tx == sent  # no UDP request: the sample came with the advance
    asked = arm.feedback()  # once only: this one is a real UDP request at the same instant
    assert udp.last_tx > sent
    for field in ("position_cm", "velocity_cm_s", "tool_pose", "tool_twist", "joints_deg", "joint_speeds_deg_s",
                  "arm_state", "gripper_position"):
        assert getattr(held, field) == getattr(asked, field), field
    assert held.speed_cm_s > 1.0
    world.wait(0.025)
    arm.set_velocity(0.0, 0.0)  # an RPC to the arm: the held sample is dropped
    sent = udp.last_tx
    arm.feedback()
    assert udp.last_tx > sent
