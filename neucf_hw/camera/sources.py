"""Frame sources chosen by URL (one interface, interchangeable backends).

    v4l2:///dev/video0?width=1920&height=1080&fps=30[&fourcc=MJPG]
    file:///path/video.mp4[?fps=30&loop=0&realtime=0]
    file:///path/dir_of_images/[?fps=30&loop=0&realtime=0]
    file:///path/image.png[?fps=30&loop=0&realtime=0]
    emulator://127.0.0.1:PORT[?encoding=jpeg|png|raw&mode=poll|stream&timeout_s=5]

``open_source(url)`` returns a FrameSource; ``read()`` gives a Frame or None at the end of the
stream; sources are iterable and context managers. Timestamps: v4l2 uses time.monotonic() at
capture; files use index / fps; the emulator uses its own time_s. Unknown options are rejected, and
so are numbers that are not finite or out of range (fps up to 1000, width and height up to 16384,
timeout_s up to 3600). A missing or undecodable file is InputFileError (bad input); an emulator that
stops answering, or cancels a call this source did not cancel itself, is SourceError.
"""
from __future__ import annotations

import abc
import functools
import glob
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Optional
from urllib.parse import parse_qsl, unquote, urlsplit

import cv2
import numpy as np

from .errors import CameraNotFoundError, InputFileError, SourceError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # BGR uint8, HxWx3
    t: float  # seconds, clock of the source
    index: int
    #: For a frame borrowed from the emulator's shared memory (``EmulatorSource.frame_of(msg,
    #: borrow=True)``): True while ``image``, a read-only view of a ring slot, still holds this
    #: frame. Check it after using the pixels; copy them (``owned``) to keep them. None: owned.
    lease: Optional[Callable[[], bool]] = field(default=None, compare=False, repr=False)

    def owned(self) -> "Frame":
        """This frame with pixels of its own (itself, unless borrowed)."""
        if self.lease is None:
            return self
        image = self.image.copy()
        if not self.lease():
            raise SourceError(f"frame {self.index} was overwritten in the emulator's shared memory before it was copied")
        return Frame(image, self.t, self.index)


class FrameSource(abc.ABC):
    url: str = ""
    width: int = 0
    height: int = 0
    fps: float = 0.0

    @abc.abstractmethod
    def read(self) -> Frame | None:
        """Next frame, or None when the stream has ended."""

    def close(self) -> None:
        pass

    def discard_queued(self) -> None:
        """Drop frames captured before now, so the next read shows the scene as it is (a live source
        may hold several; file sources hold none)."""

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        while True:
            f = self.read()
            if f is None:
                return
            yield f


# -- option parsing --------------------------------------------------------------------------

