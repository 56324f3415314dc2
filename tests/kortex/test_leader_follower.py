"""How the router reads: the waiting caller reads its own response (leader/follower), an idle
reader takes over only when no call runs, ``pump`` dispatches what has arrived, spin-waiting.

Against the wire server over loopback; see test_roundtrip.py for the protocol-level behaviour.
"""
from __future__ import annotations

import threading
import time

import pytest

from neucf_hw.kortex import router as router_module
from neucf_hw.kortex.errors import KortexTimeoutError
from neucf_hw.pb import Base_pb2, Common_pb2
from wire_server import ACTION_TOPIC, ARM_STATE, GET_ARM_STATE, READ_ACTION, WireServer, wait_for

KINDS = ["tcp", "udp"]
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")


@pytest.fixture
def ws():
    with WireServer() as server:
        yield server


def record_readers(client) -> list[int]:
    """Wrap the transport's receive to record which thread reads each batch that holds frames."""
    readers: list[int] = []
    receive = client.router.transport.receive

    def recording(timeout: float, spin: float = 0.0) -> list[bytes]:
        frames = receive(timeout, spin)
        if frames:
            readers.append(threading.get_ident())
        return frames

    client.router.transport.receive = recording
    return readers


def slow_read_action(ws: WireServer, delays: dict[int, float]) -> None:
    """ReadAction answers after ``delays[identifier]`` seconds (the server handles one request at a
    time per connection, so a slow one holds back those behind it)."""
    orig = ws.table.handlers[READ_ACTION]

    def slow(conn, msg):
        time.sleep(delays.get(msg.parse(Base_pb2.ActionHandle).identifier, 0.0))
        return orig(conn, msg)

    ws.table.handlers[READ_ACTION] = slow


def read_action(client, ident: int, timeout: float = 5.0) -> Base_pb2.Action:
    return client.router.call(READ_ACTION, Base_pb2.ActionHandle(identifier=ident), response_type=Base_pb2.Action,
                              timeout=timeout)


@pytest.mark.parametrize("kind", KINDS)
def test_caller_reads_its_own_response(ws, kind):
    with ws.login(kind, keepalive_interval=3600.0) as client:
        readers = record_readers(client)
        for _ in range(20):
            assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
        assert readers and set(readers) == {threading.get_ident()}


def test_leader_hands_a_follower_its_response_and_the_lead(ws):
    """A (slow call) leads; B's response, queued behind it, is read by A and handed to B, or B
    reads it after A's own has come; both get their own answers."""
    slow_read_action(ws, {1: 0.3})
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        out: dict[str, object] = {}
        a = threading.Thread(target=lambda: out.setdefault("a", read_action(client, 1)))
        a.start()
        assert wait_for(lambda: client.router._leader, timeout=1.0)
        t0 = time.monotonic()
        b = read_action(client, 2)
        a.join(5.0)
        assert b.handle.identifier == 2 and out["a"].handle.identifier == 1
        assert time.monotonic() - t0 < 1.0


def test_follower_takes_the_lead_when_the_leader_times_out(ws):
    slow_read_action(ws, {1: 0.4, 2: 0.2})
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        errors: list[BaseException] = []

        def leader() -> None:
            try:
                read_action(client, 1, timeout=0.1)
            except KortexTimeoutError as exc:
                errors.append(exc)

        a = threading.Thread(target=leader)
        a.start()
        assert wait_for(lambda: client.router._leader, timeout=1.0)
        readers = record_readers(client)
        b = read_action(client, 2, timeout=3.0)  # follower first, the reader once A has given up
        a.join(5.0)
        assert len(errors) == 1 and b.handle.identifier == 2
        assert threading.get_ident() in readers
        assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE


def subscribe(client, got: list[int], event: threading.Event) -> None:
    handle = client.router.call(ACTION_TOPIC, Common_pb2.NotificationOptions(),
                                response_type=Common_pb2.NotificationHandle).identifier

    def on_action(payload: bytes) -> None:
        got.append(Base_pb2.ActionNotification.FromString(payload).action_event)
        event.set()

    client.router.subscribe(ACTION_TOPIC >> 16, handle, on_action)


def test_notification_read_by_a_leading_caller(ws):
    """A notification that arrives while a caller waits is read by that caller and dispatched."""
    orig = ws.table.handlers[READ_ACTION]

    def publish_then_answer(conn, msg):
        ws.publish_action(Base_pb2.ACTION_START)
        return orig(conn, msg)

    ws.table.handlers[READ_ACTION] = publish_then_answer
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        got: list[int] = []
        event = threading.Event()
        subscribe(client, got, event)
        readers = record_readers(client)
        read_action(client, 5)
        assert event.wait(2.0) and got == [Base_pb2.ACTION_START]
        assert set(readers) == {threading.get_ident()}


def test_idle_reader_waits_for_quiet_and_pump_dispatches(ws, monkeypatch):
    """Right after a call the idle reader stays away from the socket (IDLE_GRACE_S); pump() reads
    what has arrived meanwhile. Once it is quiet, the idle reader delivers by itself."""
    monkeypatch.setattr(router_module, "IDLE_GRACE_S", 0.5)  # before the router exists: no race
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        got: list[int] = []
        event = threading.Event()
        subscribe(client, got, event)
        assert ws.publish_action(Base_pb2.ACTION_START) == 1
        assert not event.wait(0.1)  # within the grace nobody reads
        client.router.pump()
        assert event.wait(1.0) and got == [Base_pb2.ACTION_START]
        event.clear()
        time.sleep(0.6)  # quiet for longer than the grace: the idle reader watches the socket
        assert ws.publish_action(Base_pb2.ACTION_END) == 1
        assert event.wait(1.0) and got == [Base_pb2.ACTION_START, Base_pb2.ACTION_END]


