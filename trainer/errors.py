"""Errors the trainer raises for things a user can cause (bad dataset, mismatched checkpoint, bad option)."""
from __future__ import annotations

from core.errors import MissingFileError, SportscapError, UserInputError

__all__ = ["CheckpointMismatchError", "DatasetFormatError", "TrainerError", "MissingFileError", "UserInputError"]


class TrainerError(SportscapError):
    """Base of the trainer's user errors."""


class DatasetFormatError(TrainerError):
    """A paired dataset is damaged, of an unknown format version, or inconsistent with the prior."""


class CheckpointMismatchError(TrainerError):
    """A checkpoint was made with another prior, body model or dataset than the one asked for."""
