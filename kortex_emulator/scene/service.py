"""gRPC Scene service (proto/neucf_scene.proto): beacons, virtual camera, lockstep clock."""
from __future__ import annotations

import logging
import math
import threading
from typing import Callable, Optional

import grpc
import numpy as np
from google.protobuf.message import Message

from neucf_hw.frame_ring import FrameRing
from neucf_hw.grpc_server import bind, new_server
from neucf_hw.pb import neucf_scene_pb2 as pb
from neucf_hw.pb import neucf_scene_pb2_grpc as pb_grpc

from .scene import SceneError, SceneModel, encode_image

log = logging.getLogger(__name__)

_KIND_TO_PB = {"target": pb.TARGET, "stop": pb.STOP}
_PB_TO_KIND = {v: k for k, v in _KIND_TO_PB.items()}
_ENCODING = {pb.ENCODING_UNSPECIFIED: "jpeg", pb.JPEG: "jpeg", pb.PNG: "png", pb.RAW_BGR: "raw",
             pb.SHARED_MEMORY: "shm"}


def _beacon_pb(b) -> pb.Beacon:
    return pb.Beacon(id=b.id, kind=_KIND_TO_PB[b.kind], x_cm=b.x_cm, y_cm=b.y_cm)


class AdvanceRefused(Exception):
    """An advance that cannot run; ``code`` is the gRPC status it is answered with."""

    def __init__(self, code: grpc.StatusCode, message: str) -> None:
        super().__init__(message)
        self.code = code


