"""Frame codec shared by the client and the emulator: header words + payload <-> Frame bytes."""
from __future__ import annotations

from dataclasses import dataclass, replace

from google.protobuf.message import DecodeError, Message as PbMessage

from ..pb import Errors_pb2, Frame_pb2
from .errors import FrameError, KortexError, KortexServerError
from .header import HeaderFields, FrameType, MAX_PAYLOAD_LENGTH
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
        msg = cls()
        try:
            msg.ParseFromString(self.payload)
        except DecodeError as exc:
            raise KortexServerError(
                f"payload is not a valid {cls.DESCRIPTOR.full_name}: {exc}",
                Errors_pb2.ERROR_PROTOCOL_SERVER,
                Errors_pb2.PAYLOAD_DECODING_ERR,
            ) from None
        return msg


def encode(header: HeaderFields, payload: bytes | PbMessage = b"") -> bytes:
    """Serialize one Frame. ``payload_length`` is set from the payload."""
    if isinstance(payload, PbMessage):
        payload = payload.SerializeToString()
    if len(payload) > MAX_PAYLOAD_LENGTH:
        raise ValueError(f"payload of {len(payload)} bytes does not fit the 24-bit length field")
    if header.payload_length != len(payload):
        header = replace(header, payload_length=len(payload))
    fi, mi, si, pi = header.encode()
    frame = Frame_pb2.Frame()
    h = frame.header
    h.frame_info, h.message_info, h.service_info, h.payload_info = fi, mi, si, pi
    if payload:
        frame.payload = payload
    return frame.SerializeToString()


def decode(data: bytes) -> Message:
    """Parse one Frame; raises FrameError naming what is wrong."""
    frame = Frame_pb2.Frame()
    try:
        frame.ParseFromString(data)
    except DecodeError as exc:
        raise FrameError(f"not a Kortex frame: {exc}") from None
    if not frame.HasField("header"):
        raise FrameError("frame has no header")
    h = frame.header
    header = HeaderFields.decode(h.frame_info, h.message_info, h.service_info, h.payload_info)
    if header.payload_length != len(frame.payload):
        raise FrameError(
            f"header announces a {header.payload_length}-byte payload but the frame carries {len(frame.payload)}"
        )
    return Message(header, frame.payload)


def request(uid: int, session_id: int, message_id: int, payload: bytes | PbMessage = b"", device_id: int = 0) -> bytes:
    return encode(
        HeaderFields(
            frame_type=FrameType.REQUEST,
            session_id=session_id,
            message_id=message_id,
            service_id=uid >> 16,
            function_id=uid & 0xFFFF,
            device_id=device_id,
        ),
        payload,
    )


def _reply_header(req: HeaderFields, session_id: int, error_code: int = 0, sub_code: int = 0) -> HeaderFields:
    """A response header echoing the request's message id, service, function and device."""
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


def response(req: HeaderFields, session_id: int, payload: bytes | PbMessage = b"") -> bytes:
    return encode(_reply_header(req, session_id), payload)


def error_response(req: HeaderFields, session_id: int, error_code: int, sub_code: int, text: str) -> bytes:
    """An error response as the arm sends it: codes in frame_info and an ``Error`` payload."""
    return encode(_reply_header(req, session_id, error_code, sub_code), error_payload(error_code, sub_code, text))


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
    "Message", "encode", "decode", "request", "response", "error_response", "notification",
    "raise_for_error", "KortexError",
]
