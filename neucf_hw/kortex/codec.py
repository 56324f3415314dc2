"""Frame codec shared by the client and the emulator: header words + payload <-> Frame bytes."""
from __future__ import annotations

import struct
from dataclasses import dataclass, replace

from google.protobuf.message import DecodeError, Message as PbMessage

from ..pb import Errors_pb2, Frame_pb2
from .errors import FrameError, KortexError, KortexServerError
from .header import HEADER_VERSION, MAX_PAYLOAD_LENGTH, SERVICE_VERSION, FrameType, HeaderFields
from .ids import describe_uid


@dataclass(frozen=True)
class Message:
    header: HeaderFields
    payload: bytes = b""

    @property
    def frame_type(self) -> int:
        return self.header.frame_type

    def parse(self, cls: type[PbMessage]) -> PbMessage:
        """Decode the payload as ``cls``; a bad payload raises PAYLOAD_DECODING_ERR."""
        try:
            return cls.FromString(self.payload)
        except DecodeError as exc:
            raise KortexServerError(
                f"payload is not a valid {cls.DESCRIPTOR.full_name}: {exc}",
                Errors_pb2.ERROR_PROTOCOL_SERVER,
                Errors_pb2.PAYLOAD_DECODING_ERR,
            ) from None


def encode(header: HeaderFields, payload: bytes | PbMessage = b"") -> bytes:
    """Serialize one Frame. ``payload_length`` is set from the payload."""
    if isinstance(payload, PbMessage):
        payload = payload.SerializeToString()
    if len(payload) > MAX_PAYLOAD_LENGTH:
        raise ValueError(f"payload of {len(payload)} bytes does not fit the 24-bit length field")
    if header.payload_length != len(payload):
        header = replace(header, payload_length=len(payload))
    return frame_bytes(*header.encode(), payload)


# The Frame message written by hand, byte for byte as protobuf serializes it: the header
# sub-message (always present) holds the four words as fixed32 fields 1-4, a word equal to 0 is
# left out (proto3), then field 2, the payload, when it is not empty. One struct call for the
# usual shapes instead of building and serializing two protobuf objects per frame.
_WORD_TAGS = (0x0D, 0x15, 0x1D, 0x25)  # fields 1..4, wire type 5 (fixed32)
_FOUR_WORDS = struct.Struct("<BBBIBIBIBI")
_THREE_WORDS = struct.Struct("<BBBIBIBI")  # payload_info == 0 (empty payload)
_WORD = struct.Struct("<BI")
_PAYLOAD_TAG = 0x12  # field 2, wire type 2 (length-delimited)


def frame_bytes(frame_info: int, message_info: int, service_info: int, payload_info: int,
                payload: bytes = b"") -> bytes:
    """The serialized Frame for four already-validated header words and a payload."""
    if frame_info and message_info and service_info:
        if payload_info:
            head = _FOUR_WORDS.pack(0x0A, 20, 0x0D, frame_info, 0x15, message_info, 0x1D, service_info,
                                    0x25, payload_info)
        else:
            head = _THREE_WORDS.pack(0x0A, 15, 0x0D, frame_info, 0x15, message_info, 0x1D, service_info)
    else:
        words = b"".join(_WORD.pack(tag, w) for tag, w in
                         zip(_WORD_TAGS, (frame_info, message_info, service_info, payload_info)) if w)
        head = bytes((0x0A, len(words))) + words
    if not payload:
        return head
    n = len(payload)
    if n < 0x80:
        return b"".join((head, bytes((_PAYLOAD_TAG, n)), payload))
    return b"".join((head, bytes((_PAYLOAD_TAG,)), _varint(n), payload))


def _varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def decode(data: bytes | memoryview) -> Message:
    """Parse one Frame; raises FrameError naming what is wrong."""
    if type(data) is bytes:
        words = _canonical_words(data)
        if words is not None:  # the usual shape, read without protobuf
            return _message(HeaderFields.from_words(*words[:4]), data[words[4]:])
    frame = _parse_frame(data)
    if not frame.HasField("header"):
        raise FrameError("frame has no header")
    h = frame.header
    header = HeaderFields.decode(h.frame_info, h.message_info, h.service_info, h.payload_info)
    payload = frame.payload
    if header.payload_length != len(payload):
        raise FrameError(
            f"header announces a {header.payload_length}-byte payload but the frame carries {len(payload)}"
        )
    return _message(header, payload)


_new = object.__new__


def _message(header: HeaderFields, payload: bytes) -> Message:
    msg = _new(Message)  # frozen: fill both fields at once, as HeaderFields.decode does
    msg.__dict__.update(header=header, payload=payload)
    return msg


def _canonical_words(data: bytes) -> tuple[int, int, int, int, int] | None:
    """The four words and the payload's offset when ``data`` is laid out exactly as
    ``frame_bytes`` (and protobuf) write a frame whose three first words are not zero, with no
    payload or one below 16 KiB: every frame our peers send, nearly. None for any other layout,
    which protobuf then parses."""
    if len(data) == 17:  # no payload: frame_bytes' three-word head and nothing else
        t = _THREE_WORDS.unpack(data)
        return (t[3], t[5], t[7], 0, 17) if t[:2] == (0x0A, 15) and t[2::2] == _WORD_TAGS[:3] else None
    if len(data) < 24:
        return None
    t = _FOUR_WORDS.unpack_from(data)
    if t[:2] != (0x0A, 20) or t[2::2] != _WORD_TAGS or data[22] != _PAYLOAD_TAG:
        return None
    n, start = data[23], 24
    if n >= 0x80:  # a two-byte length varint (payloads up to 16 KiB)
        if len(data) < 25 or data[24] >= 0x80:
            return None
        n, start = (n & 0x7F) | data[24] << 7, 25
    if n == 0 or start + n != len(data) or t[9] & 0xFFFFFF != n:
        return None  # (protobuf leaves an empty payload out; a wrong length is the general path's error)
    return t[3], t[5], t[7], t[9], start


