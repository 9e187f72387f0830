"""The Dask plumbing every distributed command shares (`fit --workers`, `ingest --workers`): connecting to a
cluster (or starting a local one), a pool of keyed tasks collected as they finish with Ctrl-C cancelling the
rest, and asking the scheduler which tasks it had to run again because their worker died.

The commands keep their own tasks and their own writing; this module never touches a store. Workers compute,
the client (this process) is the one writer: `TaskPool.finished()` hands each finished task to the caller in
the order it was submitted (among those that finished together), once.
"""
from __future__ import annotations

import contextlib
import logging
from typing import Any, Callable, Iterator

from core.errors import SportscapError, UserInputError

__all__ = ["POLL_S", "TaskPool", "check_workers", "connect", "failure_reason", "local_client", "own_client",
           "reruns"]

POLL_S = 0.25  # the client's wait for the next finished task, between looks at Ctrl-C


def connect(workers: int | None = None, scheduler: str | None = None):
    """(client, cluster or None): a LocalCluster of `workers` processes, or the scheduler at `scheduler`."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserInputError("--workers/--scheduler need Dask distributed (pip install 'sportscap[dask]')") from None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="30s"), None
        except (OSError, TimeoutError) as exc:
            raise SportscapError(f"cannot reach the Dask scheduler {scheduler} ({' '.join(str(exc).split())})",
                                 hint="start one with 'dask scheduler' (port 8786), or use --workers N") from None
    check_workers(workers)
    # the in-process scheduler's info lines (dashboard hints) are not the user's business; warnings stay
    logging.getLogger("distributed").setLevel(max(logging.WARNING, logging.getLogger("distributed").level))
    # ":0": a free port for the dashboard (None would take 8787 and warn when another cluster has it).
    # One fitter thread per worker (SPORTSCAP_FIT_THREADS, default 2): the cluster's parallelism is its worker
    # processes, one per core; two solver threads in each of N workers would run 2N threads on N cores.
    # CRITICAL: a worker's shutdown heartbeat error (a traceback) is not the user's business; failures of
    # tasks reach the user through TaskPool's one-line reports.
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.CRITICAL, env={"SPORTSCAP_FIT_THREADS": "1"})
    return Client(cluster), cluster


def check_workers(workers: int | None) -> None:
    """--workers N is refused before any work when N < 1 (one line, exit 2)."""
    if workers is None or workers < 1:
        raise UserInputError(f"--workers must be >= 1, got {workers}")


class own_client:
    """`with own_client(client, workers, scheduler) as c:` the given client, else one connected here (and closed,
    with its local cluster, on the way out)."""

    def __init__(self, client=None, workers: int | None = None, scheduler: str | None = None):
        self.client, self._args, self._cluster, self._own = client, (workers, scheduler), None, client is None

    def __enter__(self):
        if self._own:
            self.client, self._cluster = connect(*self._args)
        return self.client

    def __exit__(self, *exc) -> None:
        if self._own:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()


@contextlib.contextmanager
def local_client(workers: int, wait_s: float = 300.0):
    """`with local_client(n) as c:` a client on a fresh LocalCluster of n processes (as `--workers n` starts
    one) whose n workers are up (waited for up to wait_s), closed with its cluster after the block."""
    with own_client(workers=workers) as client:
        client.wait_for_workers(workers, timeout=wait_s)
        yield client


class TaskPool:
    """Keyed tasks on `client`, each with what it means to the caller; `finished()` yields (future, meaning)
    as tasks end. Used as a context manager: an exception in the block (Ctrl-C included) cancels every task
    not yet collected, so what the caller saved stays and nothing more arrives.

    Keys are the caller's content hashes: Dask runs one task per key, so the same work asked twice runs once.
    """

    def __init__(self, client):
        self.client = client
        self.meaning: dict[str, Any] = {}
        self._order: dict[str, int] = {}
        self._pending: dict[str, Any] = {}
        self._held: dict[str, Any] = {}    # every collected task's future until `release`: the scheduler
        self._retried: list[str] = []      # forgets a released task, and with it how often it was rerun
        self.done = 0

    def __enter__(self) -> TaskPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self._pending:
            self.client.cancel(list(self._pending.values()))

    @property
    def total(self) -> int:
        return len(self.meaning)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def submit(self, fn: Callable, *args, key: str, meaning: Any = None, collect: bool = True):
        """Submit `fn(*args)` under `key`. collect=False: an input other tasks take (not yielded, not counted)."""
        f = self.client.submit(fn, *args, key=key, pure=False)
        if collect and key not in self._order:
            self.meaning[key] = meaning
            self._order[key] = len(self._order)
            self._pending[key] = self._held[key] = f
        return f

    def finished(self, poll_s: float = POLL_S) -> Iterator[tuple[Any, Any]]:
        """(future, meaning) of each task once it is finished, failed or cancelled, until none is pending
        (tasks submitted meanwhile included). Returns after each `poll_s` without a finished task only to
        look again, so Ctrl-C is seen within `poll_s`."""
        from distributed import wait

        while self._pending:
            try:
                ended, _ = wait(list(self._pending.values()), timeout=poll_s, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for f in sorted(ended, key=lambda f: self._order[f.key]):
                if f.status not in ("finished", "error", "cancelled"):
                    continue  # done a moment ago, its result lost with a dead worker since: being recomputed
                if self._pending.pop(f.key, None) is None:
                    continue
                self.done += 1
                yield f, self.meaning[f.key]

    def release(self, keys, describe: Callable[[str, Any], str]) -> None:
        """Let the cluster forget the results of these collected tasks (they are saved), asking the scheduler
        first whether it had to rerun them (kept for `reruns`)."""
        keys = [k for k in keys if k in self._held and k not in self._pending]
        if keys:
            self._retried += reruns(self.client, {k: self.meaning[k] for k in keys}, describe)
            for k in keys:
                del self._held[k]

    def reruns(self, describe: Callable[[str, Any], str]) -> list[str]:
        """'KEY (WHAT): its worker died N time(s) ...' for each of our tasks the scheduler ran again (those
        released before included); describe(key, meaning) says WHAT (the trial, the file)."""
        held = {k: self.meaning[k] for k in self._held}
        return self._retried + (reruns(self.client, held, describe) if held else [])


def reruns(client, meaning: dict[str, Any], describe: Callable[[str, Any], str]) -> list[str]:
    """The tasks of `meaning` (key -> what) that the scheduler had to run again because their worker died
    (TaskState.suspicious counts the deaths of workers that were running it), as report lines."""
    def suspicious(dask_scheduler, keys):  # runs on the scheduler; a closure, so it needs none of our modules
        return {k: dask_scheduler.tasks[k].suspicious for k in keys if k in dask_scheduler.tasks}

    try:
        counts = client.run_on_scheduler(suspicious, keys=list(meaning))
    except Exception as exc:  # a scheduler that refuses run_on_scheduler: say so rather than guess
        return [f"could not ask the scheduler which tasks were rerun ({type(exc).__name__}: {exc})"]
    return [f"{k} ({describe(k, meaning[k])}): its worker died {n} time(s) while running it; run again on another"
            for k, n in counts.items() if n]


def failure_reason(future) -> str:
    """One line for a task that did not finish: a SportscapError's message, else 'Type: message'."""
    try:
        exc = future.exception()
    except Exception as err:  # cancelled
        exc = err
    reason = exc.message if isinstance(exc, SportscapError) else f"{type(exc).__name__}: {exc}"
    return " ".join(str(reason).split())
