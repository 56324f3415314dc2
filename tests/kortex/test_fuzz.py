"""Property-based tests: random and mutated byte streams against the TCP frame reader and the server.

Each hypothesis example is a batch of streams (to keep the run short); the counters at the end
check that at least 10,000 streams reached the reader and 10,000 reached the server. Settings are
derandomized, so every run explores the same examples.

Properties:
- reader: no exception; frames embedded between garbage that holds no complete magic are all
  recovered, in order, for any chunking of the stream; for any stream at all, the frames found
  do not depend on how the stream was chunked and are slices of it.
- server (TCP): no exception escapes a thread; the connection ends when the client half-closes
  (no hang); the replies are exactly one RESPONSE per decodable request frame in the stream, in
  order, echoing its message, service and function ids (nothing is misread or invented); and a
  valid request on a separate long-lived session is still served after each batch.
- server (UDP): the same, one stream per datagram.
"""
from __future__ import annotations

import logging
import random
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neucf_hw.kortex import codec
from neucf_hw.kortex.errors import FrameError
from neucf_hw.kortex.framing import MAGIC, MAX_FRAME_LENGTH, TcpFrameReader, encode_tcp
from neucf_hw.kortex.header import FrameType
from neucf_hw.kortex.ids import uid
from neucf_hw.pb import Frame_pb2, Session_pb2
from wire_server import (ACTION_TOPIC, CLOSE_SESSION, CREATE_SESSION, GET_ARM_STATE, KEEP_ALIVE, READ_ACTION, REBOOT,
                         UNSUBSCRIBE, RawTcp, WireServer)

pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")

READER_BATCH, READER_EXAMPLES = 20, 520
SERVER_BATCH, SERVER_EXAMPLES = 25, 420
UDP_BATCH, UDP_EXAMPLES = 12, 150
FUZZ = settings(deadline=None, derandomize=True, database=None, print_blob=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.large_base_example, HealthCheck.function_scoped_fixture])

# ------------------------------------------------------------------ strategies
UIDS = [CREATE_SESSION, KEEP_ALIVE, CLOSE_SESSION, GET_ARM_STATE, READ_ACTION, ACTION_TOPIC, UNSUBSCRIBE, REBOOT,
        uid("Session.GetConnections"), uid("BaseCyclic.Refresh"), (2 << 16) | 0xFFFF, (77 << 16) | 1, 0]
VALID_LOGIN = Session_pb2.CreateSessionInfo(username="admin", password="admin").SerializeToString()
U32 = st.integers(0, 2**32 - 1)
MAGIC_PIECES = st.sampled_from([MAGIC[:k] for k in range(1, 8)] + [MAGIC[k:] for k in range(1, 8)])


@st.composite
def frame_bodies(draw) -> bytes:
    """Serialized Frames: mostly well-formed requests, also odd headers and random words."""
    kind = draw(st.integers(0, 9))
    payload = draw(st.one_of(st.just(b""), st.just(VALID_LOGIN), st.binary(max_size=40)))
    if kind <= 5:
        return codec.request(draw(st.sampled_from(UIDS)), draw(st.integers(0, 0xFFFF)),
                             draw(st.integers(0, 0xFFFF)), payload, device_id=draw(st.integers(0, 3)))
    f = Frame_pb2.Frame()
    if kind <= 8:  # structured words with odd version / frame type / length
        fid = draw(st.sampled_from(UIDS))
        version = draw(st.sampled_from([1, 1, 0, 2, 15]))
        ftype = draw(st.sampled_from([FrameType.PING, FrameType.REQUEST, FrameType.RESPONSE, FrameType.NOTIFICATION,
                                      FrameType.RESERVED, FrameType.RAW, FrameType.PONG, 4, 6, 15]))
        length = len(payload) if draw(st.booleans()) else draw(st.integers(0, 0xFFFFFF))
        f.header.frame_info = version << 28 | ftype << 24 | draw(st.integers(0, 0xFFFF))
        f.header.message_info = draw(U32)
        f.header.service_info = draw(st.sampled_from([1, 2, 15])) << 28 | fid
        f.header.payload_info = draw(st.sampled_from([0, 0, 1, 0xFF])) << 24 | length
    else:  # four random words
        f.header.frame_info, f.header.message_info, f.header.service_info, f.header.payload_info = (
            draw(U32), draw(U32), draw(U32), draw(U32))
    if payload:
        f.payload = payload
    return f.SerializeToString()


