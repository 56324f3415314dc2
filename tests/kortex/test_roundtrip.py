"""Round trips over real loopback TCP and UDP sockets: our client against the wire server.

The server side is ``wire_server.WireServer`` (Session service + a few test handlers on Base
UIDs); the client is TcpTransport/UdpTransport + Router + SessionManager.
"""
from __future__ import annotations

import threading
import time

import pytest

from kortex_emulator.sessions import WATCH_MAX_S
from neucf_hw.kortex.errors import KortexConnectionError, KortexServerError, KortexSessionError, KortexTimeoutError
from neucf_hw.kortex.header import FrameType
from neucf_hw.kortex.ids import RPCS_BY_UID, SERVICE_NAMES, uid
from neucf_hw.kortex.router import Router
from neucf_hw.kortex.transport import TcpTransport
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2, Session_pb2
from wire_server import (ACTION_TOPIC, ARM_STATE, CLOSE_SESSION, CREATE_SESSION, GET_ARM_STATE, KEEP_ALIVE,
                         READ_ACTION, REBOOT, UNSUBSCRIBE, WireServer, wait_for)

KINDS = ["tcp", "udp"]
# an exception escaping any client or server thread fails the test
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")


@pytest.fixture
def ws():
    with WireServer() as server:
        yield server


def requests_of(ws: WireServer, key: int, session_id: int | None = None):
    return [(t, h) for t, h in ws.received if h.uid == key and (session_id is None or h.session_id == session_id)]


# ------------------------------------------------------------------ sessions
@pytest.mark.parametrize("kind", KINDS)
def test_session_create_use_close(ws, kind):
    client = ws.login(kind)
    sid = client.router.session_id
    assert sid != 0 and ws.sessions.get(sid) is not None
    state = client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation)
    assert state == ARM_STATE
    client.close()
    assert ws.sessions.get(sid) is None
    # the CreateSession request went out with session 0; every later request carries the new id
    headers = [h for _, h in ws.received]
    assert headers[0].uid == CREATE_SESSION and headers[0].session_id == 0
    assert [h.uid for h in headers[1:]][-1] == CLOSE_SESSION
    assert all(h.session_id == sid for h in headers[1:]), [(hex(h.uid), h.session_id) for h in headers]


@pytest.mark.parametrize("kind", KINDS)
def test_keepalive_after_150ms_of_silence(ws, kind):
    with ws.login(kind) as client:
        sid = client.router.session_id
        time.sleep(0.05)
        client.router.call(GET_ARM_STATE)  # traffic postpones the first keep-alive
        t_call = time.monotonic()
        assert wait_for(lambda: client.session.keepalives_sent >= 3, timeout=2.0)
        times = [t for t, _ in requests_of(ws, KEEP_ALIVE, sid)]
        assert len(times) >= 3
        # first keep-alive ~150 ms after the last request, then one every ~150 ms
        assert 0.13 <= times[0] - t_call <= 0.40, times[0] - t_call
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert all(0.13 <= g <= 0.40 for g in gaps), gaps


def test_no_keepalive_while_busy(ws):
    with ws.login("tcp") as client:
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            client.router.call(GET_ARM_STATE)
            time.sleep(0.02)
        assert requests_of(ws, KEEP_ALIVE) == []


@pytest.mark.parametrize("user,password,sub", [("admin", "wrong", Errors_pb2.INVALID_PASSWORD),
                                               ("nobody", "admin", Errors_pb2.USER_NOT_FOUND)])
@pytest.mark.parametrize("kind", KINDS)
def test_wrong_credentials_refused(ws, kind, user, password, sub):
    client = ws.connect(kind)
    try:
        with pytest.raises(KortexSessionError) as info:
            client.session.create(user, password)
        assert info.value.sub_code == sub
        assert info.value.error_code == Errors_pb2.ERROR_PROTOCOL_SERVER
        assert not client.session.active and ws.sessions.sessions() == []
        # still refused afterwards: nothing was opened
        with pytest.raises(KortexServerError) as info2:
            client.router.call(GET_ARM_STATE)
        assert info2.value.sub_code == Errors_pb2.INVALID_SESSION
        # and the right password works on the same connection
        client.session.create("admin", "admin") if user == "admin" else client.session.create("operator", "secret")
        assert client.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
    finally:
        client.close()


