"""The local prior registry: a folder of immutable `name@version` artifacts that trainers pull from.

Layout (all files written atomically):
  <root>/<name>/<name>@<version>.h5               the artifact, never replaced once published
  <root>/<name>/<name>@<version>.json             its record: sha256 of the bytes, content digest, size, time
  <root>/<name>/<name>@<version>.deprecated.json  present once deprecated (reason, time); nothing is deleted
  <root>/<name>/.lock                             filelock serializing publishes of one name

Publishing the same name@version again is a no-op when the bytes (or the content digest) are the same and
an error otherwise. The artifact is linked into place with `os.link` (core.atomic overwrite=False), so even
without the lock two racing publishers end with exactly one winner and no torn file.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from filelock import FileLock

from core.atomic import atomic_write_bytes, atomic_write_text
from core.errors import MissingFileError, UserInputError
from core.paths import default_registry_dir
from priors.artifact import check_name, file_sha256, parse_semver, read_artifact
from priors.errors import ArtifactIntegrityError, PriorNotFoundError, PublishConflictError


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
class PublishResult:
    record: Record
    path: Path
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


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


class Registry:
    """A registry folder (default `core.paths.default_registry_dir()`)."""

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root) if root is not None else default_registry_dir()

    def _paths(self, name: str, version: str) -> tuple[Path, Path, Path]:
        folder, stem = self.root / name, f"{name}@{version}"
        return folder / f"{stem}.h5", folder / f"{stem}.json", folder / f"{stem}.deprecated.json"

    # ------------------------------------------------------------------ publish
    def publish(self, path: str | Path) -> PublishResult:
        """Publish an artifact file (its name and version come from the file)."""
        art = read_artifact(path, verify=True)
        data = Path(path).read_bytes()
        sha = file_sha256(path)
        h5, rec_path, _ = self._paths(art.name, art.version)
        h5.parent.mkdir(parents=True, exist_ok=True)
        record = Record(art.name, art.version, sha, art.content_digest, len(data), _now(), art.representation)
        with FileLock(str(self.root / art.name / ".lock"), timeout=60):
            status = "published"
            try:
                atomic_write_bytes(h5, data, overwrite=False)
                os.chmod(h5, 0o444)  # published bytes are immutable; read-only guards against accidents
            except FileExistsError:
                status = "unchanged"
                if file_sha256(h5) != sha:
                    existing = read_artifact(h5, verify=False)
                    if existing.content_digest != art.content_digest:
                        raise PublishConflictError(
                            f"{art.name}@{art.version} is already published with other content "
                            f"({existing.content_digest[:19]}...); published versions are immutable",
                            path=h5, hint="publish under a new version (e.g. bump the patch number)")
            if rec_path.exists():
                record = self._load_record(rec_path)
            else:  # first publish, or a publish interrupted between the two writes
                record = Record(**{**record.to_dict(), "sha256": file_sha256(h5), "size": h5.stat().st_size})
                atomic_write_text(rec_path, json.dumps(record.to_dict(), indent=2, sort_keys=True) + "\n",
                                  overwrite=False)
        return PublishResult(record, h5, status)

    # ------------------------------------------------------------------ lookup
    def _load_record(self, rec_path: Path) -> Record:
        data = json.loads(rec_path.read_text(encoding="utf-8"))
        data.pop("deprecated", None)
        dep = Path(str(rec_path)[:-5] + ".deprecated.json")
        reason = json.loads(dep.read_text(encoding="utf-8"))["reason"] if dep.exists() else None
        return Record(**data, deprecated=reason)

    def records(self, name: str | None = None) -> list[Record]:
        """All published records (optionally of one name), sorted by name then semantic version."""
        if not self.root.is_dir():
            return []
        out = []
        for rec_path in sorted(self.root.glob("*/*@*.json")):
            if rec_path.name.endswith(".deprecated.json"):
                continue
            rec = self._load_record(rec_path)
            if name is None or rec.name == name:
                out.append(rec)
        return sorted(out, key=lambda r: (r.name, parse_semver(r.version)))

    def resolve(self, spec: str) -> Record:
        """The record of 'name@version' or 'name@latest' (highest version that is not deprecated)."""
        name, version = split_spec(spec)
        recs = self.records(name)
        if version == "latest":
            live = [r for r in recs if r.deprecated is None]
            if not live:
                raise PriorNotFoundError(f"no live version of prior '{name}' in registry {self.root}"
                                         + (" (all deprecated)" if recs else ""))
            return live[-1]
        for r in recs:
            if r.version == version:
                return r
        have = ", ".join(r.version for r in recs) or "none"
        raise PriorNotFoundError(f"prior {name}@{version} is not in registry {self.root} (versions: {have})")

    def path(self, spec: str, *, check: bool = True) -> Path:
        """Path of the published file of `spec`; with `check` its bytes are verified against the record."""
        rec = self.resolve(spec)
        h5 = self._paths(rec.name, rec.version)[0]
        if not h5.is_file():
            raise MissingFileError(f"registry record {rec.spec} has no artifact file", path=h5)
        if check and file_sha256(h5) != rec.sha256:
            raise ArtifactIntegrityError(f"{rec.spec}: file bytes do not match the published sha256 "
                                         f"{rec.sha256[:12]}; the file was modified", path=h5,
                                         hint="restore it from a backup; published artifacts are immutable")
        return h5

    # ------------------------------------------------------------------ actions
    def pull(self, spec: str, to: str | Path) -> Path:
        """Copy the verified artifact of `spec` to folder `to` as <name>@<version>.h5; returns the new path."""
        h5 = self.path(spec, check=True)
        read_artifact(h5, verify=True)  # the content digest too, not just the bytes
        dest = Path(to) / h5.name
        data = h5.read_bytes()
        if dest.exists() and dest.read_bytes() == data:
            return dest
        atomic_write_bytes(dest, data)
        return dest

    def deprecate(self, spec: str, reason: str) -> Record:
        """Mark `spec` deprecated (it stays pullable by exact version; `@latest` skips it)."""
        if not reason or not reason.strip():
            raise UserInputError("--reason must say why the version is deprecated")
        rec = self.resolve(spec)
        _, _, dep = self._paths(rec.name, rec.version)
        atomic_write_text(dep, json.dumps({"reason": reason.strip(), "deprecated_utc": _now()}, indent=2) + "\n")
        return self.resolve(rec.spec)


__all__ = ["Record", "PublishResult", "Registry", "split_spec"]