def garbage_run(max_parts: int = 4) -> st.SearchStrategy[bytes]:
    """Bytes that hold no complete magic (pieces of it are welcome)."""
    part = st.one_of(st.binary(max_size=48), MAGIC_PIECES, st.sampled_from([b"\x00\x00\x00", b"\xff\xff\xff\xff"]))
    return st.lists(part, max_size=max_parts).map(b"".join).filter(lambda b: MAGIC not in b)


@st.composite
def clean_streams(draw) -> tuple[bytes, list[bytes]]:
    """garbage, frame, garbage, frame, ... (garbage without a complete magic); returns (stream, frames)."""
    frames = draw(st.lists(st.one_of(frame_bodies(), st.binary(min_size=1, max_size=64)), max_size=4))
    parts = [draw(garbage_run())]
    for f in frames:
        parts += [encode_tcp(f), draw(garbage_run())]
    return b"".join(parts), frames


MUTATIONS = ["flip", "set", "insert", "delete", "truncate", "dup", "length", "magic"]
ODD_LENGTHS = [0, 1, 255, MAX_FRAME_LENGTH, MAX_FRAME_LENGTH + 1, 2**32 - 1]
Op = tuple[str, int, int]


def apply_ops(data: bytes, ops: list[Op]) -> bytes:
    """Edit ``data``: bit flips, byte sets, insertions, deletions, cuts, repeats, length words, magic pieces."""
    buf = bytearray(data)
    for op, pos, val in ops:
        if not buf:
            break
        i = pos % len(buf)
        if op == "flip":
            buf[i] ^= 1 << (val % 8)
        elif op == "set":
            buf[i] = val
        elif op == "insert":
            buf[i:i] = bytes([val])
        elif op == "delete":
            del buf[i]
        elif op == "truncate":
            del buf[i:]
        elif op == "dup":
            buf[i:i] = buf[i:i + val % 32]
        elif op == "length":  # an odd length word after the first magic at or after i
            j = buf.find(MAGIC, i)
            if j >= 0:
                buf[j + 8:j + 12] = ODD_LENGTHS[val % len(ODD_LENGTHS)].to_bytes(4, "big")
        elif op == "magic":
            buf[i:i] = MAGIC[: 1 + val % 8]
    return bytes(buf)


ops_strategy = st.lists(st.tuples(st.sampled_from(MUTATIONS), st.integers(0, 10**6), st.integers(0, 255)),
                        min_size=1, max_size=5)


def random_ops(rng: random.Random) -> list[Op]:
    return [(rng.choice(MUTATIONS), rng.randrange(10**6), rng.randrange(256)) for _ in range(rng.randint(1, 5))]


@st.composite
def mutated_streams(draw) -> bytes:
    """A stream of valid TCP frames, then a few random edits (anything goes)."""
    data = b"".join(encode_tcp(f) for f in draw(st.lists(frame_bodies(), min_size=1, max_size=4)))
    return apply_ops(data, draw(ops_strategy))


def random_garbage(rng: random.Random) -> bytes:
    """Seeded garbage without a complete magic (with pieces of one now and then)."""
    parts = []
    for _ in range(rng.randint(0, 3)):
        r = rng.random()
        if r < 0.3:
            parts.append(MAGIC[: rng.randint(1, 7)] if rng.random() < 0.5 else MAGIC[rng.randint(1, 7):])
        else:
            parts.append(rng.randbytes(rng.randint(0, 48)))
    out = b"".join(parts)
    while MAGIC in out:
        out = out.replace(MAGIC, b"")
    return out


def random_frame(rng: random.Random) -> bytes:
    """A seeded Frame: a valid request, or odd header words (version, type, ids, length)."""
    payload = rng.choice([b"", VALID_LOGIN, rng.randbytes(rng.randint(0, 40))])
    if rng.random() < 0.4:
        return codec.request(rng.choice(UIDS), rng.randrange(1 << 16), rng.randrange(1 << 16), payload,
                             device_id=rng.randrange(4))
    f = Frame_pb2.Frame()
    version = rng.choice([1, 1, 1, 0, 2, 15])
    length = len(payload) if rng.random() < 0.8 else rng.randrange(1 << 24)
    f.header.frame_info = version << 28 | rng.randrange(16) << 24 | rng.randrange(1 << 16)
    f.header.message_info = rng.randrange(1 << 32)
    f.header.service_info = rng.choice([1, 1, 2, 15]) << 28 | (rng.choice(UIDS) if rng.random() < 0.7
                                                                else rng.randrange(1 << 28))
    f.header.payload_info = rng.choice([0, 0, 0, 1, 0xFF]) << 24 | length
    if payload:
        f.payload = payload
    return f.SerializeToString()


