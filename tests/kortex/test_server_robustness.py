"""Bad input over real sockets: the server neither crashes, hangs nor misreads, and keeps serving.

Each case sends something malformed from a raw socket, checks the server's answer (an error
response with the arm's codes, or silence when there is nothing to answer), and then checks that
a valid request is still served on the same connection where the stream allows it, and on a
fresh one.
"""
from __future__ import annotations

import socket
import struct
import time
import tracemalloc

import pytest

from neucf_hw.kortex import codec, framing
from neucf_hw.kortex.framing import MAGIC, MAX_FRAME_LENGTH, TcpFrameReader, encode_tcp
from neucf_hw.kortex.header import FrameType, HeaderFields
from neucf_hw.pb import Base_pb2, Errors_pb2, Frame_pb2, Session_pb2
from wire_server import ARM_STATE, CREATE_SESSION, GET_ARM_STATE, KEEP_ALIVE, RawTcp, WireServer, wait_for

pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")


@pytest.fixture
def ws():
    with WireServer() as server:
        yield server


def assert_served(raw: RawTcp, sid: int, message_id: int) -> None:
    """A valid GetArmState on ``raw`` gets its own, correct answer."""
    reply = raw.call(GET_ARM_STATE, sid, message_id)
    h = reply.header
    assert (h.frame_type, h.message_id, h.uid, h.error_code) == (FrameType.RESPONSE, message_id, GET_ARM_STATE, 0)
    assert Base_pb2.ArmStateInformation.FromString(reply.payload) == ARM_STATE


def assert_fresh_connection_served(ws: WireServer) -> None:
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login(message_id=900)
        assert_served(raw, sid, 901)


def frame_with_header(payload: bytes = b"", **fields) -> bytes:
    """A Frame with arbitrary header fields (not validated by our encoder beyond bit widths)."""
    fields.setdefault("payload_length", len(payload))
    fi, mi, si, pi = HeaderFields(**fields).encode()
    f = Frame_pb2.Frame()
    f.header.frame_info, f.header.message_info, f.header.service_info, f.header.payload_info = fi, mi, si, pi
    if payload:
        f.payload = payload
    return f.SerializeToString()


def raw_frame(frame_info: int, message_info: int, service_info: int, payload_info: int, payload: bytes = b"") -> bytes:
    f = Frame_pb2.Frame()
    f.header.frame_info, f.header.message_info, f.header.service_info, f.header.payload_info = (
        frame_info, message_info, service_info, payload_info)
    if payload:
        f.payload = payload
    return f.SerializeToString()


# ------------------------------------------------------------------ framing
def test_wrong_magic_is_skipped_not_served(ws):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        frame = codec.request(GET_ARM_STATE, sid, 50)
        for bad_magic in (b"\x07xEtRoX\x07", b"\x00" * 8, MAGIC[::-1], MAGIC[:-1] + b"\x08"):
            raw.send(bad_magic + struct.pack(">I", len(frame)) + frame)
        raw.expect_silence(0.2)
        assert ws.server.stats["garbage_bytes"] > 0
        assert_served(raw, sid, 51)
        assert [h.message_id for _, h in ws.received if h.uid == GET_ARM_STATE] == [51]


@pytest.mark.parametrize("length", [MAX_FRAME_LENGTH + 1, 0x7FFFFFFF, 0xFFFFFFFF])
def test_oversize_length_rejected_at_once(ws, length):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        # if the server tried to read `length` bytes, the valid request would be swallowed as payload
        raw.send(MAGIC + struct.pack(">I", length) + encode_tcp(codec.request(GET_ARM_STATE, sid, 2)))
        reply = raw.recv_message(timeout=2.0)
        assert (reply.header.message_id, reply.header.error_code) == (2, 0)
        assert_served(raw, sid, 3)


