"""Batch ingest: C3D files and session folders -> the lab store, one result per file, the batch goes on.

`ingest_paths(paths, store)` expands folders (a folder with a session.toml is a session; other folders
contribute every .c3d below them, session id = their folder name), ingests each file through the safe
reader (one capped worker process reused for the batch) and returns an `IngestReport`. A file that
fails gives a 'failed' result with its one-line error; nothing of it is written to the store. That holds
for any exception, a bug included ('internal error ...', the traceback in the debug log): the batch goes on
and what the file left in the store is removed. Paths and text are shown in their display form
(`trial.display_text`: a non-UTF-8 file name prints as 'D\\xe9rrick.c3d'); each 'suspect data' warning
of the reader's plausibility checks is logged as one line naming the file.

A lab has one frame: each session's up axis is decided once, before any of its files is written
(`session_axes`), and every trial of the session is stored in it.
"""
from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable

from core.errors import SportscapError
from mocap_ingest.axes import SessionAxis, parse_axis, session_up_axis
from mocap_ingest.manifest import MANIFEST_NAME, SessionManifest, read_manifest
from mocap_ingest.store.records import IngestResult
from mocap_ingest.trial import display_text

log = logging.getLogger(__name__)
INTERNAL_ERROR = "internal error"  # prefix of a failure that is a bug in sportscap, not a problem of the file

__all__ = ["IngestJob", "IngestReport", "IngestRow", "collect_jobs", "failed_job", "finish_report", "ingest_job",
           "ingest_paths", "job_label_map", "session_axes", "store_job"]


@dataclass(frozen=True)
class IngestJob:
    """One file to ingest, with what the session manifest says about it (or None for ad-hoc files)."""

    path: Path
    manifest: SessionManifest | None = None
    trial_name: str | None = None
    kind: str | None = None
    annotation: Path | None = None
    error: str | None = None      # set when the job could not even be formed (bad manifest, missing path)


@dataclass(frozen=True)
class IngestRow:
    """One line of the ingest table (one trial of one file, or one failed file)."""

    file: str
    status: str
    trial_id: str = ""
    frames: int = 0
    rate_hz: float = 0.0
    markers: int = 0
    matched: int = 0
    missing: float = 0.0
    unknown: int = 0
    events: int = 0
    warnings: tuple[str, ...] = ()
    error: str | None = None


@dataclass(frozen=True)
class IngestReport:
    results: tuple[IngestResult, ...]
    rows: tuple[IngestRow, ...]
    bytes_read: int = 0
    seconds: float = 0.0
    failed: tuple[IngestResult, ...] = field(default=())
    retried: tuple[str, ...] = ()   # on a cluster (`mocap_ingest.distributed`): the parse tasks run again
    workers: int = 0                # on a cluster: how many workers it had
    parsed_on_cluster: int = 0      # on a cluster: files sent to the workers (stored ones are not)

    @property
    def ok(self) -> bool:
        return not self.failed

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.results:
            out[r.status] = out.get(r.status, 0) + 1
        return out

    def to_json(self) -> dict[str, Any]:
        out = {"ok": self.ok, "counts": self.counts(), "seconds": self.seconds, "bytes": self.bytes_read,
               "results": [r.to_json() for r in self.results]}
        if self.workers:
            out.update(workers=self.workers, retried=list(self.retried), parsed_on_cluster=self.parsed_on_cluster)
        return out


def _manifest_jobs(folder: Path) -> list[IngestJob]:
    try:
        m = read_manifest(folder / MANIFEST_NAME, check_files=False)
    except SportscapError as exc:
        return [IngestJob(path=folder / MANIFEST_NAME, error=str(exc))]
    jobs = []
    for t in m.trials:
        c3ds = t.c3d_files()
        for f in c3ds:
            name = t.name if len(c3ds) == 1 else f"{t.name}-{Path(f).stem}"
            jobs.append(IngestJob(path=folder / f, manifest=m, trial_name=name, kind=t.kind,
                                  annotation=(folder / t.annotation) if t.annotation else None))
    return jobs


