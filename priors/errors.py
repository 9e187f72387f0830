"""Errors of the priors stage. Every one is a `SportscapError`: one line naming the value, the file and the fix."""
from __future__ import annotations

from core.errors import NotFoundError, SportscapError, UserInputError
from core.errors import FormatVersionError


class PriorError(SportscapError):
    """A prior cannot be built, read or used as asked."""


class TaxonomyError(UserInputError):
    """A sub-motion label is not in the sport's taxonomy, or a taxonomy file is malformed."""


class ArtifactFormatError(PriorError):
    """A file is not a prior artifact, or is damaged."""


class ArtifactVersionError(ArtifactFormatError, FormatVersionError):
    """An artifact's schema version is unknown to this reader (written by a newer sportscap)."""


class ArtifactIntegrityError(PriorError):
    """An artifact's bytes or content digest do not match what was published (tampered or corrupted)."""


class RegistryRecordError(PriorError):
    """A registry record file (`name@version.json` or its `.deprecated.json`) is damaged or inconsistent."""


class PublishConflictError(PriorError):
    """`name@version` is already published with other content; published versions are immutable."""


class RegistryUnreachableError(PriorError):
    """A registry URL (s3://, https://) cannot be reached and the local cache cannot answer instead."""


class PriorNotFoundError(NotFoundError):
    """No prior `name@version` in the registry."""


class IncompatibleBodyModelError(PriorError):
    """A prior was built for another body model or representation than the one it is used with."""


__all__ = [
    "PriorError",
    "TaxonomyError",
    "ArtifactFormatError",
    "ArtifactVersionError",
    "ArtifactIntegrityError",
    "PublishConflictError",
    "RegistryRecordError",
    "RegistryUnreachableError",
    "PriorNotFoundError",
    "IncompatibleBodyModelError",
]