def test_several_sessions_have_distinct_ids(ws):
    clients = [ws.login("tcp") for _ in range(4)] + [ws.login("udp") for _ in range(2)]
    try:
        ids = [c.router.session_id for c in clients]
        assert len(set(ids)) == len(ids) and 0 not in ids
        assert sorted(s.id for s in ws.sessions.sessions()) == sorted(ids)
        for c in clients:
            c.router.call(KEEP_ALIVE)
        # each connection's requests carried its own session id
        for c in clients:
            sid = c.router.session_id
            assert requests_of(ws, KEEP_ALIVE, sid)
        clients[0].close()
        assert ws.sessions.get(ids[0]) is None and all(ws.sessions.get(i) for i in ids[1:])
    finally:
        for c in clients[1:]:
            c.close()


def test_connection_loss_closes_session(ws):
    client = ws.login("tcp")
    sid = client.router.session_id
    client.session._stop.set()
    client.router.close()  # no CloseSession: the server sees the socket close
    assert wait_for(lambda: ws.sessions.get(sid) is None)


def test_session_inactivity_timeout(ws):
    # no keep-alives (interval far beyond the test) and a 300 ms session timeout
    client = ws.login("tcp", keepalive_interval=3600.0, session_inactivity_timeout_ms=300,
                      connection_inactivity_timeout_ms=100)
    try:
        sid = client.router.session_id
        session = ws.sessions.get(sid)
        now = time.monotonic()
        ws.sessions.check(now + 0.05)
        assert ws.sessions.get(sid) is session and ws.connection_timeouts == []
        ws.sessions.check(now + 0.2)  # connection watchdog fires once, session stays
        ws.sessions.check(now + 0.25)
        assert ws.connection_timeouts == [sid] and ws.sessions.get(sid) is session
        ws.sessions.check(now + 0.5)
        assert ws.sessions.get(sid) is None
        with pytest.raises(KortexServerError) as info:
            client.router.call(GET_ARM_STATE)
        assert info.value.sub_code == Errors_pb2.INVALID_SESSION
        assert "inactive" in info.value.message
    finally:
        client.close()


def test_session_timeout_by_watchdog_thread_and_keepalive_prevents_it(ws):
    ws.sessions.start_watchdog(0.01)
    idle = ws.login("tcp", keepalive_interval=3600.0, session_inactivity_timeout_ms=500)
    alive = ws.login("tcp", session_inactivity_timeout_ms=500)
    try:
        assert wait_for(lambda: ws.sessions.get(idle.router.session_id) is None, timeout=3.0)
        time.sleep(0.6)
        assert ws.sessions.get(alive.router.session_id) is not None
        assert alive.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE
    finally:
        idle.close()
        alive.close()


def test_watchdog_sleeps_until_a_deadline_and_wakes_for_a_sooner_one(ws):
    """The watchdog thread does not poll: with one busy session (2 s timeouts) it looks a few times
    a second at most; a new session with a short connection timeout, and a silent session
    alive again after its watchdog fired, are still caught within a fraction of WATCH_MAX_S."""
    checks: list[float] = []
    check = ws.sessions.check
    ws.sessions.check = lambda now=None: (checks.append(time.monotonic()), check(now))[1]
    ws.sessions.start_watchdog(0.01)
    busy = ws.login("tcp", connection_inactivity_timeout_ms=2000)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            busy.router.call(GET_ARM_STATE)
            time.sleep(0.002)
        assert len(checks) <= 3, f"{len(checks)} checks in 0.5 s: the watchdog polls"
        late = 0.7 * WATCH_MAX_S  # well before the watchdog's own next look
        with ws.login("tcp", keepalive_interval=3600.0, connection_inactivity_timeout_ms=100) as quiet:
            sid, t1 = quiet.router.session_id, time.monotonic()
            assert wait_for(lambda: sid in ws.connection_timeouts, timeout=3.0)
            assert time.monotonic() - t1 < 0.1 + late
            quiet.router.call(GET_ARM_STATE)  # alive again: its connection deadline is back
            t2 = time.monotonic()
            assert wait_for(lambda: ws.connection_timeouts.count(sid) == 2, timeout=3.0)
            assert time.monotonic() - t2 < 0.1 + late
    finally:
        busy.close()


