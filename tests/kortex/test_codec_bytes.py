"""The hand-written Frame encoder and the frame reader's fast path, against the general paths.

``codec.frame_bytes`` writes the Frame message itself instead of going through protobuf; these
properties check it byte for byte against protobuf's own serialization (zero words left out,
the header always present, payload lengths that need a multi-byte varint), and that the fast
request/response builders equal the general ``encode`` of the same header.
"""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from neucf_hw.kortex import codec
from neucf_hw.kortex.errors import FrameError
from neucf_hw.kortex.framing import TcpFrameReader, encode_tcp
from neucf_hw.kortex.header import FrameType, HeaderFields
from neucf_hw.pb import Frame_pb2

WORDS = st.one_of(st.just(0), st.integers(1, 0xFF), st.integers(0, 2**32 - 1))
PAYLOADS = st.one_of(st.just(b""), st.binary(max_size=20), st.binary(min_size=120, max_size=400),
                     st.binary(min_size=16383, max_size=16390))
PROPS = settings(max_examples=300, deadline=None, derandomize=True, database=None)


def protobuf_frame(words: tuple[int, int, int, int], payload: bytes) -> bytes:
    frame = Frame_pb2.Frame()
    h = frame.header
    h.frame_info, h.message_info, h.service_info, h.payload_info = words
    if payload:
        frame.payload = payload
    return frame.SerializeToString()


@PROPS
@given(st.tuples(WORDS, WORDS, WORDS, WORDS), PAYLOADS)
def test_frame_bytes_equal_protobuf(words, payload):
    ours = codec.frame_bytes(*words, payload)
    assert ours == protobuf_frame(words, payload)
    parsed = Frame_pb2.Frame.FromString(ours)
    h = parsed.header
    assert (h.frame_info, h.message_info, h.service_info, h.payload_info) == words and parsed.payload == payload


@PROPS
@given(st.integers(0, 0x0FFFFFFF), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF), st.integers(0, 0xFF), PAYLOADS)
def test_request_equals_general_encode(uid, session_id, message_id, device_id, payload):
    header = HeaderFields(frame_type=FrameType.REQUEST, session_id=session_id, message_id=message_id,
                          service_id=uid >> 16, function_id=uid & 0xFFFF, device_id=device_id)
    assert codec.request(uid, session_id, message_id, payload, device_id) == codec.encode(header, payload)


@PROPS
@given(st.tuples(WORDS, WORDS, WORDS, WORDS), st.integers(0, 0xFFFF), st.integers(0, 15), st.integers(0, 0xFFF),
       PAYLOADS)
def test_response_equals_general_encode(words, session_id, error_code, sub_code, payload):
    req = HeaderFields.decode(*words)  # any request header a peer may send
    general = HeaderFields(frame_type=FrameType.RESPONSE, session_id=session_id, message_id=req.message_id,
                           service_id=req.service_id, function_id=req.function_id, device_id=req.device_id)
    assert codec.response(req, session_id, payload) == codec.encode(general, payload)
    err = codec.error_response(req, session_id, error_code, sub_code, "text")
    general_err = HeaderFields(frame_type=FrameType.RESPONSE, session_id=session_id, message_id=req.message_id,
                               service_id=req.service_id, function_id=req.function_id, device_id=req.device_id,
                               error_code=error_code, error_sub_code=sub_code)
    assert err == codec.encode(general_err, codec.error_payload(error_code, sub_code, "text"))


def test_out_of_range_request_still_names_the_field():
    import pytest

    with pytest.raises(ValueError, match="session id"):
        codec.request(0x20006, 1 << 16, 1)
    with pytest.raises(ValueError, match="service id"):
        codec.request(1 << 28, 1, 1)


@PROPS
@given(st.lists(PAYLOADS, min_size=1, max_size=5), st.lists(st.integers(1, 64), max_size=6))
def test_reader_fast_path_equals_byte_by_byte(payloads, cuts):
    """Whole frames sliced from one recv, a remainder buffered: the same frames as feeding one byte
    at a time (the buffered path)."""
    frames = [codec.request(0x20006, 3, i, p) for i, p in enumerate(payloads)]
    stream = b"".join(encode_tcp(f) for f in frames)
    pieces, pos = [], 0
    for cut in cuts:
        pieces.append(stream[pos:pos + cut * 7])
        pos += cut * 7
    pieces.append(stream[pos:])
    fast = TcpFrameReader()
    got = [f for piece in pieces for f in fast.feed(piece)]
    slow = TcpFrameReader()
    one_by_one = [f for i in range(len(stream)) for f in slow.feed(bytearray(stream[i:i + 1]))]
    assert got == one_by_one == frames
    assert all(type(f) is bytes for f in got)
    assert fast.pending == 0 and not fast.problems


@PROPS
@given(st.tuples(WORDS, WORDS, WORDS, WORDS), PAYLOADS)
def test_decode_fast_path_equals_protobuf_parse(words, payload):
    """Every frame our peers' encoder writes decodes as protobuf reads it, whichever path takes it."""
    data = protobuf_frame(words, payload)
    parsed = Frame_pb2.Frame.FromString(data)
    h = parsed.header
    expected = HeaderFields.decode(h.frame_info, h.message_info, h.service_info, h.payload_info)
    if expected.payload_length != len(payload):
        try:
            codec.decode(data)
        except FrameError:
            return
        raise AssertionError("a frame whose header disagrees with its payload length was accepted")
    msg = codec.decode(data)
    assert msg.header == expected and msg.payload == payload


@PROPS
@given(st.binary(min_size=1, max_size=60), st.integers(0, 40))
def test_decode_of_a_damaged_canonical_frame_matches_protobuf(tail, cut):
    """A canonical head followed by anything: the fast path either reads it exactly as protobuf
    does or leaves it to protobuf (which then parses it or raises FrameError)."""
    good = codec.response(HeaderFields(message_id=5, service_id=2, function_id=3), 7, b"p" * 30)
    data = good[:cut] + tail
    try:
        parsed = Frame_pb2.Frame.FromString(data)
    except Exception:
        parsed = None
    try:
        msg = codec.decode(data)
    except FrameError:
        msg = None
    if msg is not None:
        assert parsed is not None and parsed.payload == msg.payload
        h = parsed.header
        assert msg.header == HeaderFields.decode(h.frame_info, h.message_info, h.service_info, h.payload_info)
