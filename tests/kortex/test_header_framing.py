"""Header bit fields, TCP framing and the frame codec, byte for byte."""
from __future__ import annotations

import pytest

from neucf_hw.kortex import codec, framing
from neucf_hw.kortex.errors import FrameError, KortexServerError
from neucf_hw.kortex.header import FrameType, HeaderFields, function_uid, split_uid
from neucf_hw.kortex.ids import describe_uid, uid

KEEPALIVE_TCP = bytes.fromhex(
    "07 78 45 74 52 6F 4B 07 00 00 00 11 0A 0F 0D 00 00 00 11 15 05 00 34 12 1D 03 00 01 10"
)


def test_keepalive_frame_matches_worked_bytes():
    frame = codec.request(uid("Session.KeepAlive"), session_id=0x1234, message_id=5)
    assert framing.encode_tcp(frame) == KEEPALIVE_TCP


def test_create_session_frame_matches_worked_header():
    from neucf_hw.pb import Session_pb2

    info = Session_pb2.CreateSessionInfo(username="admin", session_inactivity_timeout=60000,
                                         password="admin", connection_inactivity_timeout=2000)
    frame = codec.request(uid("Session.CreateSession"), 0, 1, info)
    assert len(frame) == 45
    msg = codec.decode(frame)
    assert msg.header.encode() == (0x11000000, 0x00000001, 0x10010001, 0x15)
    assert len(msg.payload) == 21


def test_header_round_trip_every_field():
    h = HeaderFields(frame_type=FrameType.RESPONSE, session_id=0xBEEF, message_id=0xFFFF, service_id=0xFFF,
                     function_id=0xABCD, payload_length=0xFFFFFF, device_id=0x7F, error_code=0xF,
                     error_sub_code=0xFFF)
    words = h.encode()
    assert HeaderFields.decode(*words) == h
    assert words[0] == 0x137FFFFF
    assert words[1] == 0xBEEFFFFF
    assert words[2] == 0x1FFFABCD


@pytest.mark.parametrize("field,value", [("session_id", 1 << 16), ("message_id", -1), ("service_id", 0x1000),
                                         ("error_sub_code", 0x1000), ("payload_length", 1 << 24),
                                         ("frame_type", 16), ("device_id", 256)])
def test_header_rejects_out_of_range(field, value):
    with pytest.raises(ValueError, match=field.split("_")[0]):
        HeaderFields(**{field: value}).encode()


def test_uid_helpers():
    assert function_uid(2, 0x73) == 0x20073 == uid("Base.GetMeasuredCartesianPose")
    assert split_uid(0x200EA) == (2, 234)
    assert "Base.ComputeInverseKinematics" in describe_uid(0x200EA)
    assert "function 999" in describe_uid((2 << 16) | 999)
    with pytest.raises(ValueError):
        uid("Base.NoSuchThing")


def test_reader_splits_and_joins_chunks():
    frames = [codec.request(0x10003, 1, i) for i in range(1, 6)]
    stream = b"".join(framing.encode_tcp(f) for f in frames)
    for chunk in (1, 3, 7, len(stream)):
        reader = framing.TcpFrameReader()
        out = []
        for i in range(0, len(stream), chunk):
            out += reader.feed(stream[i:i + chunk])
        assert out == frames
        assert reader.pending == 0 and not reader.problems


def test_reader_resynchronises_after_garbage():
    good = codec.request(0x10003, 1, 9)
    reader = framing.TcpFrameReader()
    out = reader.feed(b"\x00garbage\x07xEt" + framing.encode_tcp(good))
    assert out == [good]
    kinds = [p.kind for p in reader.take_problems()]
    assert kinds == ["garbage"]


def test_reader_rejects_oversize_without_allocating():
    reader = framing.TcpFrameReader()
    huge = framing.MAGIC + (framing.MAX_FRAME_LENGTH + 1).to_bytes(4, "big")
    good = codec.request(0x10003, 1, 2)
    out = reader.feed(huge + framing.encode_tcp(good))
    assert out == [good]
    assert [p.kind for p in reader.take_problems()] == ["oversize"]
    assert reader.pending == 0


def test_reader_truncated_frame_is_reported_on_close():
    reader = framing.TcpFrameReader()
    data = framing.encode_tcp(codec.request(0x10003, 1, 2))
    assert reader.feed(data[:-3]) == []
    reader.close()
    assert [p.kind for p in reader.take_problems()] == ["truncated"]


def test_decode_rejects_garbage_and_inconsistent_length():
    with pytest.raises(FrameError):
        codec.decode(b"\xff\xff\xff")
    with pytest.raises(FrameError, match="no header"):
        codec.decode(b"")
    frame = codec.request(0x20073, 1, 1, b"abc")
    bad = frame.replace(b"\x03\x00\x00\x00", b"\x09\x00\x00\x00")  # payload_info 3 -> 9
    with pytest.raises(FrameError, match="payload"):
        codec.decode(bad)


def test_error_response_carries_codes_in_header_and_payload():
    req = codec.decode(codec.request(0x200AF, 7, 42)).header
    frame = codec.error_response(req, 7, 1, 5, "not emulated")
    msg = codec.decode(frame)
    assert msg.header.frame_type == FrameType.RESPONSE
    assert (msg.header.error_code, msg.header.error_sub_code, msg.header.message_id) == (1, 5, 42)
    with pytest.raises(KortexServerError) as info:
        codec.raise_for_error(msg)
    err = info.value
    assert (err.error_code, err.sub_code, err.message) == (1, 5, "not emulated")
    assert err.sub_code_name == "UNSUPPORTED_METHOD" and "GetArmState" in str(err)


def test_notification_puts_handle_in_message_id():
    frame = codec.notification(2, 0x6A, session_id=3, handle_id=7, payload=b"\x08\x04")
    h = codec.decode(frame).header
    assert (h.frame_type, h.message_id, h.service_id, h.session_id) == (FrameType.NOTIFICATION, 7, 2, 3)
