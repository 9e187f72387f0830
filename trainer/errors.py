"""Errors the trainer raises for things a user can cause (mismatched checkpoint, bad option); a bad paired
dataset is `pairs.errors.DatasetFormatError`."""
from __future__ import annotations

from core.errors import MissingFileError, SportscapError, UserInputError
from core.errors import FormatVersionError

__all__ = ["CheckpointMismatchError", "CheckpointVersionError", "TrainerError", "MissingFileError", "UserInputError"]


class TrainerError(SportscapError):
    """Base of the trainer's user errors."""


class CheckpointVersionError(TrainerError, FormatVersionError):
    """A checkpoint's format version is newer than this sportscap reads."""


class CheckpointMismatchError(TrainerError):
    """A checkpoint was made with another prior, body model or dataset than the one asked for."""
