"""Where a trial runs: the emulator in lockstep with its virtual camera, or a real lab.

A ``World`` gives the runner four things: a clock (``now``, ``wait``), scripted beacon events
(``apply``), the camera's beacon states (``beacons``) and the arm driver (``arm``). The runner's
control loop is the same in both worlds: camera -> beacon states -> controller -> driver -> arm.
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Optional

from ..arm import ArmDriver, open_arm
from ..beacons import BeaconState
from ..camera.errors import SourceError
from .lockstep import LockstepExchange
from .scenarios import BeaconEvent
from .script import apply_to_layout

log = logging.getLogger(__name__)

LOCKSTEP_WATCHDOG_MS = 60_000


class World:
    arm: ArmDriver
    camera_fps: float = 15.0
    last_frame = None  # the camera frame the latest beacon states came from (read by the live view)

    def now(self) -> float:
        raise NotImplementedError

    def wait(self, seconds: float) -> None:
        raise NotImplementedError

    def reset(self, trial: str = "") -> None:
        """Clear the scene and restart the camera tracking before a trial (``trial``: which, in words)."""

    def apply(self, event: BeaconEvent) -> None:
        raise NotImplementedError

    def beacons(self) -> list[BeaconState]:
        raise NotImplementedError

    def close(self) -> None:
        self.arm.close()


class EmulatorWorld(World):
    """kortex_emulator in lockstep: time advances only when the runner waits."""

    def __init__(self, arm_url: str, scene_target: str, camera_fps: float = 15.0, encoding: str = "auto") -> None:
        import grpc

        from ..camera.pipeline import BeaconPipeline
        from ..camera.sources import open_source
        from ..pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg

        self._pb = pb
        self.scene_target = scene_target
        self._channel = grpc.insecure_channel(scene_target, options=[("grpc.max_receive_message_length", 64 << 20)])
        self.scene = pbg.SceneStub(self._channel)
        state = self.scene.GetState(pb.Empty(), timeout=5.0)
        if not state.lockstep:
            raise ValueError("EmulatorWorld needs an emulator started with --lockstep")
        self.camera_fps = camera_fps
        if encoding == "auto":  # frames through shared memory when the emulator is on this host
            encoding = "shm" if scene_target.rsplit(":", 1)[0] in ("127.0.0.1", "localhost") else "raw"
        self.source = open_source(f"emulator://{scene_target}?encoding={encoding}")
        self.calib = self.source.calibration()  # the operator's calibration step, done exactly
        self._pipeline_cls = BeaconPipeline
        self.pipeline = BeaconPipeline(self.calib)
        # lockstep: emulated time stands still between the runner's steps, however long the host
        # takes, so neither the driver's wall-clock watchdog nor the arm's connection watchdog may
        # stop the arm in between (a host stalled 2.5 s once stopped a run's motion under load)
        self.arm = open_arm(arm_url + ("&" if "?" in arm_url else "?")
                            + f"watchdog_ms={LOCKSTEP_WATCHDOG_MS}&connection_timeout_ms={LOCKSTEP_WATCHDOG_MS}")
        self._last_frame_t = -1e9
        self._states: list[BeaconState] = []
        self._time = state.time_s  # emulator time moves only in wait(), so it is known here
        self._lockstep = LockstepExchange(self, state)

    def now(self) -> float:
        return self._time

    def wait(self, seconds: float) -> None:
        self._time = self._lockstep.advance(seconds)

    def reset(self, trial: str = "") -> None:
        self.scene.ClearBeacons(self._pb.Empty(), timeout=5.0)
        self.pipeline = self._pipeline_cls(self.calib)
        self._last_frame_t = -1e9
        self._states = []
        self._lockstep.reset()

    def apply(self, event: BeaconEvent) -> None:
        self._lockstep.scene_changed()
        pb = self._pb
        if event.action == "place":
            kind = pb.TARGET if event.kind.value == "target" else pb.STOP
            self.scene.PlaceBeacon(pb.PlaceBeaconRequest(kind=kind, x_cm=event.position_cm[0],
                                                         y_cm=event.position_cm[1], id=event.id), timeout=5.0)
        elif event.action == "move":
            self.scene.MoveBeacon(pb.MoveBeaconRequest(id=event.id, x_cm=event.position_cm[0],
                                                       y_cm=event.position_cm[1]), timeout=5.0)
        elif event.action == "remove":
            self.scene.RemoveBeacon(pb.BeaconId(id=event.id), timeout=5.0)
        else:
            raise ValueError(f"unknown beacon event action {event.action!r}")

    def beacons(self) -> list[BeaconState]:
        """The tracker's states; a new frame is taken once per camera period of emulator time."""
        t = self.now()
        self._lockstep.camera_in_use()
        if t - self._last_frame_t >= 1.0 / self.camera_fps - 1e-9:
            frame, states = self._lockstep.frame_at(t), None
            if frame is not None:
                try:
                    states = self.pipeline.process(frame).beacons
                except SourceError as exc:  # a borrowed frame overwritten: another client takes frames too
                    log.warning("%s: taking a new one", exc)
                    frame = None
            if frame is None:
                frame = self.source.read()
                states = None if frame is None else self.pipeline.process(frame).beacons
            if frame is not None:
                self._states = states
                self._last_frame_t = frame.t
                self.last_frame = frame  # may be borrowed: Frame.owned() to keep its pixels
        return self._states

    def close(self) -> None:
        self.last_frame = None  # may be borrowed from the ring the source closes
        try:
            self.arm.close()
        finally:
            self._lockstep.close()
            self.source.close()
            self._channel.close()