def _parse_frame(data: bytes | memoryview) -> PbMessage:
    try:
        return _Frame.FromString(data)
    except DecodeError as exc:
        raise FrameError(f"not a Kortex frame: {exc}") from None


_Frame = Frame_pb2.Frame
_REQUEST_INFO = HEADER_VERSION << 28 | FrameType.REQUEST << 24
_RESPONSE_INFO = HEADER_VERSION << 28 | FrameType.RESPONSE << 24
_SERVICE_INFO = SERVICE_VERSION << 28


def request(uid: int, session_id: int, message_id: int, payload: bytes | PbMessage = b"", device_id: int = 0) -> bytes:
    """A request frame; the words are put together directly (this runs once per call)."""
    if type(payload) is not bytes:
        payload = payload.SerializeToString() if isinstance(payload, PbMessage) else bytes(payload)
    n = len(payload)
    if not (type(uid) is type(session_id) is type(message_id) is type(device_id) is int
            and 0 <= uid <= 0x0FFFFFFF and 0 <= session_id <= 0xFFFF and 0 <= message_id <= 0xFFFF
            and 0 <= device_id <= 0xFF and n <= MAX_PAYLOAD_LENGTH):
        # one of them is out of range: let the general encoder name it
        return encode(HeaderFields(frame_type=FrameType.REQUEST, session_id=session_id, message_id=message_id,
                                   service_id=uid >> 16, function_id=uid & 0xFFFF, device_id=device_id), payload)
    return frame_bytes(_REQUEST_INFO | device_id << 16, session_id << 16 | message_id, _SERVICE_INFO | uid, n, payload)


def response(req: HeaderFields, session_id: int, payload: bytes | PbMessage = b"") -> bytes:
    """A response echoing the request's message id, service, function and device."""
    return _reply(req, session_id, 0, 0, payload)


def error_response(req: HeaderFields, session_id: int, error_code: int, sub_code: int, text: str) -> bytes:
    """An error response as the arm sends it: codes in frame_info and an ``Error`` payload."""
    return _reply(req, session_id, error_code, sub_code, error_payload(error_code, sub_code, text))


def _reply(req: HeaderFields, session_id: int, error_code: int, sub_code: int, payload: bytes | PbMessage) -> bytes:
    if isinstance(payload, PbMessage):
        payload = payload.SerializeToString()
    n = len(payload)
    if not (type(session_id) is int and 0 <= session_id <= 0xFFFF and 0 <= req.message_id <= 0xFFFF
            and 0 <= req.service_id <= 0xFFF and 0 <= req.function_id <= 0xFFFF and 0 <= req.device_id <= 0xFF
            and n <= MAX_PAYLOAD_LENGTH):
        return encode(_reply_header(req, session_id, error_code, sub_code), payload)  # names the bad field
    frame_info = _RESPONSE_INFO | req.device_id << 16 | (error_code & 0xF) << 12 | (sub_code & 0xFFF)
    service_info = _SERVICE_INFO | req.service_id << 16 | req.function_id
    return frame_bytes(frame_info, session_id << 16 | req.message_id, service_info, n, payload)


def _reply_header(req: HeaderFields, session_id: int, error_code: int = 0, sub_code: int = 0) -> HeaderFields:
    return HeaderFields(
        frame_type=FrameType.RESPONSE,
        session_id=session_id,
        message_id=req.message_id,
        service_id=req.service_id,
        function_id=req.function_id,
        device_id=req.device_id,
        error_code=error_code & 0xF,
        error_sub_code=sub_code & 0xFFF,
    )


def error_payload(error_code: int, sub_code: int, text: str) -> PbMessage:
    """The `Kinova.Api.Error` payload of an error response."""
    err = Frame_pb2.Error()
    err.error_code = error_code
    err.error_sub_code = sub_code
    err.error_sub_string = text
    return err


def notification(service_id: int, function_id: int, session_id: int, handle_id: int, payload: bytes | PbMessage) -> bytes:
    """A notification: the handle identifier travels in the message-id bits."""
    return encode(
        HeaderFields(
            frame_type=FrameType.NOTIFICATION,
            session_id=session_id,
            message_id=handle_id & 0xFFFF,
            service_id=service_id,
            function_id=function_id,
        ),
        payload,
    )


def raise_for_error(msg: Message) -> None:
    """Raise KortexServerError if ``msg`` is an error response (header bits or Error payload)."""
    h = msg.header
    if h.error_code == 0:
        return
    code, sub, text = h.error_code, h.error_sub_code, ""
    err = Frame_pb2.Error()
    try:
        err.ParseFromString(msg.payload)
        if err.error_code != 0:
            code, sub = err.error_code, err.error_sub_code
        text = err.error_sub_string
    except DecodeError:
        text = "(undecodable error payload)"
    raise KortexServerError(text, code, sub, rpc=describe_uid(h.uid))


__all__ = [
    "Message", "encode", "frame_bytes", "decode", "request", "response", "error_response", "notification",
    "raise_for_error", "KortexError",
]