def _options(url: str, query: str, allowed: dict[str, Callable[[str], Any]], form: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in allowed:
            raise ValueError(f"unknown option {key!r} in {url!r}; expected {form}")
        check = allowed[key]
        try:
            out[key] = check(value)
        except ValueError:
            hint = f" ({check.hint})" if isinstance(check, _Range) else ""
            raise ValueError(f"bad value {value!r} for option {key!r}{hint} in {url!r}; expected {form}") from None
    return out


def _bool(v: str) -> bool:
    if v.lower() in ("1", "true", "yes", "on"):
        return True
    if v.lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(v)


@dataclass(frozen=True)
class _Range:
    """An option's number: parsed by ``parse``, finite, in (low, high]."""
    parse: Callable[[str], float]
    low: float
    high: float
    unit: str

    @property
    def hint(self) -> str:
        return f"a number above {self.low:g} and at most {self.high:g}{self.unit}"

    def __call__(self, v: str) -> Any:
        x = self.parse(v)
        if not (math.isfinite(x) and self.low < x <= self.high):
            raise ValueError(v)
        return x


_FPS = _Range(float, 0.0, 1000.0, " frames/s")
_SIZE = _Range(int, 0, 16384, " px")
_TIMEOUT = _Range(float, 0.0, 3600.0, " s")


def _four_chars(v: str) -> str:
    if len(v) != 4:
        raise ValueError(v)
    return v


def _one_of(*choices: str) -> Callable[[str], str]:
    def check(v: str) -> str:
        if v not in choices:
            raise ValueError(v)
        return v
    return check


# -- V4L2 ------------------------------------------------------------------------------------

V4L2_FORM = "v4l2:///dev/videoN?width=1920&height=1080&fps=30[&fourcc=MJPG]"


def _fourcc_str(v: float) -> str:
    i = int(v)
    return "".join(chr((i >> (8 * k)) & 0xFF) for k in range(4)) if i > 0 else "?"


class V4L2Source(FrameSource):
    def __init__(self, url: str, device: str, width: int = 1920, height: int = 1080, fps: float = 30.0,
                 fourcc: str = "MJPG") -> None:
        self.url = url
        if not os.path.exists(device):
            present = sorted(glob.glob("/dev/video*"))
            raise CameraNotFoundError(
                f"camera device {device} does not exist; present: {', '.join(present) if present else 'none'}")
        if len(fourcc) != 4:
            raise ValueError(f"fourcc must be 4 characters, got {fourcc!r}; expected {V4L2_FORM}")
        cap = cv2.VideoCapture(device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise SourceError(f"cannot open camera {device} with V4L2 (busy, or no permission?)")
        # the order matters: MJPG first, or the driver falls back to YUYV at a few fps at 1080p
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*fourcc))
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        cap.set(cv2.CAP_PROP_FPS, fps)
        got = {
            "fourcc": _fourcc_str(cap.get(cv2.CAP_PROP_FOURCC)),
            "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            "fps": float(cap.get(cv2.CAP_PROP_FPS)),
        }
        asked = {"fourcc": fourcc, "width": width, "height": height, "fps": fps}
        for k, v in asked.items():
            g = got[k]
            if (abs(g - v) > 0.5) if isinstance(v, (int, float)) else (g != v):
                log.warning("%s: asked %s=%s, driver gave %s", device, k, v, g)
        self._cap, self.device = cap, device
        self.width, self.height, self.fps = got["width"], got["height"], got["fps"]
        self._index = 0

    def read(self) -> Frame | None:
        ok, img = self._cap.read()
        t = time.monotonic()
        if not ok or img is None:
            raise SourceError(f"camera {self.device} returned no frame (unplugged?)")
        f = Frame(img, t, self._index)
        self._index += 1
        return f

    def discard_queued(self, limit_s: float = 1.0) -> None:
        """Grab (without decoding) the driver's queued frames: at least its buffer count, and until a
        grab has to wait for the next frame."""
        queued = max(int(self._cap.get(cv2.CAP_PROP_BUFFERSIZE) or 0), 4)
        period = 1.0 / self.fps if self.fps > 0 else 1.0 / 30.0
        end, grabbed = time.monotonic() + limit_s, 0
        while time.monotonic() < end:
            t0 = time.monotonic()
            if not self._cap.grab():
                raise SourceError(f"camera {self.device} returned no frame (unplugged?)")
            grabbed += 1
            if grabbed >= queued and time.monotonic() - t0 >= 0.5 * period:
                return

    def close(self) -> None:
        self._cap.release()


# -- files -----------------------------------------------------------------------------------

FILE_FORM = "file:///path/{video.mp4|image.png|dir/}?fps=30&loop=0&realtime=0"


class _Paced:
    """Optional real-time pacing and timestamps index / fps."""

    def _init_pacing(self, fps: float, realtime: bool) -> None:
        self.fps, self._realtime, self._t0 = fps, realtime, None

    def _stamp(self, index: int) -> float:
        t = index / self.fps
        if self._realtime:
            now = time.monotonic()
            if self._t0 is None:
                self._t0 = now - t
            wait = self._t0 + t - now
            if wait > 0:
                time.sleep(wait)
        return t