@pytest.mark.parametrize("length", [MAX_FRAME_LENGTH + 1, 0xFFFFFFFF])
def test_reader_does_not_allocate_announced_length(length):
    reader = TcpFrameReader()
    tracemalloc.start()
    try:
        reader.feed(MAGIC + struct.pack(">I", length) + b"\x00" * 100)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 1024, peak
    assert [p.kind for p in reader.take_problems()][0] == "oversize"


def test_length_at_limit_is_waited_for_not_rejected():
    reader = TcpFrameReader()
    assert reader.feed(MAGIC + struct.pack(">I", MAX_FRAME_LENGTH) + b"\x01" * 10) == []
    assert reader.problems == [] and reader.pending == framing.PREFIX_LENGTH + 10


def test_reader_resyncs_when_a_false_magic_overlaps_the_real_one():
    """Garbage ending in the magic minus its last byte: the real magic's first byte completes a
    false magic whose 'length' is the real magic's bytes 1-4. The real frame must survive."""
    good = codec.request(KEEP_ALIVE, 1, 3)
    reader = TcpFrameReader()
    assert reader.feed(b"junk" + MAGIC[:-1] + encode_tcp(good)) == [good]


def test_empty_frame_is_skipped(ws):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        raw.send(MAGIC + b"\x00\x00\x00\x00")
        raw.expect_silence(0.1)
        assert_served(raw, sid, 2)


def test_truncated_frame_then_valid_frames(ws):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        eaten = codec.request(GET_ARM_STATE, sid, 10)
        # announces 100 bytes, sends 20 zero bytes: the next 80 bytes are taken as its body
        raw.send(MAGIC + struct.pack(">I", 100) + b"\x00" * 20 + encode_tcp(eaten) + b"\x00" * 80)
        raw.expect_silence(0.2)  # the zero-filled body is not a Frame: dropped, not misread
        assert ws.server.stats["bad_frames"] >= 1
        assert_served(raw, sid, 11)
        assert [h.message_id for _, h in ws.received if h.uid == GET_ARM_STATE] == [11]


@pytest.mark.parametrize("cut", [3, framing.PREFIX_LENGTH, framing.PREFIX_LENGTH + 5, -1])
def test_socket_closed_mid_frame(ws, cut):
    raw = RawTcp(ws.tcp_port)
    sid = raw.login()
    data = encode_tcp(codec.request(GET_ARM_STATE, sid, 2))
    raw.send(data[:cut])
    raw.close()
    assert wait_for(lambda: not ws.server.connections() and not ws.sessions.sessions())
    assert not any(h.message_id == 2 and h.uid == GET_ARM_STATE for _, h in ws.received)
    assert_fresh_connection_served(ws)


def test_peer_resets_while_server_answers(ws):
    raw = RawTcp(ws.tcp_port)
    sid = raw.login()
    raw.send(b"".join(encode_tcp(codec.request(GET_ARM_STATE, sid, i)) for i in range(2, 2000)))
    raw.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # RST on close
    raw.close()
    assert wait_for(lambda: not ws.server.connections(), timeout=5.0)
    assert_fresh_connection_served(ws)


def test_byte_by_byte_frame_is_served(ws):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        for b in encode_tcp(codec.request(GET_ARM_STATE, sid, 7)):
            raw.send(bytes([b]))
        assert raw.recv_message().header.message_id == 7


def test_large_valid_frame(ws):
    with RawTcp(ws.tcp_port) as raw:
        info = Session_pb2.CreateSessionInfo(username="x" * (2 << 20), password="admin")
        reply = raw.call(CREATE_SESSION, 0, 5, info.SerializeToString())
        assert reply.header.error_sub_code == Errors_pb2.USER_NOT_FOUND
        sid = raw.login(message_id=6)
        assert_served(raw, sid, 7)