def test_idle_reader_backs_off_while_calls_come_often(ws):
    """Calls a little further apart than the idle grace: their responses wake the idle reader's
    watch only the first few times (its grace doubles each time, up to IDLE_GRACE_MAX_S), and a
    notification after the calls have stopped is still delivered by the idle reader, unpumped."""
    gap_s = 2.5 * router_module.IDLE_GRACE_S
    assert gap_s < router_module.IDLE_GRACE_MAX_S / 2  # room for the host to be slow
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        got: list[int] = []
        event = threading.Event()
        subscribe(client, got, event)
        woken: list[bool] = []
        transport = client.router.transport
        watch = transport.wait_readable

        def recording(timeout: float) -> bool:
            ready = watch(timeout)
            if threading.current_thread().name == "kortex-tcp-rx" and ready:
                woken.append(bool(client.router._callers))
            return ready

        transport.wait_readable = recording
        time.sleep(0.05)  # the idle reader is watching
        for _ in range(60):
            assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
            time.sleep(gap_s)
        assert len(woken) <= 8, f"the idle reader's watch was woken {len(woken)} times by 60 calls' responses"
        time.sleep(0.1)  # quiet: it watches again
        assert ws.publish_action(Base_pb2.ACTION_END) == 1
        assert event.wait(1.0) and got == [Base_pb2.ACTION_END]


def record_idle_waits(client) -> list[float]:
    """Wrap the transport's wait_closed to record how long the idle reader waits each time it
    looks whether the calls have stopped."""
    waits: list[float] = []
    transport = client.router.transport
    wait_closed = transport.wait_closed

    def recording(timeout: float) -> bool:
        if threading.current_thread().name == f"kortex-{transport.kind}-rx":
            waits.append(timeout)
        return wait_closed(timeout)

    transport.wait_closed = recording
    return waits


def test_idle_reader_looks_less_often_while_calls_run_back_to_back(ws):
    """Calls back to back for 0.4 s: the idle reader, which looks each time whether the calls have
    stopped, looks less often each time it finds they have not (up to every IDLE_GRACE_MAX_S), so
    it wakes some 20 times, not every few milliseconds; once the calls stop it watches again and
    delivers a notification unpumped."""
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        got: list[int] = []
        event = threading.Event()
        subscribe(client, got, event)
        looks = record_idle_waits(client)
        end = time.monotonic() + 0.4
        while time.monotonic() < end:
            assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
        n = len(looks)
        assert n <= 40, f"the idle reader woke {n} times in 0.4 s of calls"
        assert max(looks) <= router_module.IDLE_GRACE_MAX_S + 1e-9
        time.sleep(3 * router_module.IDLE_GRACE_MAX_S)  # quiet: it watches again
        assert ws.publish_action(Base_pb2.ACTION_END) == 1
        assert event.wait(1.0) and got == [Base_pb2.ACTION_END]


def test_idle_reader_watches_again_soon_after_a_lone_call(ws):
    """A lone call after a quiet second does not make the idle reader look less often: before
    it watches the socket again it waits a few graces in all (the call's response may wake its
    watch, and the call may still be ending when it looks), not the IDLE_GRACE_MAX_S it grows
    to while calls keep coming."""
    with ws.login("tcp", keepalive_interval=3600.0) as client:
        waits = record_idle_waits(client)
        time.sleep(1.2)  # a watch of a quiet second: the grace is back to IDLE_GRACE_S
        before = len(waits)
        assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
        time.sleep(0.1)
        after = waits[before:]
        assert sum(after) <= 5 * router_module.IDLE_GRACE_S, after


@pytest.mark.parametrize("kind", KINDS)
def test_spin_wait_round_trips_and_gives_up(ws, kind):
    """With a spin budget, fast answers come back; a slow one (beyond the budget) still does."""
    with ws.login(kind, keepalive_interval=3600.0) as client:
        client.router.spin_s = 0.0005
        for _ in range(20):
            assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
        slow_read_action(ws, {7: 0.05})
        assert read_action(client, 7).handle.identifier == 7


@pytest.mark.parametrize("kind", KINDS)
def test_spin_wait_yields_the_cpu_between_polls(ws, kind, monkeypatch):
    """While it spins, the caller gives the CPU to any thread waiting for it between polls (the
    server's thread, woken on this CPU, would otherwise wait for the spin to end), and still
    gets its answer."""
    from neucf_hw.kortex import transport as transport_module

    yields: list[int] = []
    caller = threading.get_ident()
    real_yield = transport_module._yield_cpu

    def counting() -> None:
        if threading.get_ident() == caller:
            yields.append(1)
        real_yield()

    monkeypatch.setattr(transport_module, "_yield_cpu", counting)
    with ws.login(kind, keepalive_interval=3600.0) as client:
        client.router.spin_s = 0.02
        slow_read_action(ws, {7: 0.05})  # slower than the spin: it polls for the whole budget
        assert read_action(client, 7).handle.identifier == 7
        assert len(yields) >= 10, f"{len(yields)} yields in a 20 ms spin"
        client.router.spin_s = 0.0
        yields.clear()
        assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
        assert not yields  # no spin budget: the caller sleeps in the read
