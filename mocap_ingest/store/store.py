"""The lab store: raw bytes kept forever, a SQLite catalog, parsed arrays and fits in HDF5.

Layout (spec: docs/store-format.md):

    STORE/store.json          {"format": "sportscap.store", "version": 1}
    STORE/catalog.sqlite      sessions, files, trials, revisions, fits, prior_provenance
    STORE/objects/ab/cdef...  raw file bytes by sha256, read-only, never modified
    STORE/arrays/ab/<sha256>/<subject>-<options>.h5   parsed Trial (sportscap.trial v1)
    STORE/fits/<fit_id>.h5    fits handed in by the fitter
    STORE/tmp/                temp files (removed on open)
    STORE/.lock               store-wide write lock (filelock)

Write order for every change: stage files under tmp/, rename them to their final names, then one
SQLite transaction. A kill at any moment leaves the catalog pointing only at complete files; what it
can leave behind are unreferenced files (`verify` lists them as orphans; re-ingest reuses them).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import sqlite3
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Iterator

from core.atomic import atomic_write_text
from core.errors import MissingFileError, NotFoundError, SportscapError, UserInputError
from core.errors import newer_version_error
from core.identity import copy_hashed, sha256_file, write_temp
from core.paths import default_store_dir
from core.paths import slug
from core.timestamps import utc_now
from mocap_ingest.annotation import Annotation, parse_annotation
from mocap_ingest.axes import (AxisEvidence, SessionAxis, in_session_frame, parse_axis, session_up_axis,
                               trial_axis_evidence)
from mocap_ingest.errors import StoreError, StoreVersionError
from mocap_ingest.manifest import SessionManifest
from mocap_ingest.store import arrays as _arrays
from mocap_ingest.store.catalog import connect
from mocap_ingest.store.objects import ObjectStore
from mocap_ingest.store.records import FitRecord, IngestResult, SessionRecord, TrialRecord, VerifyReport
from mocap_ingest.trial import Trial, display_text

__all__ = ["Store", "STORE_FORMAT", "STORE_VERSION", "READER_VERSION", "config_hash", "default_kind", "session_id_for",
           "subject_identity"]

STORE_FORMAT = "sportscap.store"
STORE_VERSION = 1
READER_VERSION = 2  # bump when c3d_read changes what it makes of the same bytes (2: plausibility checks,
                    # Latin-1 text, medial copies by POINT:DESCRIPTIONS, more vendor aliases)


def config_hash(config: dict[str, Any]) -> str:
    """16 hex digits identifying a fit configuration (canonical JSON, sorted keys)."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _options(axis: str | None, allow_truncated: bool, label_map: dict[str, str] | None) -> dict[str, Any]:
    """The ingest options a revision was read with (their hash names its arrays)."""
    opts: dict[str, Any] = {"reader": READER_VERSION, "up_axis": axis, "allow_truncated": bool(allow_truncated)}
    if label_map:  # a changed label map re-reads the file (the key is absent without one: hashes stay)
        opts["labels"] = sorted(label_map.items())
    return opts


def _options_hash(axis: str | None, allow_truncated: bool, label_map: dict[str, str] | None) -> str:
    return config_hash(_options(axis, allow_truncated, label_map))[:8]


def session_id_for(path: str | Path, manifest: SessionManifest | None = None, session_id: str | None = None) -> str:
    """The session a file goes to: `session_id`, else the manifest's id, else its folder's name."""
    return session_id or (manifest.session_id if manifest else slug(Path(path).resolve().parent.name))


def default_kind(path: str | Path) -> str:
    """A trial's kind when nothing says: 'static' when the file name says so."""
    return "static" if "static" in Path(path).stem.lower() else "motion"


# A file name's leading token names the person when it holds a digit ("41_01", "A01_walk", "Athlete01_Dive01"),
# unless it is a date; movement words ("walk_fast", "static_1") name no one.
_STEM_SUBJECT = re.compile(r"^([^_\s]*\d[^_\s]*)[_\s]+\S")
_DATE = re.compile(r"^\d{4}-?\d{2}-?\d{2}")


def subject_identity(trial: Trial, src: Path, manifest: SessionManifest | None, multi: bool) -> tuple[str | None, str]:
    """Who a trial's body is, and what says so: the manifest's athlete (a session is one athlete; files with
    several subjects go by their prefixes), the label prefix, the C3D SUBJECTS group, a subject token in the
    file name; (None, 'none') for a loose file none of these name (the fitter then pools it with another
    trial only when their bodies measure the same)."""
    if manifest is not None and not multi:
        return manifest.athlete, "session manifest athlete"
    if trial.subject:
        return trial.subject, "label prefix"
    names = [str(n) for n in trial.meta.get("subject_names", []) if str(n).strip()]
    if len(names) == 1 and not multi:
        return names[0], "C3D SUBJECTS:NAMES"
    m = _STEM_SUBJECT.match(src.stem)
    if m and not _DATE.match(m.group(1)):
        return m.group(1), "file name"
    return None, "none"