def collect_jobs(paths: Iterable[str | Path]) -> list[IngestJob]:
    """Expand files and folders into jobs, in a stable order, without duplicates."""
    jobs: list[IngestJob] = []
    seen: set[Path] = set()

    def add(job: IngestJob) -> None:
        key = job.path.resolve() if job.path.exists() else job.path
        if key not in seen:
            seen.add(key)
            jobs.append(job)

    for raw in paths:
        p = Path(raw)
        if not p.exists():
            add(IngestJob(path=p, error=f"{p}: no such file or folder"))
        elif p.is_dir() and (p / MANIFEST_NAME).is_file():
            for j in _manifest_jobs(p):
                add(j)
        elif p.is_dir():
            before = len(jobs)
            sessions = sorted(m.parent for m in p.rglob(MANIFEST_NAME))
            for s in sessions:
                for j in _manifest_jobs(s):
                    add(j)
            for f in sorted(q for q in p.rglob("*") if q.suffix.lower() == ".c3d"):
                if not any(s == f.parent or s in f.parents for s in sessions):
                    add(IngestJob(path=f))
            if len(jobs) == before:
                add(IngestJob(path=p, error=f"{p}: folder holds no .c3d file and no {MANIFEST_NAME}"))
        elif p.name == MANIFEST_NAME:
            for j in _manifest_jobs(p.parent):
                add(j)
        else:
            add(IngestJob(path=p))
    return jobs


def _rows(res: IngestResult) -> list[IngestRow]:
    if not res.ok:
        return [IngestRow(file=res.path, status="failed", error=res.error)]
    rows = []
    for rec, d in zip(res.trials, res.details or [{}] * len(res.trials)):
        why = (f"new revision: {d['revision_reason']}",) if res.status == "new revision" and d.get("revision_reason") \
            else ()
        rows.append(IngestRow(file=res.path, status=res.status, trial_id=rec.trial_id, frames=rec.frames,
                              rate_hz=rec.rate_hz, markers=rec.markers, matched=int(d.get("matched", 0)),
                              missing=float(rec.missing), unknown=len(d.get("unknown_labels", [])),
                              events=int(d.get("events", 0)), warnings=why + tuple(d.get("warnings", ()))))
    return rows


# Parses kept from the up-axis pass for the ingest pass (they are not read twice), up to this many bytes.
KEEP_PARSED_BYTES = 512 * 1024 * 1024


