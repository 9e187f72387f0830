"""Ingest many files on a Dask cluster: each file parsed on a worker (by the sandboxed parser,
`mocap_ingest.safe_read`, in the worker's own capped child process), the store written by this process alone.

Tasks, per distinct file content:
  parse-<sha256[:20]>-<options hash>      the file's bytes (sent in the task: workers need neither the files
                                          nor the store) -> a `ParsedFile` (its trials read in the lab frame,
                                          '+Y', or the parser's refusal), kept on the worker until written
  evidence-<same>                         that parse's up-axis evidence (small: the only thing fetched early)
The options hash covers the reader version, --allow-truncated, the file's label map and the parser's limits,
so the same bytes read the same way are one task, and a re-run sends nothing for bytes already stored read
that way (`Store.has_reading`).

The client writes exactly what the single-process `ingest_paths` writes: each session's up axis is decided
once, by `ingest.session_axes` itself, from the evidence of all its files (here: what the workers parsed), and
only once every file of the session is parsed; then the session's files are written in job order through
`ingest.ingest_job` (`Store.ingest_file` with the worker's parse), sessions in the order they come. So the
trial ids, revisions, sha256 and session frames are the single-process ones; a file the parser refuses fails
alone with the same one-line error. At most `4 x workers` files are in flight (their bytes are held by the
scheduler until parsed). Ctrl-C between or inside writes leaves the store consistent (`Store.ingest_file` is
atomic); a re-run skips what is stored. A worker that dies mid-parse: the scheduler parses the file again on
another worker and the client reports it (`retried`). Stored bytes the session's new up axis needs read again
are read by the client itself (its own sandboxed parser), as the single-process path does.
"""
from __future__ import annotations

import hashlib
import json
import logging
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable

from core.cluster import TaskPool, check_workers, failure_reason, own_client
from core.errors import SportscapError
from mocap_ingest.ingest import (IngestJob, IngestReport, collect_jobs, failed_job, finish_report,
                                 job_label_map, session_axes, store_job)
from mocap_ingest.store.store import READER_VERSION, ParsedFile, raise_parse_error

__all__ = ["ingest_cluster", "parse_key"]

log = logging.getLogger(__name__)
IN_FLIGHT_PER_WORKER = 4


# ---------------------------------------------------------------- the tasks (run on workers)
def _reader(timeout_s: float | None, memory_mb: int | None):
    """This worker thread's capped parser (a worker with several threads parses side by side, one each)."""
    from mocap_ingest.safe_read import DEFAULT_MEMORY_MB, DEFAULT_TIMEOUT_S, shared_reader

    return shared_reader(timeout_s or DEFAULT_TIMEOUT_S, memory_mb or DEFAULT_MEMORY_MB)


def _parse(data: bytes, allow_truncated: bool, labels: tuple[tuple[str, str], ...], timeout_s: float | None,
           memory_mb: int | None) -> ParsedFile:
    """What `Store.ingest_file` reads from these bytes, parsed in this worker's capped parser process."""
    from mocap_ingest.c3d_read import read_trials

    sha = hashlib.sha256(data).hexdigest()
    with tempfile.TemporaryDirectory(prefix="sportscap-ingest-") as tmp:
        path = Path(tmp) / "input.c3d"  # the reader uses a file's path only to name it in errors
        path.write_bytes(data)
        try:
            trials = read_trials(path, up_axis="+Y", safe=True, reader=_reader(timeout_s, memory_mb),
                                 allow_truncated=allow_truncated, label_map=dict(labels) or None)
        except SportscapError as exc:  # the client raises it again naming the user's file
            return ParsedFile(sha, (), bool(allow_truncated), labels, error=(type(exc), exc.message, exc.hint))
    return ParsedFile(sha, tuple(trials), bool(allow_truncated), labels)


def _evidence(parsed: ParsedFile):
    """(the parse's up-axis evidence or None, its error or None): `Store.file_axis_evidence` of a parse."""
    from mocap_ingest.axes import AxisEvidence, trial_axis_evidence

    if parsed.error is not None:
        return None, parsed.error
    return AxisEvidence.pooled([trial_axis_evidence(t) for t in parsed.trials]), None


# ---------------------------------------------------------------- the client
def parse_key(sha: str, *, allow_truncated: bool, labels: tuple, timeout_s: float | None,
              memory_mb: int | None) -> str:
    """The parse task's key: the bytes' sha256 and everything that changes what parsing them gives."""
    opts = json.dumps({"reader": READER_VERSION, "allow_truncated": bool(allow_truncated), "labels": list(labels),
                       "timeout_s": timeout_s, "memory_mb": memory_mb}, sort_keys=True)
    return f"parse-{sha[:20]}-{hashlib.sha256(opts.encode()).hexdigest()[:12]}"