class CameraClock:
    """Beacon states with ``last_seen`` moved from the camera's clock (a V4L2 source stamps frames
    with time.monotonic(), the emulator's camera with its own clock, which drops lag under load)
    to the world's, taking the newest frame as seen at ``now``: the staleness of what the camera
    saw is then judged on one clock.

    A detection keeps the world time it got with the frame it was made in. Moved again by each
    later frame's offset, the last sighting of a beacon no longer seen would shift by the jitter of
    those frames' arrival, and a beacon dropped as removed would look seen again (``BeaconView``):
    the arm then reached for a removed ball once it came over its place."""

    def __init__(self) -> None:
        self._seen: dict[int, tuple[float, float]] = {}  # id -> (last_seen, camera clock; world clock)

    def __call__(self, states: list[BeaconState], frame_t: float, now: float) -> list[BeaconState]:
        offset = now - frame_t
        seen: dict[int, tuple[float, float]] = {}
        out = []
        for b in states:
            camera_t, world_t = self._seen.get(b.id, (None, 0.0))
            if camera_t != b.last_seen:
                world_t = b.last_seen + offset
            seen[b.id] = (b.last_seen, world_t)
            out.append(replace(b, last_seen=world_t))
        self._seen = seen
        return out


def operator_words(event: BeaconEvent, layout: dict) -> str:
    """What the operator is asked to do: the ball by its colour and place, never a bare id (the
    operator cannot see ids); ``layout`` is the scene the event changes."""
    from .event_check import describe

    try:
        return describe(event, layout)[0]
    except (KeyError, AttributeError):  # not in the scene as prompted: the id is all there is
        return f"{event.action} beacon {event.id}"


class LabWorld(World):
    """A real arm and camera in real time. Beacon events are prompted to the operator, who places
    and removes the balls; the camera is read on its own thread so the 40 Hz control loop never
    waits for a frame."""

    def __init__(self, arm_url: str, camera_url: str, calib_path: str, prompt=print, ask=input,
                 on_event=None) -> None:
        import threading

        from ..camera.calibration import load_calibration
        from ..camera.pipeline import BeaconPipeline
        from ..camera.sources import open_source

        self.calib = load_calibration(calib_path)
        self.source = open_source(camera_url)
        self._pipeline_cls = BeaconPipeline
        self.pipeline = BeaconPipeline(self.calib, self.source)
        try:
            self.arm = open_arm(arm_url, calib=calib_path)
        except Exception:
            self.source.close()
            raise
        self._prompt, self._ask, self._on_event = prompt, ask, on_event
        self._layout: dict = {}  # the scene as prompted: a removal names the ball and where it is
        self._t0 = time.monotonic()
        self._tick: Optional[float] = None
        self._states: list[BeaconState] = []
        self._clock = CameraClock()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.camera_error: Optional[BaseException] = None
        self._thread = threading.Thread(target=self._read_camera, name="lab-camera", daemon=True)
        self._thread.start()

    def _read_camera(self) -> None:
        while not self._stop.is_set():
            try:
                obs = self.pipeline.step()
            except Exception as exc:  # a camera that fails mid-run must stop the trial, not hang it
                log.error("camera failed: %s", exc)
                self.camera_error = exc
                return
            if obs is None:
                time.sleep(0.005)
                continue
            with self._lock:
                states = self._clock(obs.beacons, obs.frame.t, self.now())
                self._states = states
                self.last_frame = obs.frame

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait(self, seconds: float) -> None:
        """Sleep until the next tick of a fixed-rate schedule (``seconds`` after the last tick),
        so the control rate does not sag by each step's own compute time; a loop that fell more
        than a period behind starts a new schedule from now instead of bunching its steps."""
        now = time.monotonic()
        tick = self._tick + seconds if self._tick is not None else now + seconds
        if tick < now - seconds:
            log.debug("control loop %.0f ms behind its schedule: resynchronised", 1000 * (now - tick))
            tick = now
        time.sleep(max(0.0, tick - now))
        self._tick = tick

    def reset(self, trial: str = "") -> None:
        self._prompt(f"Next: {trial}. Clear the table of beacons, then press Enter" if trial
                     else "Clear the table of beacons, then press Enter")
        self._ask()
        self._tick = None
        self._layout = {}
        with self._lock:
            self.pipeline = self._pipeline_cls(self.calib, self.source)
            self._clock = CameraClock()  # the new pipeline's tracks start their ids again
            self._states = []

    def apply(self, event: BeaconEvent) -> None:
        self._prompt(f"NOW: {operator_words(event, self._layout)}")
        self._layout = apply_to_layout(self._layout, event)
        if self._on_event is not None:  # e.g. a scripted operator in tests
            self._on_event(event)

    def beacons(self) -> list[BeaconState]:
        if self.camera_error is not None:
            raise RuntimeError(f"the camera stopped: {self.camera_error}")
        with self._lock:
            return list(self._states)

    def close(self) -> None:
        self._stop.set()
        try:
            self.arm.close()
        finally:
            self._thread.join(timeout=2.0)
            self.source.close()