def session_axes(jobs: Iterable[IngestJob], store, *, up_axis: str | None = None, reader: Any = None,
                 safe: bool = True, allow_truncated: bool = False, keep: dict[Path, Any] | None = None,
                 label_map: dict[str, str] | None = None,
                 evidence: Callable[[IngestJob], tuple[Any, Any]] | None = None,
                 ) -> tuple[dict[str, SessionAxis], dict[Path, str]]:
    """The up axis of every session the jobs go to, decided once per session before any of its files is
    written: --up-axis, else session.toml's up_axis, else the evidence of the static trials (the batch's and
    the stored ones), else of all its trials jointly (`axes.session_up_axis`).

    Returns (session id -> SessionAxis, path -> error of the files that could not be read for it). Files
    parsed for their evidence go into `keep` (path -> ParsedFile, up to KEEP_PARSED_BYTES in all).
    evidence(job) -> (AxisEvidence, ParsedFile or None), raising what reading the file raises: where a file's
    evidence comes from (default `Store.file_axis_evidence`, parsed here; `mocap_ingest.distributed` gives
    what its workers parsed). The decision is this function's either way.
    """
    from mocap_ingest.store.store import default_kind, session_id_for

    by_session: dict[str, list[IngestJob]] = {}
    for j in jobs:
        if not j.error:
            by_session.setdefault(session_id_for(j.path, j.manifest), []).append(j)
    given = parse_axis(up_axis) if up_axis else None
    axes: dict[str, SessionAxis] = {}
    errors: dict[Path, str] = {}
    for sid, js in by_session.items():
        m = next((j.manifest for j in js if j.manifest is not None), None)
        if given:
            axes[sid] = SessionAxis(given, "given (--up-axis)", source="given")
            continue
        if m is not None and m.up_axis:
            axes[sid] = SessionAxis(parse_axis(m.up_axis), "session.toml up_axis", source="given")
            continue
        items = store.session_evidence(sid, exclude_files={j.path.name for j in js})
        statics = [j for j in js if (j.kind or default_kind(j.path)) == "static"]
        # the static trials first: when they show a standing body, the motion trials need not be read twice
        for batch in (statics, [j for j in js if j not in statics]):
            for j in batch:
                try:
                    ev, parsed = evidence(j) if evidence is not None else store.file_axis_evidence(
                        j.path, reader=reader, safe=safe, allow_truncated=allow_truncated,
                        label_map=job_label_map(j, label_map))
                except SportscapError as exc:  # its ingest would say the same: said once, read once
                    errors[j.path] = str(exc)
                    continue
                except Exception:  # noqa: BLE001 - no evidence from it; its own ingest reports the failure
                    continue
                if keep is not None and parsed is not None \
                        and sum(p.nbytes for p in keep.values()) + parsed.nbytes <= KEEP_PARSED_BYTES:
                    keep[j.path] = parsed
                items.append((j.trial_name or j.path.stem, j.kind or default_kind(j.path), ev))
            axes[sid] = session_up_axis(items)
            if axes[sid].source == "static":
                break
    return axes, errors


def job_label_map(job: IngestJob, label_map: dict[str, str] | None) -> dict[str, str]:
    """The label map a job's file is read with: its session.toml's [labels], then --label-map over it."""
    return {**(job.manifest.labels if job.manifest else {}), **(label_map or {})}


def _displayable(res: IngestResult) -> IngestResult:
    """The result with its path and error in display form (printable, storable)."""
    return replace(res, path=display_text(res.path), error=display_text(res.error) if res.error else res.error)


def _remove_leftovers(store, path: Path) -> None:
    """After a failed file: remove its raw object and arrays if no catalog row refers to them (under the
    store's write lock, so a concurrent ingest of the same bytes cannot be between object and catalog)."""
    from core.identity import sha256_file

    with contextlib.suppress(Exception):
        sha = sha256_file(path)
        with store._locked():
            con = store._con
            if con.execute("SELECT 1 FROM files WHERE sha256 = ?", (sha,)).fetchone() is None:
                with contextlib.suppress(FileNotFoundError):
                    store.objects.path(sha).unlink()
            used = {r[0] for r in con.execute("SELECT array_path FROM revisions WHERE sha256 = ?", (sha,))}
            folder = store.root / "arrays" / sha[:2] / sha
            for h5 in folder.glob("*.h5") if folder.is_dir() else ():
                if h5.relative_to(store.root).as_posix() not in used:
                    h5.unlink()


def failed_job(job: IngestJob, error: str) -> IngestResult:
    """The result of a job that fails before `ingest_file` (no job could be formed, or the axis pass could not
    read the file)."""
    return _displayable(IngestResult(path=str(job.path), status="failed", error=error))