@dataclass(frozen=True)
class ParsedFile:
    """Trials read (lab frame, up axis '+Y') from the bytes with this sha256, kept to be ingested unread."""

    sha256: str
    trials: tuple[Trial, ...]
    allow_truncated: bool
    label_map: tuple[tuple[str, str], ...] = ()  # the label map they were read with
    # a parse of these bytes that failed elsewhere (a Dask worker, `mocap_ingest.distributed`): (SportscapError
    # subclass, message, hint), raised by `ingest_file` naming the user's file where it would have parsed them
    error: tuple[type, str, str | None] | None = None

    @property
    def nbytes(self) -> int:
        return sum(t.markers.nbytes + t.unlabeled.nbytes + t.residuals.nbytes for t in self.trials)


def raise_parse_error(error: tuple[type, str, str | None] | None, path) -> None:
    """Raise a refusal recorded elsewhere (`ParsedFile.error`: a Dask worker's parse) naming `path`, the user's
    file, as the parser would have here; nothing when `error` is None."""
    if error is not None:
        cls, message, hint = error
        raise cls(message, path=path, hint=hint)


def _summary_evidence(summary: dict[str, Any]) -> AxisEvidence | None:
    d = summary.get("details", {}).get("axis_evidence")
    return AxisEvidence.from_json(d) if isinstance(d, dict) else None


