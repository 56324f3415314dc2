"""Lookup of Kortex services and RPCs by name or function UID."""
from __future__ import annotations

from dataclasses import dataclass

from .ids_table import RPC_ROWS, SERVICE_IDS


@dataclass(frozen=True)
class RpcInfo:
    service: str
    name: str
    service_id: int
    function_id: int
    request: str
    response: str
    notification: str

    @property
    def uid(self) -> int:
        return (self.service_id << 16) | self.function_id

    @property
    def qualified_name(self) -> str:
        return f"{self.service}.{self.name}"


RPCS_BY_UID: dict[int, RpcInfo] = {}
RPCS_BY_NAME: dict[str, RpcInfo] = {}
for _service, _name, _fid, _req, _resp, _notif in RPC_ROWS:
    _info = RpcInfo(_service, _name, SERVICE_IDS[_service], _fid, _req, _resp, _notif)
    RPCS_BY_UID[_info.uid] = _info
    RPCS_BY_NAME[_info.qualified_name] = _info
SERVICE_NAMES: dict[int, str] = {v: k for k, v in SERVICE_IDS.items()}


def uid(qualified_name: str) -> int:
    """Function UID of ``"Service.Rpc"``, e.g. ``uid("Base.GetMeasuredCartesianPose") == 0x20073``."""
    try:
        return RPCS_BY_NAME[qualified_name].uid
    except KeyError:
        raise ValueError(f"unknown Kortex RPC {qualified_name!r} (expected 'Service.Rpc')") from None


def describe_uid(function_uid: int) -> str:
    """Human-readable name of a UID, also for unknown ones (for logs and error texts)."""
    info = RPCS_BY_UID.get(function_uid)
    if info:
        return f"{info.qualified_name} (0x{function_uid:x})"
    service = SERVICE_NAMES.get(function_uid >> 16, f"service {function_uid >> 16}")
    return f"{service} function {function_uid & 0xFFFF} (0x{function_uid:x})"


SESSION = SERVICE_IDS["Session"]
BASE = SERVICE_IDS["Base"]
BASE_CYCLIC = SERVICE_IDS["BaseCyclic"]
CONTROL_CONFIG = SERVICE_IDS["ControlConfig"]
DEVICE_MANAGER = SERVICE_IDS["DeviceManager"]
