"""A registry that is a URL: `s3://BUCKET/PREFIX` (read-write) or `https://HOST/PATH` (a read-only mirror),
through fsspec, with a local cache so trainers work offline once they have pulled.

The remote layout is the local one (`priors.registry`): `<name>/<name>@<version>.h5`, its `.json` record, its
`.deprecated.json`. Publishing keeps the local rules without a lock: the artifact object is created with a
conditional PUT (`If-None-Match: *`, s3fs `pipe_file(mode="create")`), so of two publishers racing for one
name@version exactly one creates it; the other sees it exists and is "unchanged" (same content) or refused
(other content). Nothing is deleted; a deprecation is one more object. Endpoint and credentials come the usual
way (AWS_ENDPOINT_URL_S3 / AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID..., ~/.aws/config profiles), never from files
of ours. An https mirror (`mirror()` writes one) lists its records in `index.json`, since a static web
server need not list folders.

The cache (`core.paths.default_cache_dir()/priors`):
  artifacts/<content digest hex>.h5           verified bytes, shared by every registry holding that content
  registries/<slug>-<hash of the URL>/...     the records seen at that URL, in the registry layout
An artifact is used only after its bytes match the record's sha256 and its recomputed content digest matches
the record's; a record that changed at the remote since it was cached is refused (published versions are
immutable). When the remote cannot be reached the cache answers, and a `@latest` resolved that way says so.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import uuid
from pathlib import Path
from urllib.parse import urlsplit

from core.atomic import atomic_write_bytes
from core.errors import UserInputError
from core.identity import sha256_file
from core.paths import default_cache_dir, slug
from core.timestamps import utc_now
from priors.artifact import parse_semver, read_artifact
from priors.errors import (ArtifactIntegrityError, PriorError, PriorNotFoundError, PublishConflictError,
                           RegistryRecordError, RegistryUnreachableError)
from priors.registry import DamagedRecord, PublishResult, Record, Registry, copy_pulled, parse_record, split_spec

log = logging.getLogger(__name__)

INDEX = "index.json"
INDEX_FORMAT = "sportscap-registry-index"
INDEX_VERSION = 1
SCHEMES = ("s3", "http", "https")
_S3_CONFIG = {"connect_timeout": 10, "read_timeout": 60}
_S3_ATTEMPTS = 3  # unless $AWS_MAX_ATTEMPTS says otherwise (botocore's own setting)


def _rels(name: str, version: str) -> tuple[str, str, str]:
    stem = f"{name}/{name}@{version}"
    return f"{stem}.h5", f"{stem}.json", f"{stem}.deprecated.json"


def open_registry(location: str | Path | None = None) -> Registry:
    """The registry at `location`: a folder or file:// URL (`Registry`), s3://BUCKET/PREFIX or an https://
    mirror (`priors.remote.RemoteRegistry`); None is $SPORTSCAP_REGISTRY (which may be a URL) or the per-user
    folder."""
    if location is None:
        location = os.environ.get("SPORTSCAP_REGISTRY") or None
    if isinstance(location, Registry):
        return location
    text = None if location is None else str(location)
    if text is not None and "://" in text:
        scheme, _, rest = text.partition("://")
        if scheme == "file":
            if rest.startswith("/") or rest == "":  # file:///abs/path (host part empty)
                return Registry(Path(rest or "/"))
            raise UserInputError(f"registry URL {text}: a file:// URL needs an absolute path (file:///srv/registry)")
        return RemoteRegistry(text)
    return Registry(location)


class _Unreachable(Exception):
    """Internal: the remote did not answer (connection refused, DNS, timeout)."""


def _unreachable_types() -> tuple[type[BaseException], ...]:
    kinds: list[type[BaseException]] = [OSError, TimeoutError]
    try:
        from botocore.exceptions import BotoCoreError
        kinds.append(BotoCoreError)
    except ImportError:
        pass
    try:
        from aiohttp import ClientError
        kinds.append(ClientError)
    except ImportError:
        pass
    return tuple(kinds)


class RemoteRegistry(Registry):
    """A registry at a URL. `path(spec)` gives a verified local file from the cache (downloading it first)."""

    def __init__(self, url: str, *, cache: str | Path | None = None):
        parts = urlsplit(url)
        if parts.scheme not in SCHEMES:
            raise UserInputError(f"registry URL {url}: scheme '{parts.scheme}' is not supported "
                                 "(use a folder, file://, s3://BUCKET/PREFIX or an https:// mirror)")
        if not parts.netloc:
            raise UserInputError(f"registry URL {url} names no {'bucket' if parts.scheme == 's3' else 'host'}")
        self.url = url.rstrip("/")
        self.root = self.url  # what messages name
        self.scheme = parts.scheme
        self.read_only = parts.scheme != "s3"
        cache_root = Path(cache) if cache is not None else default_cache_dir() / "priors"
        self.cache = PriorCache(cache_root, self.url)
        if self.scheme == "s3":
            try:
                import s3fs
            except ImportError:
                raise UserInputError(f"registry {self.url} needs s3fs (pip install 'sportscap[remote]')") from None
            # fresh instance and no listing cache: another machine's publish must be seen at once
            self.fs = s3fs.S3FileSystem(skip_instance_cache=True, use_listings_cache=False,
                                        config_kwargs={**_S3_CONFIG, "retries": {"max_attempts": int(
                                            os.environ.get("AWS_MAX_ATTEMPTS") or _S3_ATTEMPTS)}})
            self.base = (parts.netloc + parts.path).rstrip("/")
        else:
            try:
                from fsspec.implementations.http import HTTPFileSystem
            except ImportError:
                raise UserInputError(f"registry {self.url} needs fsspec and aiohttp (pip install "
                                     "'sportscap[remote]')") from None
            self.fs = HTTPFileSystem(skip_instance_cache=True, use_listings_cache=False)
            self.base = self.url

    # ------------------------------------------------------------------ transport
    def _url(self, rel: str) -> str:
        return f"{self.base}/{rel}"

    def where(self, rel: str) -> str:
        return f"{self.url}/{rel}"

    def _call(self, fn, *args, **kwargs):
        """fn(*args) with the remote's failures sorted: FileNotFoundError and FileExistsError pass through,
        access refused is a PriorError, no answer is `_Unreachable`."""
        try:
            return fn(*args, **kwargs)
        except (FileNotFoundError, FileExistsError):
            raise
        except PermissionError as exc:
            raise PriorError(f"registry {self.url}: access denied ({exc})",
                             hint="check the credentials (AWS_PROFILE, AWS_ACCESS_KEY_ID, ...)") from None
        except _unreachable_types() as exc:
            if type(exc).__name__ == "NoCredentialsError":
                raise PriorError(f"registry {self.url}: no S3 credentials found",
                                 hint="set AWS_PROFILE or AWS_ACCESS_KEY_ID/AWS_SECRET_ACCESS_KEY") from None
            raise _Unreachable(" ".join(str(exc).split()) or type(exc).__name__) from None

    def raw(self, rel: str) -> bytes | None:
        try:
            return self._call(self.fs.cat_file, self._url(rel))
        except FileNotFoundError:
            return None

    def _listing(self, name: str | None) -> list[str]:
        """Relative paths of the record files (and deprecation notes) of `name` (or of every name)."""
        if self.scheme == "s3":
            pattern = f"{name}/{name}@*.json" if name is not None else "*/*@*.json"
            found = self._call(self.fs.glob, self._url(pattern))
            return sorted(p[len(self.base) + 1:] for p in found)
        raw = self.raw(INDEX)
        if raw is None:
            raise PriorError(f"registry {self.url} has no {INDEX}; an https registry is a mirror that "
                             "`sportscap priors mirror --to DIR` wrote")
        try:
            index = json.loads(raw.decode("utf-8"))
            assert index["format"] == INDEX_FORMAT and isinstance(index["files"], list)
            files = [str(f) for f in index["files"]]
        except (ValueError, UnicodeDecodeError, KeyError, TypeError, AssertionError):
            raise RegistryRecordError(f"{self.where(INDEX)}: not a registry index") from None
        if index.get("version") != INDEX_VERSION:
            raise RegistryRecordError(f"{self.where(INDEX)}: index version {index.get('version')} is not "
                                      f"supported (this sportscap reads {INDEX_VERSION})", hint="upgrade sportscap")
        return sorted(f for f in files if name is None or f.startswith(f"{name}/{name}@"))

    # ------------------------------------------------------------------ lookup
    def _remote_scan(self, name: str | None) -> tuple[list[Record], list[DamagedRecord]]:
        listing = self._listing(name)
        deps = {f for f in listing if f.endswith(".deprecated.json")}
        out, damaged = [], []
        for rel in listing:
            if rel in deps or rel.count("/") != 1:
                continue
            folder, file_name = rel.split("/")
            where = self.where(rel)

            def bad(reason: str, where=where) -> RegistryRecordError:
                return RegistryRecordError(f"{where}: damaged registry record: {reason}",
                                           hint="restore it, or publish the artifact again")
            dep_rel = rel[:-5] + ".deprecated.json"
            try:
                raw = self.raw(rel)
                if raw is None:
                    continue  # listed a moment ago, gone now: nothing to resolve
                rec = parse_record(raw, file_name, folder, self.raw(dep_rel) if dep_rel in deps else None, bad)
                out.append(rec)
            except RegistryRecordError as exc:
                version = file_name[len(folder) + 1:-5]
                try:
                    parse_semver(version)
                except UserInputError:
                    version = ""
                reason = exc.message.split("damaged registry record: ", 1)[-1]
                damaged.append(DamagedRecord(where, reason, version))
        return sorted(out, key=lambda r: (r.name, parse_semver(r.version))), damaged

    def scan(self, name: str | None = None) -> tuple[list[Record], list[DamagedRecord]]:
        """The records at the URL; when it cannot be reached, the records this machine has cached from it."""
        try:
            recs, damaged = self._remote_scan(name)
        except _Unreachable as exc:
            self.offline_reason = str(exc)
            return self.cache.registry.scan(name)
        self.offline_reason = None
        return recs, damaged

    def _load_record(self, where) -> Record:
        """A damaged record's error (resolve calls it to raise, naming the URL)."""
        rel = str(where)[len(self.url) + 1:]
        folder, file_name = rel.split("/", 1)

        def bad(reason: str) -> RegistryRecordError:
            return RegistryRecordError(f"{where}: damaged registry record: {reason}")
        try:
            raw = self.raw(rel)
        except _Unreachable as exc:
            raise RegistryUnreachableError(f"registry {self.url} cannot be reached ({exc})") from None
        if raw is None:
            raise PriorNotFoundError(f"{where}: registry record not found")
        return parse_record(raw, file_name, folder, self.raw(rel[:-5] + ".deprecated.json"), bad)

    def resolve(self, spec: str) -> Record:
        self.offline_reason = None
        try:
            rec = super().resolve(spec)
        except PriorNotFoundError:
            if self.offline_reason is not None:
                raise RegistryUnreachableError(
                    f"registry {self.url} cannot be reached ({self.offline_reason}) and this machine has not "
                    f"cached {spec} from it", hint="pull it once while the registry is reachable") from None
            raise
        if self.offline_reason is not None:
            if split_spec(spec)[1] == "latest":
                log.warning("registry %s cannot be reached (%s); %s resolved from the local cache to %s, the "
                            "latest version this machine has pulled (a newer one may be published)",
                            self.url, self.offline_reason, spec, rec.spec)
            else:
                log.info("registry %s cannot be reached; %s from the local cache", self.url, rec.spec)
        return rec

    def path(self, spec: str, *, check: bool = True) -> Path:
        """A local, verified file of `spec` (downloaded into the cache unless it is there already)."""
        rec = self.resolve(spec)
        return self.cache.artifact(rec, lambda: self._download(rec))

    def _download(self, rec: Record) -> bytes:
        h5_rel = _rels(rec.name, rec.version)[0]
        try:
            data = self.raw(h5_rel)
        except _Unreachable as exc:
            raise RegistryUnreachableError(f"registry {self.url} cannot be reached ({exc}) and {rec.spec} is "
                                           "not in the local cache") from None
        if data is None:
            raise PriorNotFoundError(f"{self.where(h5_rel)}: registry record {rec.spec} has no artifact file")
        return data

    def pull(self, spec: str, to: str | Path) -> Path:
        """Copy the verified artifact of `spec` to folder `to` as <name>@<version>.h5 (via the cache)."""
        to = Path(to)
        rec = self.resolve(spec)
        return copy_pulled(self.cache.artifact(rec, lambda: self._download(rec)).read_bytes(), to / f"{rec.spec}.h5")

    # ------------------------------------------------------------------ publishing
    def _writable(self) -> None:
        if self.read_only:
            raise UserInputError(f"registry {self.url} is a read-only mirror; publish to the s3:// (or folder) "
                                 "registry it mirrors")

    def incoming_path(self, name: str, version: str) -> Path:
        self._writable()
        folder = self.cache.root / ".incoming"
        folder.mkdir(parents=True, exist_ok=True)
        return folder / f"{name}@{version}.{uuid.uuid4().hex}.h5"

    def _create(self, rel: str, data: bytes) -> bool:
        """Create `rel` only if no object has that key (If-None-Match: *); False when one exists."""
        try:
            self._call(self.fs.pipe_file, self._url(rel), data, mode="create")
            return True
        except FileExistsError:
            return False
        except _Unreachable as exc:
            raise RegistryUnreachableError(f"registry {self.url} cannot be reached ({exc}); nothing was "
                                           "published") from None

    def publish(self, path: str | Path) -> PublishResult:
        self._writable()
        art = read_artifact(path, verify=True)
        data = Path(path).read_bytes()
        sha = hashlib.sha256(data).hexdigest()
        h5_rel, rec_rel, _ = _rels(art.name, art.version)
        status = "published"
        if self._create(h5_rel, data):
            # the condition decided the winner; reading the bytes back also catches a server that ignores it
            if self._remote_sha(h5_rel) != sha:
                status = None
        else:
            status = None
        if status is None:  # someone else's object holds this name@version
            existing = self._remote_sha(h5_rel)
            if existing != sha:
                remote_digest = self._remote_digest(h5_rel)
                if remote_digest != art.content_digest:
                    raise PublishConflictError(
                        f"{self.where(h5_rel)}: {art.name}@{art.version} is already published with other content "
                        f"({remote_digest[:19]}...); published versions are immutable",
                        hint="publish under a new version (e.g. bump the patch number)")
            status = "unchanged"
            sha = existing
        record = Record(art.name, art.version, sha, art.content_digest, len(data), utc_now(), art.representation)
        if not self._create(rec_rel, (json.dumps(record.to_dict(), indent=2, sort_keys=True) + "\n").encode()):
            record = self._load_record(self.where(rec_rel))  # first publisher's record (or a rerun's)
        return PublishResult(record, self.where(h5_rel), status)

    def _remote_sha(self, rel: str) -> str:
        data = self.raw(rel)
        return hashlib.sha256(data).hexdigest() if data is not None else ""

    def _remote_digest(self, rel: str) -> str:
        data = self.raw(rel) or b""
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "remote.h5"
            p.write_bytes(data)
            try:
                return read_artifact(p, verify=False).content_digest
            except PriorError:
                return "(unreadable)"

    def deprecate(self, spec: str, reason: str) -> Record:
        self._writable()
        if not reason or not reason.strip():
            raise UserInputError("--reason must say why the version is deprecated")
        rec = self.resolve(spec)
        if self.offline_reason is not None:
            raise RegistryUnreachableError(f"registry {self.url} cannot be reached ({self.offline_reason})")
        note = json.dumps({"reason": reason.strip(), "deprecated_utc": utc_now()}, indent=2) + "\n"
        try:
            self._call(self.fs.pipe_file, self._url(_rels(rec.name, rec.version)[2]), note.encode())
        except _Unreachable as exc:
            raise RegistryUnreachableError(f"registry {self.url} cannot be reached ({exc})") from None
        return self.resolve(rec.spec)