class SceneServicer(pb_grpc.SceneServicer):
    def __init__(self, core, scene: SceneModel, feedback: Optional[Callable[[], Message]] = None) -> None:
        self.core = core
        self.scene = scene
        self._feedback = feedback  # () -> BaseCyclic.Feedback of the arm now (AdvanceRequest.feedback)
        self.clock_port = 0  # the lockstep clock's own socket, once it serves (clock_socket.py)
        self._ring = None  # FrameRing, made on the first SHARED_MEMORY request
        self._ring_lock = threading.Lock()

    def _abort(self, context, code, message: str):
        context.abort(code, message)

    def GetState(self, request, context):
        return self._state()

    def _state(self) -> pb.SceneState:
        core = self.core
        with core.lock:
            ee = core.end_effector_cm()
            z = float(core.arm.tool_pose()[2])
        out = pb.SceneState(time_s=core.arm.time, lockstep=core.config.lockstep, physics_steps=core.clock.steps,
                            end_effector_x_cm=ee[0], end_effector_y_cm=ee[1], end_effector_z_m=z,
                            table_width_cm=self.scene.table_size_cm[0], table_height_cm=self.scene.table_size_cm[1],
                            notifications_published=core.notifier.published, clock_port=self.clock_port)
        out.beacons.extend(_beacon_pb(b) for b in self.scene.beacons())
        return out

    def PlaceBeacon(self, request, context):
        kind = _PB_TO_KIND.get(request.kind)
        if kind is None:
            self._abort(context, grpc.StatusCode.INVALID_ARGUMENT, "beacon kind must be TARGET or STOP")
        try:
            return _beacon_pb(self.scene.place(kind, request.x_cm, request.y_cm, request.id))
        except SceneError as exc:
            self._abort(context, grpc.StatusCode.INVALID_ARGUMENT, str(exc))

    def MoveBeacon(self, request, context):
        try:
            return _beacon_pb(self.scene.move(request.id, request.x_cm, request.y_cm))
        except SceneError as exc:
            code = grpc.StatusCode.NOT_FOUND if "no beacon" in str(exc) else grpc.StatusCode.INVALID_ARGUMENT
            self._abort(context, code, str(exc))

    def RemoveBeacon(self, request, context):
        try:
            self.scene.remove(request.id)
        except SceneError as exc:
            self._abort(context, grpc.StatusCode.NOT_FOUND, str(exc))
        return pb.Empty()

    def ClearBeacons(self, request, context):
        self.scene.clear()
        return pb.Empty()

    def Advance(self, request, context):
        try:
            return self.advance(request)
        except AdvanceRefused as exc:
            self._abort(context, exc.code, str(exc))

    def advance(self, request: pb.AdvanceRequest) -> pb.SceneState:
        """Run the lockstep clock (gRPC Advance and the clock's own socket, clock_socket.py)."""
        if not self.core.config.lockstep:
            raise AdvanceRefused(grpc.StatusCode.FAILED_PRECONDITION,
                                 "Advance needs an emulator started with --lockstep (it runs in real time)")
        if not (math.isfinite(request.seconds) and 0 <= request.seconds <= 3600):
            raise AdvanceRefused(grpc.StatusCode.INVALID_ARGUMENT, f"seconds {request.seconds} is not in [0, 3600]")
        if request.feedback and self._feedback is None:
            raise AdvanceRefused(grpc.StatusCode.UNIMPLEMENTED, "this scene service has no cyclic feedback")
        published = self.core.notifier.published
        self.core.clock.advance(request.seconds)
        if self.core.notifier.published != published:  # on the wire before the answer (see the proto)
            self.core.notifier.flush()
        state = self._state()
        if request.feedback:
            state.feedback = self._feedback().SerializeToString()
        if request.HasField("frame") and state.time_s >= request.frame_not_before_s:
            state.frame.CopyFrom(self._frame(request.frame))
        return state

    def GetCameraInfo(self, request, context):
        cam = self.scene.camera
        cx, cy = cam.principal_point
        out = pb.CameraInfo(width=cam.width, height=cam.height, fps=self.scene.fps, focal_px=cam.fx,
                            principal_u=cx, principal_v=cy, camera_height_cm=cam.height_cm)
        for u, v in self.scene.table_corners_px():
            out.table_corners_px.add(u=float(u), v=float(v))
        return out

    def _frame(self, request) -> pb.CameraFrame:
        encoding = _ENCODING.get(request.encoding, "jpeg")
        t = self.core.arm.time
        h, w, _ = shape = self.scene.frame_shape
        out = pb.CameraFrame(width=w, height=h, encoding=request.encoding or pb.JPEG, time_s=t)
        if encoding == "shm":  # rendered straight into the ring's slot
            def fill(pixels: np.ndarray) -> int:
                self.scene.render(pixels.reshape(shape))
                return self.scene.frame_index

            slot = out.shared_memory
            slot.path, slot.offset, slot.size, out.index = self._shared_ring(h * w * 3).write(fill)
        else:
            image = self.scene.render()
            out.index = self.scene.frame_index
            out.data = encode_image(image, encoding, request.jpeg_quality or 90)
        return out

    def _shared_ring(self, nbytes: int) -> FrameRing:
        with self._ring_lock:
            if self._ring is None:
                self._ring = FrameRing(nbytes)
            return self._ring

    def close(self) -> None:
        """Remove the shared-memory ring (the service has stopped)."""
        with self._ring_lock:
            if self._ring is not None:
                self._ring.close()
                self._ring = None

    def GetFrame(self, request, context):
        return self._frame(request)

    def StreamFrames(self, request, context):
        period = 1.0 / self.scene.fps
        next_t = self.core.arm.time
        clock = self.core.clock
        while context.is_active():
            if self.core.arm.time + 1e-9 >= next_t:
                yield self._frame(request)
                next_t += period
                if next_t < self.core.arm.time:  # fell behind: skip frames, keep the period
                    next_t = self.core.arm.time + period
                continue
            with clock.advanced:
                clock.advanced.wait(timeout=period)


def serve_scene(core, scene: SceneModel, host: str, port: int,
                feedback: Optional[Callable[[], Message]] = None) -> tuple[grpc.Server, int, SceneServicer]:
    server = new_server("scene")
    servicer = SceneServicer(core, scene, feedback)
    pb_grpc.add_SceneServicer_to_server(servicer, server)
    bound = bind(server, host, port, "the scene service")
    server.start()
    log.info("scene service on %s:%d", host, bound)
    return server, bound, servicer