def expand(rng: random.Random, clean_frames: list[bytes], seeds: list[bytes], n: int) -> list[tuple[bytes, list[bytes] | None]]:
    """``n`` more streams, seeded: the drawn frames and fresh random ones between garbage (frames known),
    and mutants of the drawn streams (frames unknown: None)."""
    out: list[tuple[bytes, list[bytes] | None]] = []
    for k in range(n):
        if k % 3 != 2:
            if k % 3 == 0 and clean_frames:
                frames = rng.sample(clean_frames, rng.randint(1, len(clean_frames)))
            else:
                frames = [random_frame(rng) for _ in range(rng.randint(1, 3))]
            parts = [random_garbage(rng)]
            for f in frames:
                parts += [encode_tcp(f), random_garbage(rng)]
            out.append((b"".join(parts), frames))
        else:
            out.append((apply_ops(rng.choice(seeds), random_ops(rng)), None))
    return out


any_stream = st.one_of(st.binary(max_size=200), mutated_streams(), clean_streams().map(lambda sf: sf[0]))
chunkings = st.lists(st.integers(1, 64), max_size=12)


def feed_chunked(data: bytes, chunks: list[int]) -> tuple[list[bytes], TcpFrameReader]:
    reader = TcpFrameReader()
    out: list[bytes] = []
    pos = 0
    for n in chunks:
        out += reader.feed(data[pos:pos + n])
        pos += n
    out += reader.feed(data[pos:])
    return out, reader


# ---------------------------------------------------------------------- reader
COUNTS = {"reader": 0, "server": 0, "udp": 0}


def random_chunks(rng: random.Random, n: int) -> list[int]:
    return [rng.randint(1, 64) for _ in range(rng.randint(0, n))]


def check_reader(stream: bytes, frames: list[bytes] | None, chunks: list[int]) -> None:
    out, reader = feed_chunked(stream, chunks)
    if frames is not None:  # garbage without a complete magic around known frames
        assert out == frames
        assert reader.pending <= len(MAGIC) - 1
    else:
        whole, _ = feed_chunked(stream, [])
        assert out == whole  # chunking never changes what is found
        assert all(0 < len(f) <= MAX_FRAME_LENGTH and f in stream for f in out)
        assert reader.pending <= len(stream)
    reader.close()
    assert reader.pending == 0
    assert {p.kind for p in reader.take_problems()} <= {"garbage", "oversize", "empty", "truncated"}
    COUNTS["reader"] += 1


@settings(FUZZ, max_examples=READER_EXAMPLES)
@given(clean_streams(), any_stream, chunkings, st.integers(0, 2**32 - 1))
def _reader_property(clean, other, chunks, seed) -> None:
    stream, frames = clean
    check_reader(stream, frames, chunks)
    check_reader(other, None, chunks)
    rng = random.Random(seed)
    for derived, derived_frames in expand(rng, frames, [stream, other], READER_BATCH - 2):
        check_reader(derived, derived_frames, random_chunks(rng, 12))


def test_reader_fuzz():
    _reader_property()
    assert COUNTS["reader"] >= 10_000, COUNTS


# ---------------------------------------------------------------------- server
def expected_replies(stream: bytes) -> list[tuple[int, int]]:
    """(message id, uid) of every frame in ``stream`` the server must answer, in order."""
    reader = TcpFrameReader()
    out = []
    for frame in reader.feed(stream):
        try:
            h = codec.decode(frame).header
        except FrameError:
            continue
        if h.frame_type not in (FrameType.RESPONSE, FrameType.NOTIFICATION):
            out.append((h.message_id, h.uid))
    return out


