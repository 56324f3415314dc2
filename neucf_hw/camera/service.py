"""gRPC camera service (neucf.camera.Camera) and its client.

One background thread pulls frames from the source, detects and tracks; every StreamBeacons call
gets each new frame's beacon states (a slow client skips frames rather than queueing them).
When the source ends, the streams finish after the last frame; when it fails, streams end with
UNAVAILABLE and GetStatus reports the error.
"""
from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import grpc

from ..beacons import BeaconKind, BeaconState, Visibility
from ..pb import neucf_camera_pb2 as pb
from ..pb import neucf_camera_pb2_grpc as pbg
from .annotate import draw_beacons
from .calibration import Calibration, load_calibration
from .detect import DetectorConfig
from .errors import CameraError
from .pipeline import BeaconPipeline, Observation
from ..grpc_server import bind, new_server
from .sources import FrameSource, open_source
from .tracking import TrackerConfig

log = logging.getLogger(__name__)

_KIND_TO_PB = {BeaconKind.TARGET: pb.TARGET, BeaconKind.STOP: pb.STOP}
_KIND_FROM_PB = {v: k for k, v in _KIND_TO_PB.items()}
_VIS_TO_PB = {Visibility.STATIONARY: pb.STATIONARY, Visibility.MOVING: pb.MOVING,
              Visibility.DISAPPEARED: pb.DISAPPEARED}
_VIS_FROM_PB = {v: k for k, v in _VIS_TO_PB.items()}


def state_to_pb(s: BeaconState) -> pb.BeaconState:
    return pb.BeaconState(id=s.id, kind=_KIND_TO_PB[s.kind], visibility=_VIS_TO_PB[s.visibility],
                          u_px=s.pixel[0], v_px=s.pixel[1], x_cm=s.table_cm[0], y_cm=s.table_cm[1],
                          last_seen_s=s.last_seen)


def state_from_pb(m: pb.BeaconState) -> BeaconState:
    if m.kind not in _KIND_FROM_PB or m.visibility not in _VIS_FROM_PB:
        raise ValueError(f"beacon {m.id}: unspecified kind or visibility in message")
    return BeaconState(id=m.id, kind=_KIND_FROM_PB[m.kind], visibility=_VIS_FROM_PB[m.visibility],
                       pixel=(m.u_px, m.v_px), table_cm=(m.x_cm, m.y_cm), last_seen=m.last_seen_s)


class CameraService(pbg.CameraServicer):
    def __init__(self, source: FrameSource, calib: Calibration,
                 detector: DetectorConfig = DetectorConfig(), tracker: TrackerConfig = TrackerConfig()) -> None:
        self.source, self.calib = source, calib
        self._pipe = BeaconPipeline(calib, source, detector, tracker)
        self._cond = threading.Condition()
        self._latest: Observation | None = None
        self._frames = 0
        self._done = False
        self._error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera-pipeline", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        with self._cond:
            self._done = True
            self._cond.notify_all()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                obs = self._pipe.step()
                if obs is None:
                    break
                with self._cond:
                    self._latest = obs
                    self._frames += 1
                    self._cond.notify_all()
        except (CameraError, ValueError) as e:
            log.error("camera pipeline stopped: %s", e)
            self._error = str(e)
        finally:
            with self._cond:
                self._done = True
                self._cond.notify_all()

    def _message(self, obs: Observation, annotated: bool, quality: int) -> pb.BeaconFrame:
        msg = pb.BeaconFrame(index=obs.frame.index, time_s=obs.frame.t, processing_ms=obs.processing_ms,
                             width=obs.frame.image.shape[1], height=obs.frame.image.shape[0],
                             beacons=[state_to_pb(s) for s in obs.beacons])
        if annotated:
            img = draw_beacons(obs.frame.image, obs.beacons, self._pipe.detector.ball_radius_px)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality or 80])
            if ok:
                msg.annotated_jpeg = buf.tobytes()
        return msg

    def StreamBeacons(self, request: pb.StreamRequest, context: grpc.ServicerContext) -> Iterator[pb.BeaconFrame]:
        sent, last = 0, -1
        while context.is_active():
            with self._cond:
                self._cond.wait_for(lambda: (self._latest is not None and self._frames != last) or self._done,
                                    timeout=0.5)
                obs, count, done = self._latest, self._frames, self._done
            if obs is not None and count != last:
                last = count
                yield self._message(obs, request.annotated_frames, request.jpeg_quality)
                sent += 1
                if request.max_frames and sent >= request.max_frames:
                    return
            elif done:
                if self._error:
                    context.abort(grpc.StatusCode.UNAVAILABLE, f"camera source failed: {self._error}")
                return

    def GetBeacons(self, request: pb.Empty, context: grpc.ServicerContext) -> pb.BeaconFrame:
        with self._cond:
            obs = self._latest
        if obs is None:
            context.abort(grpc.StatusCode.UNAVAILABLE, self._error or "no frame processed yet")
        return self._message(obs, False, 0)

    def GetStatus(self, request: pb.Empty, context: grpc.ServicerContext) -> pb.CameraStatus:
        with self._cond:
            frames, done = self._frames, self._done
        return pb.CameraStatus(
            source=self.source.url, width=self.source.width, height=self.source.height, fps=self.source.fps,
            frames_processed=frames, running=not done, error=self._error, calibration_name=self.calib.name,
            table_width_cm=self.calib.table_size_cm[0], table_height_cm=self.calib.table_size_cm[1],
            calibration_model=self.calib.model)


