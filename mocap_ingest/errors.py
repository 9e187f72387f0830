"""Domain errors of mocap_ingest (all `SportscapError`s: one line naming the file and the problem)."""
from __future__ import annotations

from core.errors import NotFoundError, SportscapError, UserInputError
from core.errors import FormatVersionError

__all__ = ["AnnotationError", "C3DFormatError", "ManifestError", "ManifestVersionError", "StoreError",
           "StoreVersionError", "NotFoundError"]


class C3DFormatError(SportscapError):
    """A C3D file cannot be read or holds nothing usable (damaged, truncated, markerless, no rate, ...)."""


class ManifestError(UserInputError):
    """A session.toml is malformed or inconsistent (exit code 2: the user wrote it)."""


class AnnotationError(UserInputError):
    """A per-trial annotation file is malformed (bad columns, overlapping or out-of-range intervals)."""


class StoreError(SportscapError):
    """The lab store is damaged or inconsistent (verify failed, missing object, bad catalog)."""


class StoreVersionError(StoreError, FormatVersionError):
    """A store or array file has a format version this sportscap does not know."""


class ManifestVersionError(ManifestError, FormatVersionError):
    """A session.toml says a manifest version this sportscap does not read (exit code 2, as ManifestError)."""
