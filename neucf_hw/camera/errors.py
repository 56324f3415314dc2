"""Camera errors: one small hierarchy. A bad argument is a plain ValueError."""
from __future__ import annotations


class CameraError(Exception):
    """Base class of everything the camera package raises on purpose."""


class SourceError(CameraError):
    """A frame source could not be opened or read."""


class CameraNotFoundError(SourceError):
    """The camera device named in the URL does not exist."""


class InputFileError(SourceError, ValueError):
    """An image, video or folder of images given as input is missing or cannot be decoded: bad input
    (exit 2), as a bad calibration file is."""


class TableNotFoundError(CameraError):
    """Automatic corner finding found no table quadrilateral."""


class CalibrationError(CameraError, ValueError):
    """A calibration file is unreadable or a field is invalid; the message names the field."""


class ArmCalibrationError(CameraError):
    """calibrate-arm cannot give a placement it can vouch for; the message says why and what to do."""


class MarkerNotSeenError(ArmCalibrationError):
    """The camera never found the arm's marker."""


class TooFewPointsError(ArmCalibrationError):
    """Fewer than three points are left to fit."""


class CollinearPointsError(ArmCalibrationError):
    """The points lie on a line: the table could not be told from its mirror image."""


class CameraMismatchError(ArmCalibrationError):
    """The camera's frames do not match the calibration file (another camera, or it has moved)."""


class PoorFitError(ArmCalibrationError):
    """The points do not fit one placement of the table (residuals or scale out of bounds)."""