# ----------------------------------------------------------- error responses
def _raises(router: Router, key: int, payload=None) -> KortexServerError:
    with pytest.raises(KortexServerError) as info:
        router.call(key, payload)
    return info.value


def test_unknown_ids_and_unserved_rpcs(ws):
    with ws.login("tcp") as client:
        r = client.router
        unknown_fn = (2 << 16) | 999
        assert unknown_fn not in RPCS_BY_UID
        err = _raises(r, unknown_fn)
        assert (err.error_code, err.sub_code) == (Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.UNSUPPORTED_METHOD)
        assert "function 999" in str(err)
        unknown_service = (77 << 16) | 1
        assert 77 not in SERVICE_NAMES
        assert _raises(r, unknown_service).sub_code == Errors_pb2.UNSUPPORTED_SERVICE
        unserved = uid("Base.GetProductConfiguration")
        err = _raises(r, unserved)
        assert err.sub_code == Errors_pb2.UNIMPLEMENTED and "GetProductConfiguration" in str(err)
        err = _raises(r, REBOOT)
        assert (err.error_code, err.sub_code) == (Errors_pb2.ERROR_INTERNAL, Errors_pb2.METHOD_FAILED)
        # the session survives all of these
        assert r.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation) == ARM_STATE


@pytest.mark.parametrize("kind", KINDS)
def test_garbage_payload_to_create_session(ws, kind):
    client = ws.connect(kind)
    try:
        err = _raises(client.router, CREATE_SESSION, b"\xff\xff\xff\xff")
        assert err.sub_code == Errors_pb2.PAYLOAD_DECODING_ERR
        assert "CreateSessionInfo" in err.message
        assert ws.sessions.sessions() == []
    finally:
        client.close()


@pytest.mark.parametrize("kind", KINDS)
def test_request_without_session(ws, kind):
    client = ws.connect(kind)
    try:
        for key in (GET_ARM_STATE, KEEP_ALIVE, (77 << 16) | 1):
            err = _raises(client.router, key)
            assert (err.error_code, err.sub_code) == (Errors_pb2.ERROR_PROTOCOL_SERVER, Errors_pb2.INVALID_SESSION)
        assert client.router.session_id == 0
    finally:
        client.close()


def test_error_response_keeps_session_id_and_message_id(ws):
    with ws.login("tcp") as client:
        sid = client.router.session_id
        _raises(client.router, (2 << 16) | 999)
        assert client.router.session_id == sid  # the error response carried the session id


# -------------------------------------------------------------- notifications
@pytest.mark.parametrize("kind", KINDS)
def test_notification_reaches_callback(ws, kind):
    with ws.login(kind) as client:
        got: list[int] = []
        done = threading.Event()

        def on_action(payload: bytes) -> None:
            got.append(Base_pb2.ActionNotification.FromString(payload).action_event)
            if got[-1] == Base_pb2.ACTION_END:
                done.set()

        handle = client.router.call(ACTION_TOPIC, Common_pb2.NotificationOptions(),
                                    response_type=Common_pb2.NotificationHandle).identifier
        assert handle != 0
        client.router.subscribe(ACTION_TOPIC >> 16, handle, on_action)
        assert ws.publish_action(Base_pb2.ACTION_START) == 1
        assert ws.publish_action(Base_pb2.ACTION_END) == 1
        assert done.wait(2.0)
        assert got == [Base_pb2.ACTION_START, Base_pb2.ACTION_END]
        client.router.call(UNSUBSCRIBE, Common_pb2.NotificationHandle(identifier=handle))
        assert ws.publish_action() == 0


def test_notification_callback_may_call_and_only_subscriber_gets_it(ws):
    with ws.login("tcp") as a, ws.login("tcp") as b:
        results: list = []
        done = threading.Event()

        def on_action(payload: bytes) -> None:  # runs on the notify thread: calls are allowed
            results.append(a.router.call(GET_ARM_STATE, response_type=Base_pb2.ArmStateInformation))
            done.set()

        b_got: list[bytes] = []
        ha = a.router.call(ACTION_TOPIC, response_type=Common_pb2.NotificationHandle).identifier
        a.router.subscribe(2, ha, on_action)
        b.router.subscribe(2, ha, b_got.append)  # same handle, but b never subscribed on the server
        ws.publish_action()
        assert done.wait(2.0) and results == [ARM_STATE]
        time.sleep(0.05)
        assert b_got == []