def _read_annotation(path: Path) -> tuple[Annotation, bytes]:
    """A trial's annotation file, parsed (errors name `path`, the user's file), and its bytes."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MissingFileError(f"annotation file cannot be read: {exc.strerror or exc}", path=path) from None
    return replace(parse_annotation(data, path), source=display_text(str(path.resolve()))), data


def _crash_point(name: str) -> None:
    """Fault injection for the kill tests: SPORTSCAP_STORE_CRASH_AT=<name> SIGKILLs this process here."""
    if os.environ.get("SPORTSCAP_STORE_CRASH_AT") == name:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def _layout_labels(marker_set: str | None, folder: Path | None = None) -> frozenset[str] | None:
    """Canonical labels of a named marker layout (or a layout file, relative to the session folder), if
    body.markers can say; None when unknown."""
    if not marker_set:
        return None
    from body.markers import MARKER_SETS, load_layout

    if folder is not None and marker_set not in MARKER_SETS:
        marker_set = str(Path(folder) / marker_set)
    try:
        return frozenset(load_layout(marker_set).labels)
    except SportscapError:  # an unknown or unreadable layout: report against every known label instead
        return None


def _trial_details(trial: Trial, layout: frozenset[str] | None) -> dict[str, Any]:
    from mocap_ingest.c3d_read import known_labels

    against = "session layout"
    ref = layout
    if ref is None:  # no session layout: the standard layout that fits best, else every known label
        from body import markers

        best = getattr(markers, "best_layout_for", None)
        if callable(best) and trial.labels:
            name, matched, _ = best(trial.labels)
            ref, against = frozenset(matched), f"best layout {name}"
        else:
            ref, against = known_labels(), "known labels"
    K = trial.num_markers
    return {
        "subject": trial.subject,
        "frames": trial.num_frames,
        "rate_hz": trial.rate_hz,
        "markers": K,
        "matched": sum(1 for x in trial.labels if x in ref),
        "matched_against": against,
        "unlabeled": int(trial.unlabeled.shape[1]),
        "model_outputs": len(trial.model_outputs),
        "missing": float(trial.missing.mean()) if trial.missing.size else 0.0,
        "unknown_labels": list(trial.unknown_labels),
        "events": len(trial.events),
        "units_found": trial.units_found,
        "up_axis_found": trial.up_axis_found,
        "conversions": list(trial.conversions),
        "warnings": list(trial.warnings),
    }


class Store:
    """A lab store folder. Open with `Store.open(path)`; use as a context manager or call `close()`."""

    def __init__(self, root: Path, con: sqlite3.Connection):
        self.root = root
        self._con = con
        self.objects = ObjectStore(root / "objects")

    # ---------------------------------------------------------------- opening
    @classmethod
    def open(cls, path: str | Path | None = None, create: bool = True) -> Store:
        """Open (and with `create`, make) the store at `path` (default: core.paths.default_store_dir())."""
        root = Path(path) if path is not None else default_store_dir()
        marker = root / "store.json"
        if root.exists() and not root.is_dir():
            raise UserInputError("is not a folder", path=root, hint="--store must name a folder")
        if not marker.exists():
            if not create:
                raise NotFoundError("no sportscap store here", path=root, hint="ingest a file to create one")
            if root.is_dir() and any(p.name not in (".lock", "tmp") for p in root.iterdir()) \
                    and not (root / "catalog.sqlite").exists():
                raise UserInputError("folder is not empty and not a sportscap store", path=root)
            for sub in ("objects", "arrays", "fits", "tmp"):
                (root / sub).mkdir(parents=True, exist_ok=True)
            atomic_write_text(marker, json.dumps({"format": STORE_FORMAT, "version": STORE_VERSION}) + "\n")
        try:
            info = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise StoreError("store.json is not readable", path=marker) from None
        if info.get("format") != STORE_FORMAT:
            raise StoreError(f"not a sportscap store (format {info.get('format')!r})", path=root)
        if int(info.get("version", 0)) > STORE_VERSION:
            raise newer_version_error("store", info.get("version"), str(STORE_VERSION), path=root,
                                      cls=StoreVersionError)
        for sub in ("objects", "arrays", "fits", "tmp"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        store = cls(root, connect(root / "catalog.sqlite", create=True))
        store._clean_tmp()
        return store

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._con.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @contextlib.contextmanager
    def _locked(self, timeout: float = 600.0) -> Iterator[None]:
        from filelock import FileLock, Timeout

        lock = FileLock(str(self.root / ".lock"))
        try:
            lock.acquire(timeout=timeout)
        except Timeout:
            raise StoreError("another process holds the store's write lock", path=self.root,
                             hint="wait for the other ingest to finish") from None
        try:
            yield
        finally:
            lock.release()

    def _clean_tmp(self) -> None:
        """Remove temp files of interrupted writes, but only when no writer is active."""
        from filelock import FileLock, Timeout

        lock = FileLock(str(self.root / ".lock"))
        try:
            lock.acquire(timeout=0)
        except Timeout:
            return
        try:
            for p in (self.root / "tmp").iterdir():
                with contextlib.suppress(OSError):
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
        finally:
            lock.release()

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        con = self._con
        con.execute("BEGIN IMMEDIATE")
        try:
            yield con
            _crash_point("before_commit")
            con.execute("COMMIT")
        except BaseException:
            with contextlib.suppress(sqlite3.Error):
                con.execute("ROLLBACK")
            raise

    # ---------------------------------------------------------------- ingest
    def _stage(self, src: Path) -> tuple[Path, str]:
        """Copy `src` into tmp/ hashing as we go; returns (temp path, sha256)."""
        return copy_hashed(src, self.root / "tmp", prefix="stage.", suffix=".c3d")

    def _stage_bytes(self, data: bytes) -> Path:
        """Write `data` to a temp file in tmp/ (fsync); returns its path."""
        return write_temp(data, self.root / "tmp", prefix="stage.", suffix=".bin")

    def _commit_object(self, staged: Path, sha: str) -> None:
        dest = self.objects.path(sha)
        if dest.is_file():
            staged.unlink()
            return
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.chmod(staged, 0o444)
        os.replace(staged, dest)

    def _latest(self, session_id: str, name: str) -> list[sqlite3.Row]:
        return self._con.execute(
            "SELECT r.* FROM revisions r JOIN trials t ON t.trial_id = r.trial_id "
            "WHERE t.session_id = ? AND t.name = ? AND r.revision = "
            "(SELECT MAX(revision) FROM revisions WHERE trial_id = r.trial_id)", (session_id, name)).fetchall()

    def _trial_name(self, sid: str, src: Path) -> str:
        """An ad-hoc file's trial name: its slugged stem, unless another recording (another file name) holds
        that name in the session already; then the stem with -2, -3, ... (as `session init` de-duplicates).
        So `a b.c3d` and `a-b.c3d` are two trials, and a revision is only ever a newer copy of one file name."""
        base = slug(src.stem)
        name, n = base, 2
        while True:
            row = self._con.execute(
                "SELECT r.source_path FROM revisions r JOIN trials t ON t.trial_id = r.trial_id "
                "WHERE t.session_id = ? AND t.name = ? ORDER BY r.revision DESC LIMIT 1", (sid, name)).fetchone()
            if row is None or Path(row["source_path"]).name == src.resolve().name:
                return name
            name, n = f"{base}-{n}", n + 1

    # ---------------------------------------------------------------- the session's up axis
    def _stored_evidence(self, sha: str) -> AxisEvidence | None:
        """Up-axis evidence of stored bytes (every subject of them): from the newest ingest's summaries, else
        (revisions made before the evidence was kept) from its arrays. None when these bytes are not stored."""
        rows = self._con.execute("SELECT array_path, summary FROM revisions WHERE sha256 = ? ORDER BY rowid DESC",
                                 (sha,)).fetchall()
        if not rows:
            return None
        newest = json.loads(rows[0]["summary"]).get("options")
        evs, seen = [], set()
        for r in rows:
            summary = json.loads(r["summary"])
            if summary.get("options") != newest or r["array_path"] in seen:
                continue
            seen.add(r["array_path"])
            ev = _summary_evidence(summary)
            if ev is None:
                try:
                    ev = trial_axis_evidence(_arrays.read_trial_h5(self.root / r["array_path"]))
                except SportscapError:  # damaged arrays: the file is parsed again instead
                    return None
            evs.append(ev)
        return AxisEvidence.pooled(evs)

    def file_axis_evidence(self, path: str | Path, *, reader: Any = None, safe: bool = True,
                           allow_truncated: bool = False, label_map: dict[str, str] | None = None,
                           ) -> tuple[AxisEvidence, ParsedFile | None]:
        """Up-axis evidence of one file (all its subjects): from the store when its bytes are stored, else
        parsed; then the parse comes back too, for `ingest_file(parsed=...)` not to read the file twice.
        Raises what reading the file raises (C3DFormatError, MissingFileError...)."""
        from mocap_ingest.c3d_read import read_trials
        from mocap_ingest.safe_read import precheck

        src = Path(path)
        precheck(src, allow_truncated=allow_truncated)
        sha = sha256_file(src)
        ev = self._stored_evidence(sha)
        if ev is not None:
            return ev, None
        # the label map too: a file with duplicated labels is only readable with it
        trials = read_trials(src, up_axis="+Y", safe=safe, reader=reader, allow_truncated=allow_truncated,
                             label_map=label_map or None)
        ev = AxisEvidence.pooled([trial_axis_evidence(t) for t in trials])
        # the bytes parsed are the bytes hashed only if the file did not change meanwhile
        return ev, (ParsedFile(sha, tuple(trials), bool(allow_truncated), tuple(sorted((label_map or {}).items())))
                    if sha256_file(src) == sha else None)

    def has_reading(self, sha: str, *, allow_truncated: bool = False, label_map: dict[str, str] | None = None) -> bool:
        """Whether these bytes are stored as read by this reader version with these options (in any up axis):
        ingesting them again then needs no parse, unless the session's up axis changed."""
        want = json.loads(json.dumps(_options(None, allow_truncated, label_map)))
        for (summary,) in self._con.execute("SELECT summary FROM revisions WHERE sha256 = ?", (sha,)):
            opts = json.loads(summary).get("opts") or {}
            if all(opts.get(k) == v for k, v in want.items() if k != "up_axis") and ("labels" in opts) == ("labels" in want):
                return True
        return False

    def session_evidence(self, session_id: str, *, exclude_files: Iterable[str] = ()) -> list[tuple[str, str, AxisEvidence]]:
        """(trial name, kind, up-axis evidence) of each trial stored in a session (latest revisions), leaving
        out those whose source file name is in `exclude_files` (they are being ingested again)."""
        skip = set(exclude_files)
        by_name: dict[str, list[TrialRecord]] = {}
        for r in self.trials(session_id):
            by_name.setdefault(r.name, []).append(r)
        out = []
        for name, recs in sorted(by_name.items()):
            if Path(recs[0].source).name in skip:
                continue
            evs = []
            for r in recs:
                ev = _summary_evidence(r.summary)
                if ev is None:
                    try:
                        ev = trial_axis_evidence(_arrays.read_trial_h5(r.array_path))
                    except SportscapError:  # damaged arrays: `verify` reports them; no evidence from them
                        continue
                evs.append(ev)
            if evs:
                out.append((name, recs[0].kind, AxisEvidence.pooled(evs)))
        return out

    @staticmethod
    def _same(prev: list[sqlite3.Row], sha: str, ann_sha: str | None, axis: str, allow_truncated: bool,
              label_map: dict[str, str] | None = None) -> bool:
        """Whether the stored latest revisions are what ingesting these bytes with `axis` would give.

        Revisions made before the session axis existed hashed the axis as given (None when detected);
        they are the same when they were read with the same axis."""
        hashes = {_options_hash(a, allow_truncated, label_map) for a in (axis, axis.lstrip("+"), None)}
        for r in prev:
            summary = json.loads(r["summary"])
            if (r["sha256"] != sha or r["annotation_sha256"] != ann_sha or summary.get("options") not in hashes
                    or summary.get("details", {}).get("up_axis_found") != axis):
                return False
        return bool(prev)

    @staticmethod
    def _reason(prev: list[sqlite3.Row], sha: str, ann_sha: str | None, session: SessionAxis,
                allow_truncated: bool = False, label_map: dict[str, str] | None = None) -> str:
        """Why a new revision of a stored trial is made, in words."""
        r = prev[0]
        summary = json.loads(r["summary"])
        parts = []
        if r["sha256"] != sha:
            parts.append("file changed")
        if r["annotation_sha256"] != ann_sha:
            parts.append("annotation changed")
        old = summary.get("details", {}).get("up_axis_found")
        if old and old != session.axis:
            parts.append(f"up axis {old} -> {session.axis} ({session.how})")
        old_opts = summary.get("opts")
        if old_opts is None:  # revisions from before "opts" was stored: only their hash says what they were read with
            axes = (session.axis, session.axis.lstrip("+"), None)
            if summary.get("options") not in {_options_hash(a, allow_truncated, None) for a in axes} | {
                    _options_hash(a, allow_truncated, label_map) for a in axes}:
                parts.append(f"reader updated (-> version {READER_VERSION})")
        else:
            if old_opts.get("reader") != READER_VERSION:
                parts.append(f"reader updated (version {old_opts.get('reader')} -> {READER_VERSION})")
            if old_opts.get("labels") != json.loads(json.dumps(_options(None, False, label_map).get("labels"))):
                parts.append("label map changed")
        return "; ".join(parts) or "ingest options changed"

    def ingest_file(self, path: str | Path, session_id: str | None = None, manifest: SessionManifest | None = None,
                    *, trial_name: str | None = None, kind: str | None = None, annotation: str | Path | None = None,
                    up_axis: str | SessionAxis | None = None, up_axis_how: str | None = None, allow_truncated: bool = False,
                    reader: Any = None, safe: bool = True, parsed: ParsedFile | None = None,
                    label_map: dict[str, str] | None = None) -> IngestResult:
        """Ingest one C3D file; idempotent (same bytes under the same trial = 'unchanged', nothing written).

        session_id: defaults to the manifest's id, else the file's folder name. trial_name: defaults to
        the file stem (de-duplicated: another file of the session with the same slug gets -2, -3, ...).
        parsed: what `file_axis_evidence` read from this file; used when the bytes are still the same.
        up_axis: the session's lab up axis ('+Z', with `up_axis_how` saying how it was found, or a SessionAxis);
        default the manifest's, else
        decided from the session's stored trials and this file (`axes.session_up_axis`). A trial whose own
        markers disagree gets a warning and follows the session. A changed file, or the same file in another
        session frame, becomes a new revision with the reason. Raises C3DFormatError / MissingFileError for
        a file that cannot be ingested; the store is then unchanged.
        """
        from mocap_ingest.c3d_read import read_trials
        from mocap_ingest.safe_read import precheck

        src = Path(path)
        precheck(src, allow_truncated=allow_truncated)
        sid = session_id_for(src, manifest, session_id)
        kind = kind or default_kind(src)
        ann_path = Path(annotation) if annotation is not None else None
        if ann_path is not None and not ann_path.is_file():
            raise MissingFileError("annotation file does not exist", path=ann_path)
        # parsed before anything is read or written, so a bad file is refused naming the user's file and line;
        # the bytes parsed are the bytes stored
        ann, ann_bytes = _read_annotation(ann_path) if ann_path is not None else (None, b"")
        session: SessionAxis | None = None
        if isinstance(up_axis, SessionAxis):   # decided for the whole session by the caller (`ingest.session_axes`)
            session = up_axis
        elif up_axis:
            session = SessionAxis(parse_axis(up_axis), up_axis_how or "given (--up-axis)", source="given")
        elif manifest is not None and manifest.up_axis:
            session = SessionAxis(parse_axis(manifest.up_axis), "session.toml up_axis", source="given")

        # Everything from the "unchanged" check to the commit under the write lock: two ingests of one file
        # at once make one revision, and two files cannot both take one free trial name.
        with self._locked():
            sha = sha256_file(src)
            ann_sha = hashlib.sha256(ann_bytes).hexdigest() if ann_path is not None else None
            name = trial_name or self._trial_name(sid, src)
            prev = self._latest(sid, name)
            if session is None:
                own = self._stored_evidence(sha)
                if own is not None:
                    session = self._decide_axis(sid, name, kind, own)
            if session is not None and self._same(prev, sha, ann_sha, session.axis, allow_truncated, label_map):
                return self._unchanged(src, sid, manifest, sha, prev)

            staged, staged_sha = self._stage(src)
            try:
                if (parsed is not None and parsed.sha256 == staged_sha and parsed.allow_truncated == allow_truncated
                        and parsed.label_map == tuple(sorted((label_map or {}).items()))):
                    raise_parse_error(parsed.error, src)  # these very bytes failed to parse: the same refusal
                    trials = list(parsed.trials)  # read from these very bytes already (`file_axis_evidence`)
                else:
                    try:  # in the lab frame; turned into the session's frame below
                        trials = read_trials(staged, up_axis="+Y", safe=safe, reader=reader,
                                             allow_truncated=allow_truncated, label_map=label_map)
                    except SportscapError as exc:  # name the user's file, not the staged copy
                        raise type(exc)(exc.message, path=src, hint=exc.hint) from None
                own_evs = [trial_axis_evidence(t) for t in trials]
                if session is None:
                    session = self._decide_axis(sid, name, kind, AxisEvidence.pooled(own_evs))
                if self._same(prev, staged_sha, ann_sha, session.axis, allow_truncated, label_map):
                    return self._unchanged(src, sid, manifest, staged_sha, prev)
                # a non-UTF-8 path is stored in its display form
                trials = [replace(in_session_frame(t, session), source=display_text(str(src))) for t in trials]
                _crash_point("after_parse")
                self._commit_object(staged, staged_sha)
            finally:
                with contextlib.suppress(FileNotFoundError):
                    staged.unlink()
            sha = staged_sha
            if ann_path is not None:
                self._commit_object(self._stage_bytes(ann_bytes), ann_sha)
            _crash_point("after_object")

            opts = _options(session.axis, allow_truncated, label_map)
            opt_hash = config_hash(opts)[:8]
            reason = self._reason(prev, sha, ann_sha, session, allow_truncated, label_map) if prev else None
            layout = _layout_labels(manifest.marker_set if manifest else None, manifest.folder if manifest else None)
            multi = len(trials) > 1
            written = []
            for t, ev in zip(trials, own_evs):
                tid = f"{sid}/{name}" + (f"/{slug(t.subject or 'none')}" if multi else "")
                rel = Path("arrays") / sha[:2] / sha / f"{slug(t.subject or '_')}-{opt_hash}.h5"
                mine = ev.guess()
                if mine is not None and mine[0] != session.axis:
                    who = name + (f" [{t.subject}]" if multi else "")
                    t = replace(t, warnings=t.warnings + (
                        f"up axis: trial {who}'s own markers say {mine[0]} ({mine[1]}); the session's is "
                        f"{session.axis} ({session.how}): following the session",))
                details = _trial_details(t, layout)
                subject, subject_source = subject_identity(t, src, manifest, multi)
                details.update({"subject_id": subject, "subject_source": subject_source,
                                "up_axis_session": session.to_json(), "axis_evidence": ev.to_json()})
                if reason:
                    details["revision_reason"] = reason
                _arrays.write_trial_h5(self.root / rel, t, attrs={"sha256": sha, "trial_id": tid, "options": opts})
                written.append((tid, t, rel, details))
            _crash_point("after_arrays")

            status = "ingested"
            now = utc_now()
            with self._transaction() as con:
                self._upsert_session(con, sid, manifest)
                for s, k, n in ((sha, "c3d", display_text(src.name)),) + (
                        ((ann_sha, "annotation", display_text(ann_path.name)),) if ann_path else ()):
                    con.execute("INSERT OR IGNORE INTO files (sha256, size, kind, first_name, added_at) "
                                "VALUES (?, ?, ?, ?, ?)", (s, self.objects.path(s).stat().st_size, k, n, now))
                for tid, t, rel, details in written:
                    con.execute("INSERT OR IGNORE INTO trials (trial_id, session_id, name, subject, kind, created_at) "
                                "VALUES (?, ?, ?, ?, ?, ?)", (tid, sid, name, t.subject, kind, now))
                    con.execute("UPDATE trials SET kind = ? WHERE trial_id = ?", (kind, tid))
                    last = con.execute("SELECT MAX(revision) FROM revisions WHERE trial_id = ?", (tid,)).fetchone()[0]
                    if last:
                        status = "new revision"
                    summary = {"options": opt_hash, "opts": opts, "details": details, "events": [
                        {"label": e.label, "context": e.context, "frame": e.frame, "time_s": e.time_s} for e in t.events]}
                    if last:
                        summary["reason"] = reason or "ingest options changed"
                    if ann is not None:
                        summary["annotation"] = ann.to_json()
                    con.execute(
                        "INSERT INTO revisions (trial_id, revision, sha256, source_path, array_path, frames, rate_hz, "
                        "markers, missing, annotation_sha256, summary, ingested_at) "
                        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (tid, (last or 0) + 1, sha, display_text(str(src.resolve())), rel.as_posix(), t.num_frames, t.rate_hz,
                         t.num_markers, details["missing"], ann_sha, json.dumps(summary), now))
        recs = tuple(self.trial(tid) for tid, *_ in written)
        warnings = tuple(w for _, t, _, _ in written for w in t.warnings)
        return IngestResult(path=str(src), status=status, sha256=sha, trials=recs, warnings=warnings,
                            details=tuple(d for *_, d in written))

    def _decide_axis(self, sid: str, name: str, kind: str, own: AxisEvidence) -> SessionAxis:
        """The session's up axis from its other stored trials and this one (`axes.session_up_axis`)."""
        items = [it for it in self.session_evidence(sid) if it[0] != name]
        return session_up_axis(items + [(name, kind, own)])

    def _unchanged(self, src: Path, sid: str, manifest: SessionManifest | None, sha: str,
                   prev: list[sqlite3.Row]) -> IngestResult:
        if manifest is not None:
            with self._transaction() as con:  # the caller holds the write lock
                self._upsert_session(con, sid, manifest)
        recs = tuple(self.trial(r["trial_id"]) for r in prev)
        return IngestResult(path=str(src), status="unchanged", sha256=sha, trials=recs,
                            details=tuple(r.summary.get("details", {}) for r in recs))

    def _upsert_session(self, con: sqlite3.Connection, sid: str, manifest: SessionManifest | None) -> None:
        now = utc_now()
        row = con.execute("SELECT * FROM sessions WHERE session_id = ?", (sid,)).fetchone()
        if manifest is None:
            if row is None:
                con.execute("INSERT INTO sessions (session_id, created_at, updated_at) VALUES (?, ?, ?)",
                            (sid, now, now))
            return
        doc = json.dumps(manifest.to_toml_dict(), sort_keys=True)
        vals = (manifest.date, manifest.athlete, manifest.sex, manifest.sport, manifest.marker_set,
                manifest.up_axis, doc)
        if row is None:
            con.execute("INSERT INTO sessions (session_id, date, athlete, sex, sport, marker_set, up_axis, manifest, "
                        "created_at, updated_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", (sid, *vals, now, now))
        elif tuple(row[k] for k in ("date", "athlete", "sex", "sport", "marker_set", "up_axis", "manifest")) != vals:
            con.execute("UPDATE sessions SET date=?, athlete=?, sex=?, sport=?, marker_set=?, up_axis=?, manifest=?, "
                        "updated_at=? WHERE session_id=?", (*vals, now, sid))

    # ---------------------------------------------------------------- queries
    def sessions(self) -> list[SessionRecord]:
        rows = self._con.execute(
            "SELECT s.*, (SELECT COUNT(*) FROM trials t WHERE t.session_id = s.session_id) AS n "
            "FROM sessions s ORDER BY s.session_id").fetchall()
        return [self._session_record(r) for r in rows]

    def session(self, session_id: str) -> SessionRecord:
        r = self._con.execute(
            "SELECT s.*, (SELECT COUNT(*) FROM trials t WHERE t.session_id = s.session_id) AS n "
            "FROM sessions s WHERE s.session_id = ?", (session_id,)).fetchone()
        if r is None:
            raise NotFoundError(f"no session {session_id!r} in the store", path=self.root,
                                hint="'sportscap session list' shows them")
        return self._session_record(r)

    @staticmethod
    def _session_record(r: sqlite3.Row) -> SessionRecord:
        return SessionRecord(session_id=r["session_id"], date=r["date"], athlete=r["athlete"], sex=r["sex"],
                             sport=r["sport"], marker_set=r["marker_set"], up_axis=r["up_axis"], trials=int(r["n"]),
                             manifest=json.loads(r["manifest"]) if r["manifest"] else None)

    _TRIAL_SQL = ("SELECT t.trial_id, t.session_id, t.name, t.subject, t.kind, r.revision, r.sha256, r.source_path, "
                  "r.array_path, r.frames, r.rate_hz, r.markers, r.missing, r.annotation_sha256, r.summary, "
                  "r.ingested_at, s.athlete, s.sport, s.sex, s.marker_set, "
                  "(SELECT f.first_name FROM files f WHERE f.sha256 = r.annotation_sha256) AS annotation_name "
                  "FROM trials t JOIN revisions r ON r.trial_id = t.trial_id "
                  "JOIN sessions s ON s.session_id = t.session_id ")

    def _trial_record(self, r: sqlite3.Row) -> TrialRecord:
        return TrialRecord(
            trial_id=r["trial_id"], session_id=r["session_id"], name=r["name"], revision=int(r["revision"]),
            sha256=r["sha256"], source=r["source_path"], subject=r["subject"], kind=r["kind"],
            frames=int(r["frames"]), rate_hz=float(r["rate_hz"]), markers=int(r["markers"]),
            missing=float(r["missing"]), athlete=r["athlete"], sport=r["sport"], sex=r["sex"],
            marker_set=r["marker_set"], array_path=str(self.root / r["array_path"]),
            raw_path=str(self.objects.path(r["sha256"])),
            annotation_path=str(self.objects.path(r["annotation_sha256"])) if r["annotation_sha256"] else None,
            ingested_at=r["ingested_at"], summary=json.loads(r["summary"]), annotation_name=r["annotation_name"])

    def trials(self, session_id: str | None = None, *, all_revisions: bool = False) -> list[TrialRecord]:
        """Trials (latest revision each, or every revision), sorted by trial id and revision."""
        where, args = [], []
        if session_id is not None:
            where.append("t.session_id = ?")
            args.append(session_id)
        if not all_revisions:
            where.append("r.revision = (SELECT MAX(revision) FROM revisions WHERE trial_id = t.trial_id)")
        sql = self._TRIAL_SQL + (("WHERE " + " AND ".join(where)) if where else "") + " ORDER BY t.trial_id, r.revision"
        return [self._trial_record(r) for r in self._con.execute(sql, args).fetchall()]

    def trial(self, trial_id: str, revision: int | None = None) -> TrialRecord:
        if revision is None:
            sql = self._TRIAL_SQL + ("WHERE t.trial_id = ? AND r.revision = "
                                     "(SELECT MAX(revision) FROM revisions WHERE trial_id = t.trial_id)")
            r = self._con.execute(sql, (trial_id,)).fetchone()
        else:
            r = self._con.execute(self._TRIAL_SQL + "WHERE t.trial_id = ? AND r.revision = ?",
                                  (trial_id, int(revision))).fetchone()
        if r is None:
            raise NotFoundError(f"no trial {trial_id!r}" + (f" revision {revision}" if revision else "") +
                                " in the store", path=self.root)
        return self._trial_record(r)

    def load_trial(self, trial_id: str, revision: int | None = None) -> Trial:
        """The parsed Trial of a stored revision (latest by default), from its HDF5 arrays."""
        return _arrays.read_trial_h5(self.trial(trial_id, revision).array_path)

    def raw_path(self, sha256: str) -> Path:
        """Path of the stored raw bytes (read-only). NotFoundError when the store has no such object."""
        p = self.objects.path(sha256)
        if not p.is_file():
            raise NotFoundError(f"no object {sha256[:12]}... in the store", path=self.root)
        return p

    # ---------------------------------------------------------------- fits and priors
    config_hash = staticmethod(config_hash)

    def add_fit(self, trial_id: str, fit_file: str | Path, config: dict[str, Any], summary: dict[str, Any],
                body_model_digest: str, *, revision: int | None = None) -> str:
        """Copy the fitter's HDF5 file into the store atomically; returns its fit id.

        Idempotent on (trial revision, config hash): the same fit again returns the existing id and
        copies nothing.
        """
        rec = self.trial(trial_id, revision)
        src = Path(fit_file)
        if not src.is_file():
            raise MissingFileError("fit file does not exist", path=src)
        chash = config_hash(config)
        existing = self._con.execute("SELECT fit_id FROM fits WHERE trial_id = ? AND revision = ? AND config_hash = ?",
                                     (rec.trial_id, rec.revision, chash)).fetchone()
        if existing:
            return str(existing["fit_id"])
        fit_id = "fit-" + hashlib.sha256(f"{rec.trial_id}\0{rec.revision}\0{chash}".encode()).hexdigest()[:16]
        rel = Path("fits") / f"{fit_id}.h5"
        with self._locked():
            staged, sha = self._stage(src)
            try:
                os.chmod(staged, 0o444)
                os.replace(staged, self.root / rel)
            finally:
                with contextlib.suppress(FileNotFoundError):
                    staged.unlink()
            with self._transaction() as con:
                con.execute("INSERT OR IGNORE INTO fits (fit_id, trial_id, revision, config_hash, config, summary, "
                            "body_model_digest, path, sha256, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                            (fit_id, rec.trial_id, rec.revision, chash, json.dumps(config, sort_keys=True, default=str),
                             json.dumps(summary, default=str), body_model_digest, rel.as_posix(), sha, utc_now()))
        return fit_id

    def find_fit(self, trial_id: str, config_hash: str) -> str | None:
        """The fit id for the trial's latest revision and this config hash, or None."""
        rec = self.trial(trial_id)
        r = self._con.execute("SELECT fit_id FROM fits WHERE trial_id = ? AND revision = ? AND config_hash = ?",
                              (rec.trial_id, rec.revision, config_hash)).fetchone()
        return str(r["fit_id"]) if r else None

    _FIT_SQL = "SELECT f.*, t.session_id FROM fits f JOIN trials t ON t.trial_id = f.trial_id "

    def _fit_record(self, r: sqlite3.Row) -> FitRecord:
        return FitRecord(fit_id=r["fit_id"], trial_id=r["trial_id"], revision=int(r["revision"]),
                         session_id=r["session_id"], config_hash=r["config_hash"], config=json.loads(r["config"]),
                         summary=json.loads(r["summary"]), body_model_digest=r["body_model_digest"],
                         path=str(self.root / r["path"]), sha256=r["sha256"], created_at=r["created_at"])

    def fits(self, session_id: str | None = None) -> list[FitRecord]:
        """Every stored fit, by trial, then trial revision, then the order they were added."""
        sql = (self._FIT_SQL + ("WHERE t.session_id = ? " if session_id else "")
               + "ORDER BY f.trial_id, f.revision, f.rowid")
        rows = self._con.execute(sql, (session_id,) if session_id else ()).fetchall()
        return [self._fit_record(r) for r in rows]

    def fit(self, fit_id: str) -> FitRecord:
        """One stored fit by id."""
        r = self._con.execute(self._FIT_SQL + "WHERE f.fit_id = ?", (fit_id,)).fetchone()
        if r is None:
            raise NotFoundError(f"no fit {fit_id!r} in the store", path=self.root)
        return self._fit_record(r)

    def latest_fits(self, session_id: str | None = None) -> dict[str, FitRecord]:
        """The current fit of each fitted trial: of the newest trial revision, the last one added."""
        return {rec.trial_id: rec for rec in self.fits(session_id)}  # `fits` lists the current one last

    def fit_path(self, fit_id: str) -> Path:
        r = self._con.execute("SELECT path FROM fits WHERE fit_id = ?", (fit_id,)).fetchone()
        if r is None:
            raise NotFoundError(f"no fit {fit_id!r} in the store", path=self.root)
        return self.root / r["path"]

    def add_prior_provenance(self, prior: str, fit_ids: Iterable[str], detail: dict[str, Any] | None = None) -> None:
        """Record which fits a prior (`name@version`) was built from (idempotent)."""
        ids = list(fit_ids)
        known = {r["fit_id"] for r in self._con.execute("SELECT fit_id FROM fits").fetchall()}
        unknown = [f for f in ids if f not in known]
        if unknown:
            raise NotFoundError(f"no fit {unknown[0]!r} in the store", path=self.root)
        with self._locked(), self._transaction() as con:
            for f in ids:
                con.execute("INSERT OR IGNORE INTO prior_provenance (prior, fit_id, detail, created_at) "
                            "VALUES (?, ?, ?, ?)", (prior, f, json.dumps(detail or {}, default=str), utc_now()))

    def prior_provenance(self, prior: str) -> list[str]:
        return [r["fit_id"] for r in self._con.execute(
            "SELECT fit_id FROM prior_provenance WHERE prior = ? ORDER BY fit_id", (prior,)).fetchall()]

    # ---------------------------------------------------------------- checking
    def verify(self, *, rehash: bool = True) -> VerifyReport:
        """Check that every catalog row points at a complete, intact file; list unreferenced files."""
        problems: list[str] = []
        con = self._con
        ic = con.execute("PRAGMA integrity_check").fetchone()[0]
        if ic != "ok":
            problems.append(f"catalog integrity check: {ic}")
        files = [r["sha256"] for r in con.execute("SELECT sha256 FROM files").fetchall()]
        for sha in files:
            p = self.objects.verify(sha) if rehash else (None if self.objects.has(sha) else f"object {sha[:12]} missing")
            if p:
                problems.append(p)
        arrays = set()
        for r in con.execute("SELECT trial_id, revision, sha256, array_path FROM revisions").fetchall():
            arrays.add(r["array_path"])
            try:
                attrs = _arrays.read_trial_attrs(self.root / r["array_path"])
                if json.loads(attrs.get("store.sha256", "null")) != r["sha256"]:
                    problems.append(f"{r['trial_id']} r{r['revision']}: arrays belong to other bytes")
            except SportscapError as exc:
                problems.append(f"{r['trial_id']} r{r['revision']}: {exc}")
        fit_paths = set()
        for r in con.execute("SELECT fit_id, path, sha256 FROM fits").fetchall():
            fit_paths.add(r["path"])
            p = self.root / r["path"]
            if not p.is_file():
                problems.append(f"{r['fit_id']}: fit file missing")
            elif rehash and sha256_file(p) != r["sha256"]:
                problems.append(f"{r['fit_id']}: fit file damaged")
        known = set(files)
        orphans = [f"objects/{s[:2]}/{s[2:]}" for s in self.objects.all() if s not in known]
        orphans += [p.relative_to(self.root).as_posix() for p in (self.root / "arrays").rglob("*.h5")
                    if p.relative_to(self.root).as_posix() not in arrays]
        orphans += [p.relative_to(self.root).as_posix() for p in (self.root / "fits").glob("*.h5")
                    if p.relative_to(self.root).as_posix() not in fit_paths]
        orphans += [p.relative_to(self.root).as_posix() for p in (self.root / "tmp").iterdir()]
        checked = len(files) + len(arrays) + len(fit_paths)
        return VerifyReport(ok=not problems, problems=tuple(problems), orphans=tuple(sorted(orphans)), checked=checked)