class PriorCache:
    """Verified artifacts by content digest, and the records seen at each registry URL."""

    def __init__(self, root: Path, url: str):
        self.root = Path(root)
        self.url = url
        key = f"{slug(url)[:60]}-{hashlib.sha256(url.encode()).hexdigest()[:12]}"
        self.registry = Registry(self.root / "registries" / key)  # records only: the layout's own checks

    def _blob(self, digest: str) -> Path:
        return self.root / "artifacts" / f"{digest.removeprefix('sha256:')}.h5"

    def artifact(self, rec: Record, download) -> Path:
        """The cached, verified artifact of `rec`; `download()` gives its bytes when it is not cached."""
        self._check_unchanged(rec)
        blob = self._blob(rec.content_digest)
        if blob.is_file() and sha256_file(blob) == rec.sha256:
            self._remember(rec)
            return blob
        data = download()
        sha = hashlib.sha256(data).hexdigest()
        if sha != rec.sha256 or len(data) != rec.size:
            raise ArtifactIntegrityError(
                f"{rec.spec} from {self.registry_url(rec)}: downloaded bytes do not match the published sha256 "
                f"{rec.sha256[:12]} (got {sha[:12]}, {len(data)} bytes); refused, the remote file was modified",
                hint="ask the registry's owner to restore it; published artifacts are immutable")
        with tempfile.TemporaryDirectory(dir=self._ensure(blob.parent)) as tmp:
            p = Path(tmp) / blob.name
            p.write_bytes(data)
            try:
                art = read_artifact(p, verify=True)
            except PriorError as exc:
                raise ArtifactIntegrityError(f"{rec.spec} from {self.registry_url(rec)}: refused, "
                                             f"{exc.message}") from None
            if art.content_digest != rec.content_digest or (art.name, art.version) != (rec.name, rec.version):
                raise ArtifactIntegrityError(
                    f"{rec.spec} from {self.registry_url(rec)}: refused, the file holds "
                    f"{art.name}@{art.version} {art.content_digest[:19]}..., the record says "
                    f"{rec.content_digest[:19]}...")
            os.replace(p, blob)
        self._remember(rec)
        return blob

    def registry_url(self, rec: Record) -> str:
        return self.url

    def _ensure(self, folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def _record_path(self, rec: Record) -> Path:
        return self.registry.root / rec.name / f"{rec.spec}.json"

    def _check_unchanged(self, rec: Record) -> None:
        """A record that differs from the one cached for the same name@version is refused: published
        versions are immutable, so one of the two was tampered with."""
        rec_path = self._record_path(rec)
        if rec_path.is_file():
            cached = self.registry._load_record(rec_path)
            if (cached.sha256, cached.content_digest) != (rec.sha256, rec.content_digest):
                raise ArtifactIntegrityError(
                    f"{rec.spec} from {self.url}: the record changed since this machine cached it (sha256 "
                    f"{cached.sha256[:12]} -> {rec.sha256[:12]}); refused, published versions are immutable",
                    hint=f"the remote was modified; the cached record is {rec_path}")

    def _remember(self, rec: Record) -> None:
        """Keep a verified record for offline use (and its deprecation)."""
        rec_path = self._record_path(rec)
        if not rec_path.is_file():
            body = {k: v for k, v in rec.to_dict().items() if k != "deprecated"}
            atomic_write_bytes(rec_path, (json.dumps(body, indent=2, sort_keys=True) + "\n").encode())
        dep = rec_path.with_name(f"{rec.spec}.deprecated.json")
        if rec.deprecated is not None and not dep.is_file():
            atomic_write_bytes(dep, (json.dumps({"reason": rec.deprecated}, indent=2) + "\n").encode())


def mirror(source: Registry, to: str | Path) -> dict:
    """Write every record of `source` (local or remote) into folder `to`: the registry layout plus an
    `index.json` listing it, servable as is by any static web server as an https:// mirror (and usable as a
    registry folder). Each artifact is verified (sha256, content digest) before it is written; files already
    there with the same bytes are kept; a different artifact under a published name@version is refused."""
    to = Path(to)
    if to.is_file():
        raise UserInputError(f"--to {to} is a file; it names the mirror folder")
    recs, damaged = source.scan()
    if isinstance(source, RemoteRegistry) and source.offline_reason is not None:
        raise RegistryUnreachableError(f"registry {source.root} cannot be reached ({source.offline_reason})")
    for d in damaged:
        log.warning(d.warning())
    files, copied = [], 0
    for rec in recs:
        h5_rel, rec_rel, dep_rel = _rels(rec.name, rec.version)
        src = source.path(rec.spec, check=True)
        read_artifact(src, verify=True)
        data = src.read_bytes()
        dest = to / h5_rel
        if dest.is_file():
            if sha256_file(dest) != rec.sha256:
                raise PublishConflictError(f"{rec.spec} in the mirror has other bytes than the source's; published "
                                           "versions are immutable", path=dest)
        else:
            atomic_write_bytes(dest, data)
            copied += 1
        raw = source.raw(rec_rel)
        if raw is None:  # a cached (offline) record: no source bytes, write it from the record
            raw = (json.dumps({k: v for k, v in rec.to_dict().items() if k != "deprecated"}, indent=2,
                              sort_keys=True) + "\n").encode()
        if not (to / rec_rel).is_file() or (to / rec_rel).read_bytes() != raw:
            atomic_write_bytes(to / rec_rel, raw)
        files += [rec_rel]
        if rec.deprecated is not None:
            note = source.raw(dep_rel) or (json.dumps({"reason": rec.deprecated}, indent=2) + "\n").encode()
            atomic_write_bytes(to / dep_rel, note)
            files.append(dep_rel)
    index = {"format": INDEX_FORMAT, "version": INDEX_VERSION, "written_utc": utc_now(), "files": sorted(files)}
    atomic_write_bytes(to / INDEX, (json.dumps(index, indent=2) + "\n").encode())
    return {"to": str(to), "records": len(recs), "copied": copied, "damaged_skipped": len(damaged)}


__all__ = ["open_registry", "RemoteRegistry", "PriorCache", "mirror", "SCHEMES", "INDEX"]
