"""The local prior registry: a folder of immutable `name@version` artifacts that trainers pull from.

Layout (all files written atomically):
  <root>/<name>/<name>@<version>.h5               the artifact, never replaced once published
  <root>/<name>/<name>@<version>.json             its record: sha256 of the bytes, content digest, size, time
  <root>/<name>/<name>@<version>.deprecated.json  present once deprecated (reason, time); nothing is deleted
  <root>/<name>/.lock                             filelock serializing publishes of one name
  <root>/.incoming/                               artifacts being built, before they are published

A damaged record hides only itself: listings skip it with a warning naming the file, exact lookups of it
fail naming it, and `@latest` fails only when the damaged record could be the latest version.
Leftovers of killed writers (files in `.incoming/`, atomic-write temp files) older than
STALE_AFTER_S are removed at the next publish.

Publishing the same name@version again is a no-op when the bytes (or the content digest) are the same and
an error otherwise. The artifact is linked into place with `os.link` (core.atomic overwrite=False), so even
without the lock two racing publishers end with exactly one winner and no torn file.
"""
from __future__ import annotations

import json
import logging
import os
import re
import time
import uuid
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from filelock import FileLock

from core.atomic import atomic_write_bytes, atomic_write_text
from core.errors import MissingFileError, UserInputError
from core.identity import sha256_file
from core.paths import default_registry_dir
from core.timestamps import utc_now
from priors.artifact import check_name, output_file, parse_semver, read_artifact
from priors.errors import ArtifactIntegrityError, PriorNotFoundError, PublishConflictError, RegistryRecordError

log = logging.getLogger(__name__)

# A writer's temp file lives for the seconds between writing an artifact and publishing it; anything this old
# in .incoming (or an atomic-write .tmp beside the published files) was left by a killed process.
STALE_AFTER_S = 3600.0
MAX_RECORD_BYTES = 1 << 20  # a record is ~300 bytes
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_RECORD_TYPES = {"name": str, "version": str, "sha256": str, "content_digest": str, "size": int,
                 "published_utc": str, "representation": str}


@dataclass(frozen=True)
class Record:
    name: str
    version: str
    sha256: str
    content_digest: str
    size: int
    published_utc: str
    representation: str
    deprecated: str | None = None  # the reason, when deprecated

    @property
    def spec(self) -> str:
        return f"{self.name}@{self.version}"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DamagedRecord:
    """A record file that could not be read: where, why, and the version its file name claims ("" if none)."""

    path: Path | str  # a str is a URL (a remote registry's record)
    reason: str
    version: str

    def warning(self) -> str:
        return f"{self.path}: damaged registry record skipped ({self.reason})"


@dataclass(frozen=True)
class PublishResult:
    record: Record
    path: Path | str  # a str is a URL (a remote registry)
    status: str  # "published" | "unchanged"


def split_spec(spec: str) -> tuple[str, str]:
    """'diving@1.0.0' -> ('diving', '1.0.0'); 'diving@latest' -> ('diving', 'latest')."""
    name, sep, version = str(spec).partition("@")
    if not sep or not name or not version:
        raise UserInputError(f"'{spec}' is not NAME@VERSION (e.g. diving@1.0.0 or diving@latest)")
    check_name(name)
    if version != "latest":
        parse_semver(version)
    return name, version


