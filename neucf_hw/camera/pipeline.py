"""In-process camera pipeline: source -> detection -> tracking (no gRPC)."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..beacons import BeaconState
from .calibration import Calibration
from .detect import BeaconDetector, DetectorConfig
from .errors import SourceError
from .sources import Frame, FrameSource
from .tracking import BeaconTracker, TrackerConfig


@dataclass(frozen=True)
class Observation:
    frame: Frame
    beacons: list[BeaconState]
    processing_ms: float


class BeaconPipeline:
    """Turns frames into beacon states; ``process`` for frames you have, ``step`` to pull one."""

    def __init__(self, calib: Calibration, source: FrameSource | None = None,
                 detector: DetectorConfig = DetectorConfig(), tracker: TrackerConfig = TrackerConfig(),
                 reference: np.ndarray | None = None) -> None:
        self.calib, self.source = calib, source
        self.detector = BeaconDetector(calib, detector, reference)
        self.tracker = BeaconTracker(calib.table_size_cm, tracker)

    def process(self, frame: Frame) -> Observation:
        """Detect and track; a borrowed frame (``Frame.lease``) whose pixels were overwritten while
        they were read raises SourceError and leaves the tracker as it was."""
        t0 = time.perf_counter()
        detections = self.detector.detect(frame.image)
        if frame.lease is not None and not frame.lease():
            raise SourceError(f"frame {frame.index} was overwritten in shared memory while it was read")
        states = self.tracker.update(detections, frame.t)
        return Observation(frame, states, (time.perf_counter() - t0) * 1e3)

    def step(self) -> Observation | None:
        if self.source is None:
            raise ValueError("this pipeline has no source; call process(frame)")
        f = self.source.read()
        return None if f is None else self.process(f)