@pytest.fixture(scope="module")
def fuzz_server():
    loggers = [logging.getLogger(n) for n in ("neucf_hw.kortex", "kortex_emulator")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:  # tens of thousands of warnings would only slow the run down
        lg.setLevel(logging.CRITICAL)
    with WireServer() as ws:
        probe = RawTcp(ws.tcp_port)
        ws.probe_session = probe.login()
        ws.probe = probe
        ws.probe_next = 100
        yield ws
        probe.close()
    for lg, level in zip(loggers, levels):
        lg.setLevel(level)


def probe_served(ws) -> None:
    ws.probe_next = (ws.probe_next + 1) & 0xFFFF
    reply = ws.probe.call(GET_ARM_STATE, ws.probe_session, ws.probe_next)
    assert (reply.header.message_id, reply.header.error_code, reply.header.uid) == (ws.probe_next, 0, GET_ARM_STATE)


def test_server_tcp_fuzz(fuzz_server):
    ws = fuzz_server

    @settings(FUZZ, max_examples=SERVER_EXAMPLES)
    @given(clean_streams(), st.lists(any_stream, min_size=2, max_size=2), st.integers(0, 2**32 - 1))
    def prop(clean, drawn, seed):
        rng = random.Random(seed)
        batch = [clean[0]] + drawn
        batch += [d for d, _ in expand(rng, clean[1], batch, SERVER_BATCH - len(batch))]
        rng.shuffle(batch)
        stream = b"".join(batch)
        expected = expected_replies(stream)
        with socket.create_connection(("127.0.0.1", ws.tcp_port), timeout=5.0) as s:
            s.sendall(stream)
            s.shutdown(socket.SHUT_WR)
            reader, replies = TcpFrameReader(), []
            while True:  # the server must close after our EOF: a timeout here is a hang
                data = s.recv(1 << 16)
                if not data:
                    break
                replies += reader.feed(data)
        assert reader.pending == 0 and not reader.problems
        got = []
        for frame in replies:
            h = codec.decode(frame).header
            if h.frame_type == FrameType.NOTIFICATION:
                continue  # a subscription in the batch may receive a publish from another test
            assert h.frame_type == FrameType.RESPONSE
            got.append((h.message_id, h.uid))
        assert got == expected
        probe_served(ws)
        COUNTS["server"] += len(batch)

    prop()
    assert COUNTS["server"] >= 10_000, COUNTS
    assert wait_closed(ws)  # every fuzz connection ended; only the probe is left
    assert [c.peer[1] for c in ws.server.connections() if c.kind == "tcp"] == [ws.probe.sock.getsockname()[1]]


def test_server_udp_fuzz(fuzz_server):
    ws = fuzz_server
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(5.0)
    s.connect(("127.0.0.1", ws.udp_port))
    datagrams = st.one_of(st.binary(max_size=120), frame_bodies(), mutated_streams())
    marker = [0]

    @settings(FUZZ, max_examples=UDP_EXAMPLES)
    @given(st.lists(datagrams, min_size=2, max_size=2), st.integers(0, 2**32 - 1))
    def prop(drawn, seed):
        rng = random.Random(seed)
        batch = drawn + [random_frame(rng) if i % 2 else apply_ops(rng.choice(drawn) or b"\x00", random_ops(rng))
                         for i in range(UDP_BATCH - 2)]
        expected = []
        for d in batch:
            try:
                h = codec.decode(d).header
            except FrameError:
                h = None
            if h is not None and h.frame_type not in (FrameType.RESPONSE, FrameType.NOTIFICATION):
                expected.append((h.message_id, h.uid))
            s.send(d)
        marker[0] = (marker[0] + 1) & 0xFFFF
        s.send(codec.request(KEEP_ALIVE, 0, marker[0]))  # always answered (INVALID_SESSION or OK)
        expected.append((marker[0], KEEP_ALIVE))
        got = []
        while len(got) < len(expected):
            h = codec.decode(s.recv(65535)).header
            if h.frame_type == FrameType.NOTIFICATION:
                continue
            assert h.frame_type == FrameType.RESPONSE
            got.append((h.message_id, h.uid))
        assert got == expected
        COUNTS["udp"] += len(batch)

    try:
        prop()
    finally:
        s.close()
    probe_served(ws)
    assert COUNTS["udp"] >= 1000


def wait_closed(ws, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len([c for c in ws.server.connections() if c.kind == "tcp"]) == 1:
            return True
        time.sleep(0.01)
    return False