# ------------------------------------------------------------ frame content
@pytest.mark.parametrize("body", [
    b"\xff" * 20,                                   # not protobuf
    b"\x07xEtRoK\x07",                              # the magic as a body
    Frame_pb2.Frame(payload=b"abc").SerializeToString(),  # no header
    b"\x08\x01",                                    # field 1 with the wrong wire type
    raw_frame(0x11000000, 0x00010002, 0x10020006, 9, b"abc"),   # announces 9 payload bytes, carries 3
    raw_frame(0x11000000, 0x00010002, 0x10020006, 0, b"abc"),   # announces 0, carries 3
    codec.request(GET_ARM_STATE, 1, 2)[:-1],        # a Frame cut by one byte
], ids=["ff", "magic", "no-header", "wire-type", "len-over", "len-under", "cut"])
def test_garbage_protobuf_is_dropped(ws, body):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        bad_before = ws.server.stats["bad_frames"]
        raw.send_frame(body)
        raw.expect_silence(0.15)
        assert ws.server.stats["bad_frames"] == bad_before + 1
        assert_served(raw, sid, 3)
        assert [h.message_id for _, h in ws.received if h.uid == GET_ARM_STATE] == [3]


@pytest.mark.parametrize("frame_type", [FrameType.RESERVED, FrameType.RAW, FrameType.PING, FrameType.PONG, 4, 6, 15])
def test_unsupported_frame_types(ws, frame_type):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        raw.send_frame(frame_with_header(frame_type=frame_type, session_id=sid, message_id=33, service_id=2,
                                         function_id=GET_ARM_STATE & 0xFFFF))
        reply = raw.recv_message()
        h = reply.header
        assert (h.frame_type, h.message_id, h.error_sub_code) == (FrameType.RESPONSE, 33, Errors_pb2.UNSUPPORTED_FRAME_TYPE)
        assert Frame_pb2.Error.FromString(reply.payload).error_sub_code == Errors_pb2.UNSUPPORTED_FRAME_TYPE
        assert_served(raw, sid, 34)
        assert not any(h.message_id == 33 for _, h in ws.received)  # never reached a handler


def test_ping_without_session_is_answered(ws):
    with RawTcp(ws.tcp_port) as raw:
        raw.send_frame(frame_with_header(frame_type=FrameType.PING, message_id=9))
        assert raw.recv_message().header.error_sub_code == Errors_pb2.UNSUPPORTED_FRAME_TYPE


@pytest.mark.parametrize("frame_type", [FrameType.RESPONSE, FrameType.NOTIFICATION])
def test_response_and_notification_frames_from_client_are_ignored(ws, frame_type):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        raw.send_frame(frame_with_header(frame_type=frame_type, session_id=sid, message_id=20, service_id=2,
                                         function_id=GET_ARM_STATE & 0xFFFF))
        raw.expect_silence(0.15)
        assert_served(raw, sid, 21)


@pytest.mark.parametrize("version", [0, 2, 15])
@pytest.mark.parametrize("frame_type", [FrameType.REQUEST, FrameType.PING])
def test_header_version_mismatch(ws, version, frame_type):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        raw.send_frame(frame_with_header(header_version=version, frame_type=frame_type, session_id=sid,
                                         message_id=40, service_id=2, function_id=GET_ARM_STATE & 0xFFFF))
        reply = raw.recv_message()
        assert (reply.header.message_id, reply.header.error_sub_code) == (40, Errors_pb2.INCOMPATIBLE_HEADER_VERSION)
        assert reply.header.header_version == 1
        assert_served(raw, sid, 41)


@pytest.mark.parametrize("service_id,function_id,sub", [
    (0, 0, Errors_pb2.UNSUPPORTED_SERVICE),
    (0xFFF, 0xFFFF, Errors_pb2.UNSUPPORTED_SERVICE),
    (1, 0, Errors_pb2.UNSUPPORTED_METHOD),
    (1, 0xFFFF, Errors_pb2.UNSUPPORTED_METHOD),
    (2, 0xFFFF, Errors_pb2.UNSUPPORTED_METHOD),
    (3, 1, Errors_pb2.UNIMPLEMENTED),  # BaseCyclic.Refresh: real, not served here
])
def test_unknown_ids(ws, service_id, function_id, sub):
    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        raw.send_frame(frame_with_header(session_id=sid, message_id=60, service_id=service_id,
                                         function_id=function_id, device_id=255))
        reply = raw.recv_message()
        h = reply.header
        assert (h.message_id, h.service_id, h.function_id, h.device_id) == (60, service_id, function_id, 255)
        assert (h.error_code, h.error_sub_code) == (Errors_pb2.ERROR_PROTOCOL_SERVER, sub)
        assert_served(raw, sid, 61)


