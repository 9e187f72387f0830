"""Errors the trainer raises for things a user can cause (bad dataset, mismatched checkpoint, bad option)."""
from __future__ import annotations

from core.errors import MissingFileError, SportscapError, UserInputError
from core.errors import FormatVersionError

__all__ = ["CheckpointMismatchError", "CheckpointVersionError", "DatasetFormatError", "DatasetVersionError", "TrainerError",
           "MissingFileError", "UserInputError"]


class TrainerError(SportscapError):
    """Base of the trainer's user errors."""


class DatasetFormatError(TrainerError):
    """A paired dataset is damaged, of an unknown format version, or inconsistent with the prior."""


class DatasetVersionError(DatasetFormatError, FormatVersionError):
    """A paired dataset's format version is not one this sportscap reads."""


class CheckpointVersionError(TrainerError, FormatVersionError):
    """A checkpoint's format version is newer than this sportscap reads."""


class CheckpointMismatchError(TrainerError):
    """A checkpoint was made with another prior, body model or dataset than the one asked for."""
