"""Domain errors of the capture stage; each is a `SportscapError`, so the CLI prints it in one line."""
from __future__ import annotations

from core.errors import SportscapError, UserInputError
from core.errors import FormatVersionError


class CaptureError(SportscapError):
    """Base of capture-stage errors."""


class ProtocolError(CaptureError):
    """A sync-box line that breaks the line protocol (framing, checksum, field syntax, unknown verb)."""


class SyncBoxError(CaptureError):
    """The sync box refused a command, timed out, or speaks an incompatible protocol version."""


class BoxRefusedError(SyncBoxError):
    """The sync box answered a command with NAK (wrong state, bad arguments): it did not carry it out."""


class BoxDisconnectedError(SyncBoxError):
    """The serial link to the sync box went away (cable pulled, box reset) and did not come back."""


class CameraError(CaptureError):
    """A camera or video file cannot be opened, read or written."""


class CalibrationError(CaptureError):
    """A calibration that cannot be computed or is not good enough (too few views, RMS over the limit)."""


class CameraFileError(CaptureError):
    """A camera JSON file that is malformed or of an unknown format version."""


class CameraFileVersionError(CameraFileError, FormatVersionError):
    """A camera JSON file of a format version newer than this sportscap reads."""


class AlignmentError(CaptureError):
    """A sync log or frame-stamp file from which video frames cannot be mapped to mocap frames."""


class SyncLogVersionError(AlignmentError, FormatVersionError):
    """A sync log of a format version newer than this sportscap reads."""


class BoardSpecError(UserInputError):
    """A ChArUco board description that is malformed (e.g. '7x5:0.04:0.03:DICT_5X5_100')."""


__all__ = [
    "AlignmentError",
    "BoardSpecError",
    "BoxDisconnectedError",
    "BoxRefusedError",
    "CalibrationError",
    "CameraError",
    "CameraFileError",
    "CameraFileVersionError",
    "CaptureError",
    "ProtocolError",
    "SyncBoxError",
    "SyncLogVersionError",
]