class Registry:
    """A registry folder (default `core.paths.default_registry_dir()`)."""

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root) if root is not None else default_registry_dir()
        if self.root.exists() and not self.root.is_dir():
            raise UserInputError(f"registry {self.root} is a file, not a folder",
                                 hint="--registry (or $SPORTSCAP_REGISTRY) names the registry folder")

    def _paths(self, name: str, version: str) -> tuple[Path, Path, Path]:
        folder, stem = self.root / name, f"{name}@{version}"
        return folder / f"{stem}.h5", folder / f"{stem}.json", folder / f"{stem}.deprecated.json"

    # ------------------------------------------------------------------ publish
    def publish(self, path: str | Path) -> PublishResult:
        """Publish an artifact file (its name and version come from the file)."""
        art = read_artifact(path, verify=True)
        data = Path(path).read_bytes()
        sha = sha256_file(path)
        h5, rec_path, _ = self._paths(art.name, art.version)
        h5.parent.mkdir(parents=True, exist_ok=True)
        record = Record(art.name, art.version, sha, art.content_digest, len(data), utc_now(), art.representation)
        with FileLock(str(self.root / art.name / ".lock"), timeout=60):
            _remove_stale(h5.parent.glob(".*.tmp"))
            status = "published"
            try:
                atomic_write_bytes(h5, data, overwrite=False)
                os.chmod(h5, 0o444)  # published bytes are immutable; read-only guards against accidents
            except FileExistsError:
                status = "unchanged"
                if sha256_file(h5) != sha:
                    existing = read_artifact(h5, verify=False)
                    if existing.content_digest != art.content_digest:
                        raise PublishConflictError(
                            f"{art.name}@{art.version} is already published with other content "
                            f"({existing.content_digest[:19]}...); published versions are immutable",
                            path=h5, hint="publish under a new version (e.g. bump the patch number)")
            if rec_path.exists():
                record = self._load_record(rec_path)
            else:  # first publish, or a publish interrupted between the two writes
                record = Record(**{**record.to_dict(), "sha256": sha256_file(h5), "size": h5.stat().st_size})
                atomic_write_text(rec_path, json.dumps(record.to_dict(), indent=2, sort_keys=True) + "\n",
                                  overwrite=False)
        return PublishResult(record, h5, status)

    # ------------------------------------------------------------------ incoming
    def incoming_path(self, name: str, version: str) -> Path:
        """A fresh temp path in `<root>/.incoming/` for an artifact about to be published; stale leftovers
        of killed writers are removed first. The caller unlinks it after `publish`."""
        folder = self.root / ".incoming"
        folder.mkdir(parents=True, exist_ok=True)
        _remove_stale(folder.iterdir())
        return folder / f"{name}@{version}.{uuid.uuid4().hex}.h5"

    # ------------------------------------------------------------------ lookup
    def _load_record(self, rec_path: Path) -> Record:
        """The record at `rec_path`, checked field by field; RegistryRecordError naming the file otherwise."""
        def bad(reason: str) -> RegistryRecordError:
            return RegistryRecordError(f"damaged registry record: {reason}", path=rec_path,
                                       hint="restore it from a backup, or remove it and publish the artifact again")

        dep = Path(str(rec_path)[:-5] + ".deprecated.json")
        return parse_record(_read_capped(rec_path, bad), rec_path.name, rec_path.parent.name,
                            _read_capped(dep, bad) if dep.exists() else None, bad)

    def raw(self, rel: str) -> bytes | None:
        """The bytes of `<root>/<rel>` (a record, a deprecation note, an artifact), None when absent."""
        try:
            return (self.root / rel).read_bytes()
        except FileNotFoundError:
            return None

    def scan(self, name: str | None = None) -> tuple[list[Record], list[DamagedRecord]]:
        """(readable records sorted by name then semantic version, damaged record files), optionally of one
        name. A damaged record never hides the others."""
        if not self.root.is_dir():
            return [], []
        pattern = f"{name}/{name}@*.json" if name is not None else "*/*@*.json"
        out, damaged = [], []
        for rec_path in sorted(self.root.glob(pattern)):
            if rec_path.name.endswith(".deprecated.json"):
                continue
            try:
                out.append(self._load_record(rec_path))
            except RegistryRecordError as exc:
                version = rec_path.name[len(rec_path.parent.name) + 1:-5]
                try:
                    parse_semver(version)
                except UserInputError:
                    version = ""
                damaged.append(DamagedRecord(rec_path, exc.message.removeprefix("damaged registry record: "),
                                             version))
        return sorted(out, key=lambda r: (r.name, parse_semver(r.version))), damaged

    def records(self, name: str | None = None) -> list[Record]:
        """All readable published records (optionally of one name), sorted by name then semantic version;
        damaged ones are skipped with a logged warning naming the file (see `scan`)."""
        recs, damaged = self.scan(name)
        for d in damaged:
            log.warning(d.warning())
        return recs

    def resolve(self, spec: str) -> Record:
        """The record of 'name@version' or 'name@latest' (highest version that is not deprecated)."""
        name, version = split_spec(spec)
        recs, damaged = self.scan(name)
        if version == "latest":
            live = [r for r in recs if r.deprecated is None]
            best = parse_semver(live[-1].version) if live else None
            # a damaged record of a higher (or unknown) version may be the latest: never fall back silently
            blocking = [d for d in damaged if not d.version or best is None or parse_semver(d.version) > best]
            if blocking:  # name the one most likely to be the latest: no readable version, else the highest
                d = max(blocking, key=lambda b: (not b.version, parse_semver(b.version) if b.version else ()))
                raise RegistryRecordError(**located(f"damaged registry record ({d.reason}), so {name}@latest is "
                                                   "unknown", d.path),
                                          hint="restore the record, or ask for an exact version")
            for d in damaged:
                log.warning(d.warning())
            if not live:
                raise PriorNotFoundError(f"no live version of prior '{name}' in registry {self.root}"
                                         + (" (all deprecated)" if recs else ""))
            return live[-1]
        for r in recs:
            if r.version == version:
                return r
        for d in damaged:
            if d.version == version:
                return self._load_record(d.path)  # raises, naming the file and why
        have = ", ".join(r.version for r in recs) or "none"
        raise PriorNotFoundError(f"prior {name}@{version} is not in registry {self.root} (versions: {have})")

    def path(self, spec: str, *, check: bool = True) -> Path:
        """Path of the published file of `spec`; with `check` its bytes are verified against the record."""
        rec = self.resolve(spec)
        h5 = self._paths(rec.name, rec.version)[0]
        if not h5.is_file():
            raise MissingFileError(f"registry record {rec.spec} has no artifact file", path=h5)
        if check and sha256_file(h5) != rec.sha256:
            raise ArtifactIntegrityError(f"{rec.spec}: file bytes do not match the published sha256 "
                                         f"{rec.sha256[:12]}; the file was modified", path=h5,
                                         hint="restore it from a backup; published artifacts are immutable")
        return h5

    # ------------------------------------------------------------------ actions
    def pull(self, spec: str, to: str | Path) -> Path:
        """Copy the verified artifact of `spec` to folder `to` as <name>@<version>.h5; returns the new path."""
        to = Path(to)
        h5 = self.path(spec, check=True)
        read_artifact(h5, verify=True)  # the content digest too, not just the bytes
        return copy_pulled(h5.read_bytes(), to / h5.name)

    def deprecate(self, spec: str, reason: str) -> Record:
        """Mark `spec` deprecated (it stays pullable by exact version; `@latest` skips it)."""
        if not reason or not reason.strip():
            raise UserInputError("--reason must say why the version is deprecated")
        rec = self.resolve(spec)
        _, _, dep = self._paths(rec.name, rec.version)
        atomic_write_text(dep, json.dumps({"reason": reason.strip(), "deprecated_utc": utc_now()}, indent=2) + "\n")
        return self.resolve(rec.spec)


