"""Camera errors: one small hierarchy. A bad argument is a plain ValueError."""
from __future__ import annotations


class CameraError(Exception):
    """Base class of everything the camera package raises on purpose."""


class SourceError(CameraError):
    """A frame source could not be opened or read."""


class CameraNotFoundError(SourceError):
    """The camera device named in the URL does not exist."""


class TableNotFoundError(CameraError):
    """Automatic corner finding found no table quadrilateral."""


class CalibrationError(CameraError, ValueError):
    """A calibration file is unreadable or a field is invalid; the message names the field."""