def ingest_job(store, job: IngestJob, session: SessionAxis, *, label_map: dict[str, str] | None = None,
               allow_truncated: bool = False, reader: Any = None, safe: bool = True,
               parsed: Any = None) -> IngestResult:
    """Write one job into the store in its session's frame (`Store.ingest_file`); never raises for the file:
    a SportscapError is its one-line failure, any other exception an 'internal error' failure, after
    removing what it left in the store. parsed: a ParsedFile read from these bytes already."""
    labels = job_label_map(job, label_map)
    try:
        res = store.ingest_file(job.path, manifest=job.manifest, trial_name=job.trial_name, kind=job.kind,
                                annotation=job.annotation, up_axis=session,
                                allow_truncated=allow_truncated, reader=reader, safe=safe,
                                parsed=parsed, **({"label_map": labels} if labels else {}))
    except SportscapError as exc:
        res = IngestResult(path=str(job.path), status="failed", error=str(exc))
    except Exception as exc:  # a bug: this file's failure, not the batch's
        log.debug("ingest of %s failed", display_text(str(job.path)), exc_info=True)
        _remove_leftovers(store, job.path)
        what = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        res = IngestResult(path=str(job.path), status="failed",
                           error=f"{job.path}: {INTERNAL_ERROR} {what} "
                                 "(a bug in sportscap: please report it with the file)")
    res = _displayable(res)
    for w in res.warnings:
        if w.startswith("suspect data: "):
            log.warning("%s: %s", res.path, w)
    return res


def store_job(store, job: IngestJob, axes: dict[str, SessionAxis], unreadable: dict[Path, str], *,
              label_map: dict[str, str] | None, allow_truncated: bool, reader: Any, safe: bool,
              parsed: Any = None) -> tuple[IngestResult, int]:
    """One job once `session_axes` has run over its session: (its result, the bytes it stored, 0 if it
    failed). A job without a file or one the axis pass could not read fails as that said; the rest go to
    `ingest_job` in their session's frame (axes: session id -> axis)."""
    from mocap_ingest.store.store import session_id_for

    if job.error or job.path in unreadable:
        return failed_job(job, job.error or unreadable[job.path]), 0
    res = ingest_job(store, job, axes[session_id_for(job.path, job.manifest)], label_map=label_map,
                     allow_truncated=allow_truncated, reader=reader, safe=safe, parsed=parsed)
    return res, (job.path.stat().st_size if res.ok else 0)


def finish_report(results: list[IngestResult], nbytes: int, seconds: float, **extra) -> IngestReport:
    """The report of a batch: its results in job order, one row per trial."""
    rows = tuple(r for res in results for r in _rows(res))
    return IngestReport(results=tuple(results), rows=rows, bytes_read=nbytes, seconds=seconds,
                        failed=tuple(r for r in results if not r.ok), **extra)


def ingest_paths(paths: Iterable[str | Path], store, *, up_axis: str | None = None, allow_truncated: bool = False,
                 timeout_s: float | None = None, memory_mb: int | None = None, safe: bool = True,
                 progress: Callable[[int, int, str], None] | None = None,
                 label_map: dict[str, str] | None = None) -> IngestReport:
    """Ingest every file under `paths` into `store` (a `Store`); never raises for one bad file.

    progress(done, total, current_file) is called before each file and once at the end.
    label_map: raw label -> label for every file (`c3d_read.apply_label_map`), over a session.toml's [labels].
    """
    import time

    from mocap_ingest.safe_read import DEFAULT_MEMORY_MB, DEFAULT_TIMEOUT_S, SafeReader

    jobs = collect_jobs(paths)
    results: list[IngestResult] = []
    t0 = time.perf_counter()
    nbytes = 0
    with SafeReader(timeout_s=timeout_s or DEFAULT_TIMEOUT_S, memory_mb=memory_mb or DEFAULT_MEMORY_MB) as reader:
        parsed: dict[Path, Any] = {}
        axes, unreadable = session_axes(jobs, store, up_axis=up_axis, reader=reader, safe=safe,
                                        allow_truncated=allow_truncated, keep=parsed, label_map=label_map)
        for i, job in enumerate(jobs):
            if progress:
                progress(i, len(jobs), display_text(str(job.path)))
            res, n = store_job(store, job, axes, unreadable, label_map=label_map, allow_truncated=allow_truncated,
                               reader=reader, safe=safe, parsed=parsed.pop(job.path, None))
            results.append(res)
            nbytes += n
    if progress:
        progress(len(jobs), len(jobs), "")
    return finish_report(results, nbytes, time.perf_counter() - t0)
