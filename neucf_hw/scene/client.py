"""``SceneClient``: place, move, remove and list the beacons on kortex_emulator's table.

    with SceneClient("127.0.0.1:10010") as scene:
        ball = scene.place("target", 27, 35)       # W, cm; the scene picks the id (or id=N)
        scene.move(ball.id, 20, 30)
        scene.remove(ball.id)

Every failure is a ``SceneClientError`` with the gRPC status name and a one-line reason.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import grpc

from ..pb import neucf_scene_pb2 as pb
from ..pb import neucf_scene_pb2_grpc as pbg

DEFAULT_SCENE_TARGET = "127.0.0.1:10010"  # kortex-emulator's default --scene-port
KINDS = {"target": pb.TARGET, "stop": pb.STOP}
_KIND_NAMES = {v: k for k, v in KINDS.items()}


class SceneClientError(RuntimeError):
    def __init__(self, message: str, code: str = "UNKNOWN") -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class SceneBall:
    id: int
    kind: str  # "target" | "stop"
    x_cm: float
    y_cm: float

    def as_dict(self) -> dict:
        return {"id": self.id, "kind": self.kind, "x_cm": self.x_cm, "y_cm": self.y_cm}


@dataclass(frozen=True)
class SceneSnapshot:
    time_s: float
    lockstep: bool
    beacons: tuple[SceneBall, ...]
    tool_cm: tuple[float, float]
    table_cm: tuple[float, float]


def _ball(b: Any) -> SceneBall:
    return SceneBall(int(b.id), _KIND_NAMES.get(b.kind, "unknown"), float(b.x_cm), float(b.y_cm))


class SceneClient:
    def __init__(self, target: str = DEFAULT_SCENE_TARGET, timeout_s: float = 5.0,
                 stub: Optional[pbg.SceneStub] = None) -> None:
        self.target = target
        self.timeout_s = timeout_s
        self._channel = None
        if stub is None:
            self._channel = grpc.insecure_channel(target)
            stub = pbg.SceneStub(self._channel)
        self._stub = stub

    def _call(self, name: str, request: Any) -> Any:
        try:
            return getattr(self._stub, name)(request, timeout=self.timeout_s)
        except grpc.RpcError as exc:
            code = exc.code()
            if code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
                raise SceneClientError(f"no scene service answers at {self.target} ({code.name}); start the emulator "
                                       "with a scene port (kortex-emulator --scene-port 10010) or pass --scene HOST:PORT",
                                       code.name) from None
            raise SceneClientError(f"{name}: {exc.details()}", code.name) from None

    def place(self, kind: str, x_cm: float, y_cm: float, beacon_id: int = 0) -> SceneBall:
        if kind not in KINDS:
            raise SceneClientError(f"beacon kind {kind!r} is not one of {sorted(KINDS)}", "INVALID_ARGUMENT")
        return _ball(self._call("PlaceBeacon", pb.PlaceBeaconRequest(kind=KINDS[kind], x_cm=x_cm, y_cm=y_cm,
                                                                     id=beacon_id)))

    def move(self, beacon_id: int, x_cm: float, y_cm: float) -> SceneBall:
        return _ball(self._call("MoveBeacon", pb.MoveBeaconRequest(id=beacon_id, x_cm=x_cm, y_cm=y_cm)))

    def remove(self, beacon_id: int) -> None:
        self._call("RemoveBeacon", pb.BeaconId(id=beacon_id))

    def list(self) -> list[SceneBall]:
        return list(self.state().beacons)

    def state(self) -> SceneSnapshot:
        s = self._call("GetState", pb.Empty())
        return SceneSnapshot(float(s.time_s), bool(s.lockstep), tuple(_ball(b) for b in s.beacons),
                             (float(s.end_effector_x_cm), float(s.end_effector_y_cm)),
                             (float(s.table_width_cm), float(s.table_height_cm)))

    def advance(self, seconds: float) -> SceneSnapshot:
        """Lockstep only: run the emulator ``seconds`` of its time."""
        self._call("Advance", pb.AdvanceRequest(seconds=seconds))
        return self.state()

    def close(self) -> None:
        if self._channel is not None:
            self._channel.close()
            self._channel = None

    def __enter__(self) -> "SceneClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