@dataclass
class CameraServer:
    server: grpc.Server
    service: CameraService
    port: int
    address: str

    def stop(self, grace: float | None = 0.5) -> None:
        self.service.stop()
        self.server.stop(grace).wait()
        self.service.source.close()

    def wait(self) -> None:
        self.server.wait_for_termination()


def serve(source_url: str | FrameSource, calib: Calibration | str | Path, port: int = 50061,
          host: str = "127.0.0.1", detector: DetectorConfig = DetectorConfig(),
          tracker: TrackerConfig = TrackerConfig()) -> CameraServer:
    """Start the camera service (port 0 picks a free port; see CameraServer.port)."""
    cal = calib if isinstance(calib, Calibration) else load_calibration(calib)
    source = source_url if isinstance(source_url, FrameSource) else open_source(source_url)
    if source.width and source.height and (source.width, source.height) != tuple(cal.resolution):
        source.close()
        raise ValueError(f"source frames are {source.width}x{source.height} but the calibration was made "
                         f"at {cal.resolution[0]}x{cal.resolution[1]}")
    service = CameraService(source, cal, detector, tracker)
    server = new_server("camera-rpc")
    pbg.add_CameraServicer_to_server(service, server)
    try:
        bound = bind(server, host, port, "the camera service")
    except OSError as exc:
        source.close()
        raise CameraError(exc.strerror) from None
    server.start()
    service.start()
    log.info("camera service on %s:%d, source %s", host, bound, source.url)
    return CameraServer(server, service, bound, f"{host}:{bound}")


@dataclass(frozen=True)
class BeaconFrameData:
    index: int
    time_s: float
    beacons: list[BeaconState]
    processing_ms: float
    annotated_jpeg: bytes


class BeaconStreamClient:
    """Client of the camera service: iterate to get one list of BeaconState per frame."""

    def __init__(self, address: str, timeout_s: float = 5.0) -> None:
        self.address, self.timeout_s = address, timeout_s
        self._channel = grpc.insecure_channel(address, options=[("grpc.max_receive_message_length", 64 << 20)])
        self._stub = pbg.CameraStub(self._channel)

    def frames(self, annotated: bool = False, max_frames: int = 0, jpeg_quality: int = 0) -> Iterator[BeaconFrameData]:
        req = pb.StreamRequest(annotated_frames=annotated, max_frames=max_frames, jpeg_quality=jpeg_quality)
        try:
            self._stub.GetStatus(pb.Empty(), timeout=self.timeout_s, wait_for_ready=True)
        except grpc.RpcError:
            raise CameraError(f"camera service at {self.address} not reachable within {self.timeout_s} s") from None
        stream = self._stub.StreamBeacons(req)
        try:
            for m in stream:
                yield BeaconFrameData(m.index, m.time_s, [state_from_pb(b) for b in m.beacons], m.processing_ms,
                                      m.annotated_jpeg)
        except grpc.RpcError as e:
            raise CameraError(f"camera stream from {self.address} failed: {e.code().name} {e.details()}") from None
        finally:
            stream.cancel()

    def stream(self, max_frames: int = 0) -> Iterator[list[BeaconState]]:
        for f in self.frames(max_frames=max_frames):
            yield f.beacons

    def __iter__(self) -> Iterator[list[BeaconState]]:
        return self.stream()

    def latest(self) -> list[BeaconState]:
        try:
            m = self._stub.GetBeacons(pb.Empty(), timeout=self.timeout_s)
        except grpc.RpcError as e:
            raise CameraError(f"camera service at {self.address}: {e.code().name} {e.details()}") from None
        return [state_from_pb(b) for b in m.beacons]

    def status(self) -> pb.CameraStatus:
        return self._stub.GetStatus(pb.Empty(), timeout=self.timeout_s)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "BeaconStreamClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
