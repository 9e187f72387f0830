"""What an HDF5 file (or group) is: its type stamp, written and checked one way for every file type.

A stamp is two attributes, the type (e.g. "sportscap.trial") and the format version. The spelling of the two
attribute names is part of each format: the trial file uses anndata's `encoding-type`/`encoding-version`
(STAMP); older formats use one of LEGACY. Respelling a format's stamp is a format change (prior content
digests cover attribute names, older readers look for their spelling), so each `H5Format` keeps its own
`keys` and writers store exactly what they always stored; readers also accept the stamp in any known
spelling, so a format can move to STAMP with a version bump and still be read.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, MutableMapping

from core.errors import FormatVersionError, SportscapError, newer_version_error, unknown_version_error

__all__ = ["STAMP", "LEGACY", "H5Format", "write_stamp", "read_stamp", "check_stamp", "major_version"]

STAMP = ("encoding-type", "encoding-version")
LEGACY = (("encoding", "version"), ("format", "schema_version"), ("encoding_type", "encoding_version"))


def major_version(value: Any) -> int:
    """The major of a "MAJOR.MINOR" version string (formats whose minor versions stay readable)."""
    return int(str(value).split(".")[0])


@dataclass(frozen=True)
class H5Format:
    """One file type. kind: the type value; version: the value written, in the type the file stores it as
    (str "1", int 1, "1.0"); what: the file in words ("trial file"); keys: (type, version) attribute names;
    readable: the versions a reader reads, as `parse` returns them; noun: how messages name the version
    ("format version", "schema version")."""

    kind: str
    version: str | int
    what: str
    keys: tuple[str, str] = STAMP
    readable: tuple[int, ...] = (1,)
    parse: Callable[[Any], int] = int
    noun: str = "format"

    @property
    def readable_text(self) -> str:
        return ", ".join(f"{v}.x" if self.parse is major_version else str(v) for v in self.readable)


def write_stamp(attrs: MutableMapping, fmt: H5Format) -> None:
    """Stamp `attrs` (an h5py AttributeManager) with `fmt`: type first, then version, as every writer did."""
    attrs[fmt.keys[0]] = fmt.kind
    attrs[fmt.keys[1]] = fmt.version


def _text(value: Any) -> Any:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else value


def read_stamp(attrs: Mapping, keys: tuple[str, str] = STAMP) -> tuple[str | None, Any, tuple[str, str]]:
    """(type, version, the keys found) from `attrs` (h5py attributes or a dict of them): `keys` first, then
    every other known spelling; (None, None, keys) when no type attribute is there. The version is the raw
    value (bytes decoded), None when absent."""
    for pair in (keys, STAMP, *LEGACY):
        if pair[0] in attrs:
            return str(_text(attrs[pair[0]])), _text(attrs.get(pair[1])), pair
    return None, None, keys


def check_stamp(attrs: Mapping, fmt: H5Format, *, path: str | Path | None,
                format_error: type[SportscapError],
                version_error: type[FormatVersionError] = FormatVersionError) -> int:
    """The readable version (as `fmt.parse` gives it) of the file whose attributes are `attrs`; else
    `format_error` (another type, no readable version) or `version_error` (a version this sportscap does
    not read: newer ones with an upgrade hint), each naming `path`."""
    kind, found, keys = read_stamp(attrs, fmt.keys)
    if kind != fmt.kind:
        said = f"{keys[0]} {kind!r}" if kind is not None else f"no {fmt.keys[0]} attribute"
        raise format_error(f"not a {fmt.what} ({said}, expected {fmt.kind!r})", path=path)
    try:
        version = fmt.parse(found)
    except (TypeError, ValueError, OverflowError):
        raise format_error(f"{fmt.what} has no readable {keys[1]} ({found!r})", path=path) from None
    what = f"{fmt.what} {fmt.noun}"
    if version > max(fmt.readable):
        raise newer_version_error(what, found, fmt.readable_text, path=path, cls=version_error)
    if version not in fmt.readable:
        raise unknown_version_error(what, found, fmt.readable_text, path=path, cls=version_error)
    return version