def ingest_cluster(paths: Iterable[str | Path], store, *, up_axis: str | None = None, allow_truncated: bool = False,
                   timeout_s: float | None = None, memory_mb: int | None = None,
                   label_map: dict[str, str] | None = None, workers: int | None = None,
                   scheduler: str | None = None, client=None,
                   progress: Callable[[int, int, str], None] | None = None,
                   on_written: Callable[[IngestJob], None] | None = None) -> IngestReport:
    """`ingest_paths` with the parsing on a Dask cluster: `client` (a distributed.Client), else `scheduler`
    (tcp://HOST:8786), else a LocalCluster of `workers` processes. `store` is an open `Store`; the report is
    the single-process one (results in job order) with `retried` and `workers`. progress(done, total, file)
    counts files written; on_written(job) is called after each."""
    if client is None and scheduler is None:
        check_workers(workers)  # before any work
    t0 = time.perf_counter()
    jobs = collect_jobs(paths)
    with own_client(client, workers, scheduler) as c:
        run = _Run(c, store, jobs, up_axis=up_axis, allow_truncated=allow_truncated, timeout_s=timeout_s,
                   memory_mb=memory_mb, label_map=label_map, progress=progress, on_written=on_written)
        run.go()
    for line in run.retried:
        log.warning(line)
    return finish_report(run.results, run.nbytes, time.perf_counter() - t0, retried=tuple(run.retried),
                         workers=run.workers, parsed_on_cluster=len(run.users))