class ImageFilesSource(_Paced, FrameSource):
    def __init__(self, url: str, paths: list[Path], fps: float = 30.0, loop: bool = False,
                 realtime: bool = False) -> None:
        if not paths:
            raise InputFileError(f"no images in {url!r} (suffixes {', '.join(IMAGE_SUFFIXES)})")
        self.url, self.paths, self.loop = url, paths, loop
        self._init_pacing(fps, realtime)
        self._cache: dict[int, np.ndarray] = {}
        first = self._load(0)
        self.height, self.width = first.shape[:2]
        self._index = 0

    def _load(self, k: int) -> np.ndarray:
        if k in self._cache:
            return self._cache[k]
        img = read_image(self.paths[k])
        if len(self.paths) <= 64:  # small sets stay in memory (looping without disk reads)
            self._cache[k] = img
        return img

    def read(self) -> Frame | None:
        k = self._index
        if k >= len(self.paths) and not self.loop:
            return None
        img = self._load(k % len(self.paths))
        t = self._stamp(k)
        self._index += 1
        return Frame(img, t, k)


class VideoFileSource(_Paced, FrameSource):
    def __init__(self, url: str, path: Path, fps: float | None = None, loop: bool = False,
                 realtime: bool = False) -> None:
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise InputFileError(f"cannot open video {path}")
        self.url, self.path, self.loop, self._cap = url, path, loop, cap
        native = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
        self._init_pacing(fps or native, realtime)
        self.width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self._index = 0

    def read(self) -> Frame | None:
        ok, img = self._cap.read()
        if not ok and self.loop and self._index > 0:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = self._cap.read()
        if not ok:
            return None
        k = self._index
        self._index += 1
        return Frame(img, self._stamp(k), k)

    def close(self) -> None:
        self._cap.release()


def _open_file(url: str, path: str, opts: dict[str, Any]) -> FrameSource:
    p = Path(path)
    if not p.exists():
        raise InputFileError(f"no such file or directory: {p} (from {url!r})")
    if p.is_dir():
        files = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
        return ImageFilesSource(url, files, **opts)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        return ImageFilesSource(url, [p], **opts)
    return VideoFileSource(url, p, **opts)


# -- emulator --------------------------------------------------------------------------------

EMULATOR_FORM = "emulator://HOST:PORT?encoding=jpeg|png|raw|shm&mode=poll|stream&timeout_s=5"
EMULATOR_ENCODINGS = ("jpeg", "png", "raw", "shm")  # in the order of EmulatorSource's FrameRequest encodings
EMULATOR_MODES = ("poll", "stream")


def decode_camera_frame(width: int, height: int, encoding: int, data: bytes) -> np.ndarray:
    """Decode a neucf.scene.CameraFrame payload to a BGR image."""
    from ..pb import neucf_scene_pb2 as pb

    if encoding == pb.RAW_BGR:
        if len(data) != width * height * 3:
            raise SourceError(f"RAW_BGR frame has {len(data)} bytes, expected {width}x{height}x3")
        return np.frombuffer(data, np.uint8).reshape(height, width, 3).copy()
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise SourceError("cannot decode the emulator's frame")
    if img.shape[:2] != (height, width):
        raise SourceError(f"frame is {img.shape[1]}x{img.shape[0]}, header says {width}x{height}")
    return img


