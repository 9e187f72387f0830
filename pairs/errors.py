"""Errors of the paired-dataset stage; each is a `SportscapError`, so the CLI prints it in one line."""
from __future__ import annotations

from core.errors import FormatVersionError, SportscapError

__all__ = ["DatasetFormatError", "DatasetVersionError"]


class DatasetFormatError(SportscapError):
    """A paired dataset is damaged, of an unknown format version, or inconsistent with the prior."""


class DatasetVersionError(DatasetFormatError, FormatVersionError):
    """A paired dataset's format version is not one this sportscap reads."""