def copy_pulled(data: bytes, dest: Path) -> Path:
    """Write a verified artifact's bytes to `dest` (folder/<name>@<version>.h5) for `priors pull --to`: an
    identical file already there is kept, a folder that is a file is refused."""
    with output_file(dest, "pulled artifact"):
        if dest.parent.is_file():
            raise UserInputError(f"--to {dest.parent} is a file; it names the folder to copy the artifact into")
        if dest.is_file() and dest.read_bytes() == data:
            return dest
        atomic_write_bytes(dest, data)
    return dest


def located(message: str, where: Path | str) -> dict:
    """`message=..., path=...` of an error about `where`: a Path goes in the error's path, a URL (which a
    Path would mangle: 's3://b' -> 's3:/b') leads the message."""
    if isinstance(where, Path):
        return {"message": message, "path": where}
    return {"message": f"{where}: {message}", "path": None}


def _read_capped(path: Path, bad) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(MAX_RECORD_BYTES + 1)
    except OSError as exc:
        raise bad(f"cannot read it ({exc.strerror or exc})") from None


def _decode_json(raw: bytes, bad):
    if len(raw) > MAX_RECORD_BYTES:
        raise bad(f"larger than {MAX_RECORD_BYTES} bytes")
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise bad("not UTF-8 text") from None
    except RecursionError:
        raise bad("JSON nested too deeply") from None
    except ValueError as exc:
        raise bad(f"not valid JSON ({exc})") from None


def parse_record(raw: bytes, file_name: str, folder_name: str, deprecated_raw: bytes | None, bad) -> Record:
    """A record from the bytes of `<folder_name>/<file_name>` (and of its `.deprecated.json`, None when there
    is none), checked field by field; `bad(reason)` makes the error. Local and remote registries share it."""
    data = _decode_json(raw, bad)
    if not isinstance(data, dict):
        raise bad("not a JSON object")
    data.pop("deprecated", None)
    missing = sorted(set(_RECORD_TYPES) - set(data))
    extra = sorted(set(data) - {f.name for f in fields(Record)})
    if missing or extra:
        raise bad(f"missing {', '.join(missing)}" if missing else f"unexpected keys {', '.join(extra)}")
    for key, kind in _RECORD_TYPES.items():
        if type(data[key]) is not kind:
            raise bad(f"{key} is {json.dumps(data[key])[:40]}, not a {kind.__name__}")
    if f"{data['name']}@{data['version']}.json" != file_name or data["name"] != folder_name:
        raise bad(f"it says {data['name']}@{data['version']}, its file name says otherwise")
    try:
        parse_semver(data["version"])
    except UserInputError:
        raise bad(f"version {data['version']!r} is not semantic") from None
    if not _SHA256.match(data["sha256"]) or data["size"] < 0:
        raise bad("sha256 is not 64 hex digits or size is negative")
    reason = None
    if deprecated_raw is not None:
        note = _decode_json(deprecated_raw, bad)
        if not isinstance(note, dict) or not isinstance(note.get("reason"), str):
            raise bad(f"{file_name[:-5]}.deprecated.json has no reason")
        reason = note["reason"]
    return Record(**data, deprecated=reason)


def _remove_stale(paths) -> None:
    """Remove the plain files among `paths` last modified more than STALE_AFTER_S ago."""
    cutoff = time.time() - STALE_AFTER_S
    for p in paths:
        try:
            if p.is_file() and not p.is_symlink() and p.stat().st_mtime < cutoff:
                p.unlink()
                log.info("removed leftover %s", p)
        except OSError:  # another publisher removed it first, or it is not ours to remove
            pass


__all__ = ["Record", "DamagedRecord", "PublishResult", "Registry", "parse_record", "split_spec", "STALE_AFTER_S"]