class EmulatorSource(FrameSource):
    """Frames from kortex_emulator's Scene service (neucf.scene)."""

    def __init__(self, url: str, target: str, encoding: str = "jpeg", mode: str = "poll",
                 timeout_s: float = 5.0) -> None:
        import grpc

        from ..pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg

        enc = dict(zip(EMULATOR_ENCODINGS, (pb.JPEG, pb.PNG, pb.RAW_BGR, pb.SHARED_MEMORY)))
        if encoding not in enc:
            raise ValueError(f"encoding {encoding!r} in {url!r}; expected {EMULATOR_FORM}")
        if mode not in EMULATOR_MODES:
            raise ValueError(f"mode {mode!r} in {url!r}; expected {EMULATOR_FORM}")
        self.url, self._target, self._timeout, self._mode = url, target, timeout_s, mode
        self._closed = False  # set by close(): a call it cancels ends the stream, not an error
        self._request = pb.FrameRequest(encoding=enc[encoding])
        self._channel = grpc.insecure_channel(target, options=[("grpc.max_receive_message_length", 64 << 20)])
        self._stub = pbg.SceneStub(self._channel)
        self._grpc = grpc
        try:
            info = self._stub.GetCameraInfo(pb.Empty(), timeout=timeout_s)
        except grpc.RpcError as e:
            self._channel.close()
            raise SourceError(f"emulator scene service at {target} unreachable: {e.code().name} "
                              f"{e.details() or ''}".strip()) from None
        self.width, self.height, self.fps = info.width, info.height, info.fps
        self.table_corners_px = [(p.u, p.v) for p in info.table_corners_px]
        self.focal_px = info.focal_px or None  # pinhole intrinsics, where the emulator gives them
        self.principal_point = (info.principal_u, info.principal_v) if info.focal_px else None
        self.camera_height_cm = info.camera_height_cm or None
        self._stream: Any = None
        self._ring: Any = None  # RingReader, for encoding=shm (an emulator on this host)

    @property
    def request(self):
        """The FrameRequest this source sends (also for frames that come with a lockstep Advance)."""
        return self._request

    def calibration(self, name: str = "emulator"):
        """The virtual camera's calibration from its ground-truth corners and full intrinsics
        (parallax correction included): the operator's calibration step, done exactly."""
        from .calibration import calibrate_from_corners

        return calibrate_from_corners(self.table_corners_px, resolution=(self.width, self.height), source=self.url,
                                      name=name, focal_px=self.focal_px, principal_point=self.principal_point,
                                      camera_height_cm=self.camera_height_cm)

    def read(self) -> Frame | None:
        """The next frame; None once this source is closed or the emulator ends the stream it was
        asked for (status OK). The emulator is a live camera: a call that fails, or is cancelled by
        anything but this source's own close() (a server that shuts down cancels its calls), is a
        SourceError."""
        if self._closed:
            return None
        try:
            if self._mode == "stream":
                if self._stream is None:
                    self._stream = self._stub.StreamFrames(self._request)
                msg = next(self._stream, None)
                if msg is None:
                    return None
            else:
                msg = self._stub.GetFrame(self._request, timeout=self._timeout)
        except self._grpc.RpcError as e:
            if self._closed and e.code() == self._grpc.StatusCode.CANCELLED:
                return None
            code, details = e.code().name, e.details() or ""
            raise SourceError(f"emulator frame request to {self._target} failed: {code}"
                              + (f" {details}" if details.upper() != code else "")) from None
        return self.frame_of(msg)

    def frame_of(self, msg, borrow: bool = False) -> Frame:
        """A Frame from a neucf.scene.CameraFrame (pixels inline, or in the emulator's shared
        memory). ``borrow``: a shared-memory frame's pixels are used in place, not copied (see
        ``Frame.lease``); for a reader that is done with them before the emulator renders
        ``frame_ring.SLOTS`` more frames, as a lockstep runner is."""
        lease = None
        if msg.HasField("shared_memory"):
            img, lease = self._shared_pixels(msg, borrow)
            img = img.reshape(msg.height, msg.width, 3)
        else:
            img = decode_camera_frame(msg.width, msg.height, msg.encoding, msg.data)
        return Frame(img, float(msg.time_s), int(msg.index), lease)

    def discard_queued(self) -> None:
        """In stream mode, end the stream (its frames may have queued in transit); the next read
        starts a new one. Polled frames are rendered on request, so there is nothing to drop."""
        if self._stream is not None:
            self._stream.cancel()
            self._stream = None

    def _shared_pixels(self, msg, borrow: bool = False) -> tuple[np.ndarray, Optional[Callable[[], bool]]]:
        """The flat pixels of a shared-memory frame (a copy, or borrowed: a view and its lease)."""
        from ..frame_ring import RingReader

        slot = msg.shared_memory
        if slot.size != msg.width * msg.height * 3:
            raise SourceError(f"shared-memory frame has {slot.size} bytes, expected {msg.width}x{msg.height}x3")
        ring = self._ring = self._ring or RingReader()
        path, offset, index = slot.path, slot.offset, msg.index
        try:
            if not borrow:
                return ring.read(path, offset, slot.size, index), None
            return ring.view(path, offset, slot.size, index), lambda: ring.holds(path, offset, index)
        except OSError as e:
            raise SourceError(f"cannot open the emulator's shared frame memory {slot.path} ({e.strerror}): "
                              f"encoding=shm needs the emulator on this host; use encoding=raw") from None
        except LookupError as e:
            raise SourceError(str(e)) from None

    def close(self) -> None:
        self._closed = True
        if self._stream is not None:
            self._stream.cancel()
        if self._ring is not None:
            self._ring.close()
        self._channel.close()