# ------------------------------------------------------------------ concurrency
@pytest.mark.parametrize("kind", KINDS)
def test_concurrent_callers_get_their_own_responses(ws, kind):
    with ws.login(kind) as client:
        errors: list[str] = []
        n_threads, n_calls = 8, 60

        def worker(t: int) -> None:
            for i in range(n_calls):
                ident = t * 1000 + i
                req = Base_pb2.ActionHandle(identifier=ident, action_type=Base_pb2.REACH_JOINT_ANGLES)
                out = client.router.call(READ_ACTION, req, response_type=Base_pb2.Action, timeout=5.0)
                if out.name != f"action {ident}" or out.handle.identifier != ident:
                    errors.append(f"thread {t} call {i} got {out.name!r}")

        threads = [threading.Thread(target=worker, args=(t,)) for t in range(n_threads)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(30)
        assert not any(th.is_alive() for th in threads)
        assert errors == []
        ids = [h.message_id for _, h in requests_of(ws, READ_ACTION)]
        assert len(ids) == n_threads * n_calls and len(set(ids)) == len(ids)


@pytest.mark.parametrize("kind", KINDS)
def test_message_ids_wrap_at_65536(ws, kind):
    with ws.login(kind, keepalive_interval=3600.0) as client:
        r = client.router
        with r._lock:
            r._next_id = 65530
        for i in range(10):
            req = Base_pb2.ActionHandle(identifier=i)
            assert r.call(READ_ACTION, req, response_type=Base_pb2.Action).handle.identifier == i
        ids = [h.message_id for _, h in requests_of(ws, READ_ACTION)]
        assert ids == [65531, 65532, 65533, 65534, 65535, 0, 1, 2, 3, 4]


def test_message_id_allocation_skips_pending_ids():
    class Silent(TcpTransport):  # never connected; only the id allocator is exercised
        def __init__(self) -> None:
            from neucf_hw.kortex.transport import Transport
            Transport.__init__(self)

        def start(self) -> None:
            pass

    r = Router(Silent())
    r._pending = {65535: None, 0: None, 1: None}  # type: ignore[dict-item]
    r._next_id = 65534
    with r._lock:
        assert r._allocate_id() == 2
    r._pending = {i: None for i in range(65536)}  # type: ignore[misc]
    with pytest.raises(KortexConnectionError, match="outstanding"):
        with r._lock:
            r._allocate_id()


def test_late_response_after_timeout_is_dropped(ws):
    """A timed-out call frees its id; the late answer must not be taken by the next call."""
    with ws.login("tcp") as client:
        r = client.router
        orig = ws.table.handlers[READ_ACTION]

        def slow(conn, msg):
            if msg.parse(Base_pb2.ActionHandle).identifier == 1:
                time.sleep(0.3)
            return orig(conn, msg)

        ws.table.handlers[READ_ACTION] = slow
        with pytest.raises(KortexTimeoutError):
            r.call(READ_ACTION, Base_pb2.ActionHandle(identifier=1), timeout=0.1)
        out = r.call(READ_ACTION, Base_pb2.ActionHandle(identifier=2), response_type=Base_pb2.Action, timeout=2.0)
        assert out.handle.identifier == 2


def test_server_stop_fails_pending_calls(ws):
    client = ws.login("tcp", keepalive_interval=3600.0)
    lost = threading.Event()
    client.router.on_connection_lost = lambda exc: lost.set()
    ws.server.stop()
    assert lost.wait(2.0)
    with pytest.raises(KortexConnectionError):
        client.router.call(GET_ARM_STATE, timeout=1.0)
    client.close()


def test_frame_types_of_responses(ws):
    """Responses are RESPONSE frames echoing service and function ids (seen from a raw socket)."""
    from wire_server import RawTcp

    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login(message_id=77)
        reply = raw.call(GET_ARM_STATE, sid, 78)
        h = reply.header
        assert (h.frame_type, h.session_id, h.message_id, h.uid) == (FrameType.RESPONSE, sid, 78, GET_ARM_STATE)
        assert Base_pb2.ArmStateInformation.FromString(reply.payload) == ARM_STATE
        info = Session_pb2.ConnectionList.FromString(raw.call(uid("Session.GetConnections"), sid, 79).payload)
        assert [c.connection_identifier for c in info.connection] == [sid]
