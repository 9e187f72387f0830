"""User-error types. The CLI prints any `SportscapError` as one line and exits with `exit_code`.

Programming errors stay ordinary exceptions (tracebacks); everything a user can cause with bad input,
a missing file or a wrong name is a subclass of `SportscapError` whose message names the value, the file
and, where there is one, the fix.
"""
from __future__ import annotations

from pathlib import Path


class SportscapError(Exception):
    """Base of every error a user can cause. `str(err)` is the one-line message the CLI prints."""

    exit_code: int = 1

    def __init__(self, message: str, *, path: str | Path | None = None, hint: str | None = None):
        self.message = " ".join(str(message).split())  # one line, whatever the caller passed
        self.path = Path(path) if path is not None else None
        self.hint = hint
        super().__init__(self.message)

    def __str__(self) -> str:
        parts = []
        if self.path is not None:
            parts.append(f"{self.path}: ")
        parts.append(self.message)
        if self.hint:
            parts.append(f" ({' '.join(self.hint.split())})")
        return "".join(parts)


class UserInputError(SportscapError):
    """A value given by the user is out of range or malformed (exit code 2, like a usage error)."""

    exit_code = 2


class MissingFileError(SportscapError):
    """A file or folder the user named does not exist or cannot be read."""


class NotFoundError(SportscapError):
    """A named thing (trial id, prior name@version, body model) does not exist."""


class FormatVersionError(SportscapError):
    """A file's format version is one this sportscap does not read (usually: a newer sportscap wrote it).

    Each stage's version error derives from it and from the stage's format error, so
    `except FormatVersionError` catches every such refusal and the stage's own `except` keeps working."""


def newer_version_error(what: str, found, readable: str, *, path: str | Path | None,
                        cls: type[FormatVersionError] = FormatVersionError) -> FormatVersionError:
    """The one refusal of a file (or record) `what` whose version `found` is newer than the `readable` ones."""
    return cls(f"{what} version {found} is not supported: it is newer than this sportscap, which reads {readable}",
               path=path, hint="upgrade sportscap")


def unknown_version_error(what: str, found, readable: str, *, path: str | Path | None,
                          cls: type[FormatVersionError] = FormatVersionError) -> FormatVersionError:
    """A version that is not newer but still not readable (0, negative, a withdrawn one)."""
    return cls(f"{what} version {found} is not supported: this sportscap reads {readable}", path=path)