# -- factory ---------------------------------------------------------------------------------

def source_factory(url: str) -> Callable[[], FrameSource]:
    """How ``url`` opens: its form and options are checked here and nothing is opened yet, so a
    command can refuse a bad source URL before it starts anything or writes a file."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme == "v4l2":
        if parts.netloc:
            raise ValueError(f"{url!r}: expected {V4L2_FORM} (three slashes)")
        opts = _options(url, parts.query, {"width": _SIZE, "height": _SIZE,
                                           "fps": _FPS, "fourcc": _four_chars}, V4L2_FORM)
        return functools.partial(V4L2Source, url, unquote(parts.path), **opts)
    if scheme == "file":
        if parts.netloc not in ("", "localhost"):
            raise ValueError(f"{url!r}: expected {FILE_FORM} (three slashes)")
        opts = _options(url, parts.query, {"fps": _FPS, "loop": _bool, "realtime": _bool}, FILE_FORM)
        return functools.partial(_open_file, url, unquote(parts.path), opts)
    if scheme == "emulator":
        if not parts.hostname or parts.port is None:
            raise ValueError(f"{url!r}: expected {EMULATOR_FORM}")
        opts = _options(url, parts.query, {"encoding": _one_of(*EMULATOR_ENCODINGS),
                                           "mode": _one_of(*EMULATOR_MODES), "timeout_s": _TIMEOUT},
                        EMULATOR_FORM)
        return functools.partial(EmulatorSource, url, f"{parts.hostname}:{parts.port}", **opts)
    raise ValueError(f"unknown frame source {url!r}; expected one of: {V4L2_FORM} | {FILE_FORM} | "
                     f"{EMULATOR_FORM}")


def open_source(url: str) -> FrameSource:
    """Open a frame source from its URL (see the module docstring for the forms)."""
    return source_factory(url)()


def read_image(path: str | Path) -> np.ndarray:
    """A BGR image file; a missing file is said as such (before OpenCV, which would print its own
    warning line to stderr beside the error). Either is InputFileError: bad input."""
    if not Path(path).is_file():
        raise InputFileError(f"no such image file: {path}")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputFileError(f"cannot read image {path} (not an image file OpenCV can decode)")
    return img


def read_one(url_or_path: str) -> Frame:
    """First frame of a source URL, or of an image file given as a plain path."""
    if "://" not in url_or_path:
        return Frame(read_image(url_or_path), 0.0, 0)
    with open_source(url_or_path) as src:
        f = src.read()
    if f is None:
        raise SourceError(f"{url_or_path!r} gave no frame")
    return f