def test_handler_payload_garbage_keeps_session(ws):
    from wire_server import READ_ACTION

    with RawTcp(ws.tcp_port) as raw:
        sid = raw.login()
        reply = raw.call(READ_ACTION, sid, 70, b"\xff\xff\xff")
        assert reply.header.error_sub_code == Errors_pb2.PAYLOAD_DECODING_ERR
        assert_served(raw, sid, 71)


def test_many_bad_connections_at_once(ws):
    socks = []
    for i in range(40):
        s = socket.create_connection(("127.0.0.1", ws.tcp_port), timeout=2.0)
        s.sendall(bytes(range(256)) * (i % 3) + MAGIC + struct.pack(">I", 1000 + i))  # left hanging
        socks.append(s)
    assert_fresh_connection_served(ws)
    for s in socks:
        s.close()
    assert wait_for(lambda: not ws.server.connections(), timeout=5.0)
    assert_fresh_connection_served(ws)


# ---------------------------------------------------------------------- UDP
def _udp(ws: WireServer) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    s.connect(("127.0.0.1", ws.udp_port))
    return s


def _udp_login(s: socket.socket) -> int:
    info = Session_pb2.CreateSessionInfo(username="admin", password="admin")
    s.send(codec.request(CREATE_SESSION, 0, 1, info))
    reply = codec.decode(s.recv(65535))
    assert reply.header.error_code == 0
    return reply.header.session_id


def test_udp_bad_datagrams(ws):
    s = _udp(ws)
    try:
        sid = _udp_login(s)
        frame = codec.request(GET_ARM_STATE, sid, 5)
        for bad in (b"", b"\xff" * 30, encode_tcp(frame), frame[:-2], frame + b"\xff"):
            s.send(bad)
        s.send(frame_with_header(frame_type=FrameType.PING, session_id=sid, message_id=6))
        reply = codec.decode(s.recv(65535))  # the bad datagrams got no answer; the PING did
        assert (reply.header.message_id, reply.header.error_sub_code) == (6, Errors_pb2.UNSUPPORTED_FRAME_TYPE)
        s.send(codec.request(GET_ARM_STATE, sid, 7))
        reply = codec.decode(s.recv(65535))
        assert (reply.header.message_id, reply.header.error_code) == (7, 0)
        assert Base_pb2.ArmStateInformation.FromString(reply.payload) == ARM_STATE
    finally:
        s.close()


def test_udp_large_datagram(ws):
    s = _udp(ws)
    try:
        info = Session_pb2.CreateSessionInfo(username="u" * 65000)
        s.send(codec.request(CREATE_SESSION, 0, 3, info))
        reply = codec.decode(s.recv(65535))
        assert (reply.header.message_id, reply.header.error_sub_code) == (3, Errors_pb2.USER_NOT_FOUND)
        assert _udp_login(s) != 0
    finally:
        s.close()


def test_server_threads_survive_everything(ws):
    """After a burst of mixed abuse on TCP and UDP, the accept and UDP threads are still alive."""
    for junk in (b"\x00" * 1000, MAGIC * 50, bytes(range(256)) * 10):
        with socket.create_connection(("127.0.0.1", ws.tcp_port), timeout=2.0) as s:
            s.sendall(junk)
    s = _udp(ws)
    for junk in (b"\x00" * 1000, MAGIC * 50):
        s.send(junk)
    s.close()
    time.sleep(0.05)
    assert all(t.is_alive() for t in ws.server._threads if t.name in ("kortex-accept", "kortex-udp"))
    assert_fresh_connection_served(ws)
