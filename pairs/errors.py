"""Errors of the paired-dataset stage; each is a `SportscapError`, so the CLI prints it in one line."""
from __future__ import annotations

from core.errors import SportscapError

__all__ = ["DatasetFormatError"]


class DatasetFormatError(SportscapError):
    """A paired dataset is damaged, of an unknown format version, or inconsistent with the prior."""