class _Run:
    def __init__(self, client, store, jobs: list[IngestJob], *, up_axis, allow_truncated, timeout_s, memory_mb,
                 label_map, progress, on_written):
        from mocap_ingest.store.store import session_id_for

        self.client, self.store, self.jobs = client, store, jobs
        self.up_axis, self.allow_truncated, self.label_map = up_axis, allow_truncated, label_map
        self.timeout_s, self.memory_mb = timeout_s, memory_mb
        self.progress, self.on_written = progress, on_written
        self.results: list[Any] = [failed_job(j, j.error) if j.error else None for j in jobs]
        self.sessions: dict[str, list[int]] = {}     # session id -> its jobs, in job order
        for i, j in enumerate(jobs):
            if not j.error:
                self.sessions.setdefault(session_id_for(j.path, j.manifest), []).append(i)
        self.index = {j.path: i for i, j in enumerate(jobs)}
        self.key: dict[int, str] = {}          # job -> its parse task (jobs sent to no worker have none)
        self.sha: dict[int, str] = {}
        self.users: dict[str, list[int]] = {}  # parse key -> the jobs it serves (the same bytes twice: one task)
        self.parse_f: dict[str, Any] = {}
        self.outcome: dict[str, tuple] = {}    # parse key -> (evidence, error) once its evidence task ended
        self.next_job = 0
        self.nbytes = 0
        self.written = 0
        self.retried: list[str] = []
        self.workers = len(client.scheduler_info().get("workers", {}))
        self.window = IN_FLIGHT_PER_WORKER * max(1, self.workers)

    def go(self) -> None:
        from mocap_ingest.safe_read import DEFAULT_MEMORY_MB, DEFAULT_TIMEOUT_S, SafeReader

        order = list(self.sessions)
        if self.progress:
            self.progress(0, len(self.jobs), "")
        # the client's own sandboxed parser, for what no worker parsed (see the module's last lines)
        with SafeReader(timeout_s=self.timeout_s or DEFAULT_TIMEOUT_S,
                        memory_mb=self.memory_mb or DEFAULT_MEMORY_MB) as reader, TaskPool(self.client) as pool:
            self.pool, self.reader = pool, reader
            self._fill()
            order = self._write_ready(order)
            for f, (kind, key) in pool.finished():
                if kind == "evidence":
                    self.outcome[key] = f.result() if f.status == "finished" else (None, (
                        SportscapError, f"parsing it on the cluster failed ({failure_reason(f)})", None))
                    self._fill()
                    order = self._write_ready(order)
            order = self._write_ready(order)
            assert not order, order  # every session written
            self.retried = pool.reruns(self._describe)
        if self.progress:
            self.progress(len(self.jobs), len(self.jobs), "")

    def _describe(self, key: str, meaning) -> str:
        return ", ".join(str(self.jobs[i].path) for i in self.users.get(meaning[1], ()))

    def _fill(self) -> None:
        """Send the next files, in job order, while fewer than `window` parses are unfinished."""
        from mocap_ingest.safe_read import precheck

        while self.next_job < len(self.jobs) and self.pool.pending < 2 * self.window:  # 2 tasks a file
            i, job = self.next_job, self.jobs[self.next_job]
            self.next_job += 1
            if job.error:
                continue
            try:  # a file refused here is refused again, the same way, where the single-process path refuses it
                precheck(job.path, allow_truncated=self.allow_truncated)
                data = job.path.read_bytes()
            except (SportscapError, OSError):
                continue
            sha = self.sha[i] = hashlib.sha256(data).hexdigest()
            labels = job_label_map(job, self.label_map)
            if self.store.has_reading(sha, allow_truncated=self.allow_truncated, label_map=labels or None):
                continue  # stored, read this way: `ingest_file` finds it unchanged (resume, re-run)
            lab = tuple(sorted(labels.items()))
            key = self.key[i] = parse_key(sha, allow_truncated=self.allow_truncated, labels=lab,
                                          timeout_s=self.timeout_s, memory_mb=self.memory_mb)
            self.users.setdefault(key, []).append(i)
            if key not in self.parse_f:  # (again, if its result was released since and a failed write needs it)
                self.parse_f[key] = self.pool.submit(_parse, data, self.allow_truncated, lab, self.timeout_s,
                                                     self.memory_mb, key=key, meaning=("parse", key))
                self.pool.submit(_evidence, self.parse_f[key], key=key.replace("parse-", "evidence-", 1),
                                 meaning=("evidence", key))
            del data

    def _ready(self, sid: str) -> bool:
        js = self.sessions[sid]
        return self.next_job > js[-1] and all(self.key.get(i) is None or self.key[i] in self.outcome for i in js)

    def _write_ready(self, order: list[str]) -> list[str]:
        """Write the sessions whose files are all parsed, in order (a later one waits for an earlier one)."""
        while order and self._ready(order[0]):
            self._write_session(order.pop(0))
        return order

    def _evidence_of(self, job: IngestJob):
        """`Store.file_axis_evidence` of a job, from what its worker parsed."""
        from mocap_ingest.safe_read import precheck

        i = self.index[job.path]
        key = self.key.get(i)
        if key is None:  # sent to no worker: stored already, or refused before reading (it raises so again)
            return self.store.file_axis_evidence(job.path, reader=self.reader, safe=True,
                                                 allow_truncated=self.allow_truncated,
                                                 label_map=job_label_map(job, self.label_map))
        precheck(job.path, allow_truncated=self.allow_truncated)
        stored = self.store._stored_evidence(self.sha[i])  # the same bytes stored by an earlier session
        if stored is not None:
            return stored, None
        ev, error = self.outcome[key]
        raise_parse_error(error, job.path)
        return ev, None

    def _parsed(self, i: int) -> ParsedFile | None:
        key = self.key.get(i)
        if key is None:
            return None
        f = self.parse_f[key]
        if f.status not in ("error", "cancelled"):  # pending: lost with a worker since, being parsed again
            try:
                return f.result()
            except Exception:  # noqa: BLE001 - failed meanwhile: its evidence task said why
                pass
        _, error = self.outcome[key]
        return ParsedFile(self.sha[i], (), bool(self.allow_truncated),
                          tuple(sorted(job_label_map(self.jobs[i], self.label_map).items())), error=error)

    def _write_session(self, sid: str) -> None:
        from mocap_ingest.trial import display_text

        js = [self.jobs[i] for i in self.sessions[sid]]
        axes, unreadable = session_axes(js, self.store, up_axis=self.up_axis, allow_truncated=self.allow_truncated,
                                        label_map=self.label_map, evidence=self._evidence_of)
        for i in self.sessions[sid]:
            job = self.jobs[i]
            self.results[i], n = store_job(self.store, job, axes, unreadable, label_map=self.label_map,
                                           allow_truncated=self.allow_truncated, reader=self.reader, safe=True,
                                           parsed=None if job.path in unreadable else self._parsed(i))
            self.nbytes += n
            self.written += 1
            if self.progress:
                self.progress(self.written, len(self.jobs), display_text(str(job.path)))
            if self.on_written:
                self.on_written(job)
        done = {k for i in self.sessions[sid] if (k := self.key.get(i))
                and all(self.results[u] is not None for u in self.users[k])}
        self.pool.release([k for k in done] + [k.replace("parse-", "evidence-", 1) for k in done], self._describe)
        for k in done:
            self.parse_f.pop(k, None)
