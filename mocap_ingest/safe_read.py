"""Parse untrusted C3D files in a child process with a memory cap and a timeout.

ezc3d segfaults, hangs or allocates without bound on some damaged files (byte flips measured here gave
all three). So the parse runs in a worker process (`python -m mocap_ingest.safe_read`) with RLIMIT_AS
set (default 2048 MB) and a per-file timeout (default 30 s); the parent gets plain numpy arrays back over
a private pipe (pickled; the worker is our own code) and turns every failure into one `C3DFormatError`
naming the file. A crashed or timed-out worker is replaced; a batch reuses one worker for speed.

Cheap pre-checks run in the parent first (exists, not a folder, not empty, C3D magic byte, header
sanity, file size against the header's frame count), so most junk never reaches ezc3d.
"""
from __future__ import annotations

import atexit
import os
import pickle
import selectors
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from core.errors import MissingFileError
from mocap_ingest.c3d_header import C3DHeader, read_header
from mocap_ingest.errors import C3DFormatError

__all__ = ["DEFAULT_TIMEOUT_S", "DEFAULT_MEMORY_MB", "SafeReader", "precheck", "safe_parse"]

DEFAULT_TIMEOUT_S = 30.0
DEFAULT_MEMORY_MB = 2048
_LEN = struct.Struct("<Q")


def precheck(path: str | Path, *, allow_truncated: bool = False) -> C3DHeader:
    """Checks that need no parser; returns the `C3DHeader`. Raises MissingFileError / C3DFormatError.

    allow_truncated: let a file shorter than its header through (the reader then keeps the frames it
    holds and warns); off by default, a short file is usually a broken copy.
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError("no such file", path=path)
    if path.is_dir():
        raise C3DFormatError("is a directory, not a C3D file", path=path)
    if not path.is_file():
        raise C3DFormatError("not a regular file", path=path)
    try:
        head = read_header(path)
    except OSError as exc:
        raise MissingFileError(f"cannot read ({exc.strerror or exc})", path=path) from None
    if head.data_block <= head.param_block:
        raise C3DFormatError(f"damaged header: data block {head.data_block} is not after the parameters "
                             f"(block {head.param_block})", path=path)
    if head.num_points > 0 and head.last_frame < head.first_frame:
        raise C3DFormatError("zero frames", path=path)
    clipped = head.last_frame >= 65534
    frame_bytes = (4 * head.num_points + head.analog_per_frame) * (4 if head.is_float else 2)
    data_at = (head.data_block - 1) * 512
    if not allow_truncated and not clipped and frame_bytes > 0 and head.size < data_at + head.expected_data_bytes:
        held = max(head.size - data_at, 0) // frame_bytes
        raise C3DFormatError(f"truncated: header says {head.num_frames} frames, file holds {held}", path=path)
    return head


def _send(fh, obj: Any) -> None:
    blob = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_LEN.pack(len(blob)) + blob)
    fh.flush()


class _WorkerDied(Exception):
    pass


class SafeReader:
    """A reusable capped parser process. `parse(path)` returns `parse_c3d`'s dict or raises C3DFormatError.

    Use as a context manager (or call `close()`); a worker that crashed or timed out is restarted on the
    next call. `last_peak_rss_mb` is the worker's peak resident memory after the last parse.
    """

    def __init__(self, *, timeout_s: float = DEFAULT_TIMEOUT_S, memory_mb: int = DEFAULT_MEMORY_MB):
        self.timeout_s = float(timeout_s)
        self.memory_mb = int(memory_mb)
        self._proc: subprocess.Popen | None = None
        self._rfd: int | None = None
        self.last_peak_rss_mb = 0.0
        self.restarts = 0

    def __enter__(self) -> SafeReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _start(self) -> None:
        rfd, wfd = os.pipe()
        env = dict(os.environ)
        # one thread each: BLAS pools reserve address space and would eat the memory cap
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        cmd = [sys.executable, "-m", "mocap_ingest.safe_read", str(wfd), str(self.memory_mb)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, pass_fds=(wfd,), env=env,
                                      start_new_session=True)
        os.close(wfd)
        self._rfd = rfd

    def _kill(self) -> int | None:
        proc, self._proc = self._proc, None
        if self._rfd is not None:
            os.close(self._rfd)
            self._rfd = None
        if proc is None:
            return None
        if proc.poll() is None:
            proc.kill()
        try:
            code = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            code = None
        for fh in (proc.stdin,):
            try:
                fh.close()
            except OSError:
                pass
        return code

    def close(self) -> None:
        """Stop the worker (it also stops by itself when the parent's end of its stdin closes)."""
        self._kill()

    def _read_exact(self, n: int, deadline: float) -> bytes:
        assert self._rfd is not None
        chunks, got = [], 0
        sel = selectors.DefaultSelector()
        sel.register(self._rfd, selectors.EVENT_READ)
        try:
            while got < n:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(timeout=left):
                    raise TimeoutError
                chunk = os.read(self._rfd, min(n - got, 1 << 20))
                if not chunk:
                    raise _WorkerDied
                chunks.append(chunk)
                got += len(chunk)
        finally:
            sel.close()
        return b"".join(chunks)

    def parse(self, path: str | Path, *, allow_truncated: bool = False) -> dict[str, Any]:
        """Pre-check, then parse `path` in the worker; every failure is a C3DFormatError naming the file."""
        path = Path(path)
        precheck(path, allow_truncated=allow_truncated)
        if self._proc is None or self._proc.poll() is not None:
            if self._proc is not None:
                self._kill()
                self.restarts += 1
            self._start()
        assert self._proc is not None and self._proc.stdin is not None
        deadline = time.monotonic() + self.timeout_s
        try:
            _send(self._proc.stdin, str(path.resolve()))
            size = _LEN.unpack(self._read_exact(_LEN.size, deadline))[0]
            status, payload, peak = pickle.loads(self._read_exact(size, deadline))
        except TimeoutError:
            self._kill()
            self.restarts += 1
            raise C3DFormatError(f"parser timed out after {self.timeout_s:g} s", path=path) from None
        except (_WorkerDied, BrokenPipeError, EOFError, pickle.UnpicklingError):
            code = self._kill()
            self.restarts += 1
            raise C3DFormatError(_death_reason(code, self.memory_mb), path=path) from None
        self.last_peak_rss_mb = float(peak)
        if status == "ok":
            return payload
        raise C3DFormatError(payload, path=path)


def _death_reason(code: int | None, memory_mb: int) -> str:
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "unknown"
        if -code == signal.SIGKILL:
            return f"parser killed (signal 9; memory cap {memory_mb} MB?)"
        return f"parser crashed (signal {-code}, {name})"
    return f"parser exited unexpectedly (exit code {code})"


# A SafeReader serves one caller at a time (one pipe to its process): one per thread and limits, closed at exit.
_LOCAL = threading.local()
_STARTED: list[SafeReader] = []


def shared_reader(timeout_s: float = DEFAULT_TIMEOUT_S, memory_mb: int = DEFAULT_MEMORY_MB) -> SafeReader:
    """This thread's reader for these limits, started on first use and kept (a parser process is ~0.1 s to
    start; a batch of files reuses it)."""
    key = (float(timeout_s), int(memory_mb))
    readers = _LOCAL.__dict__.setdefault("readers", {})
    if key not in readers:
        readers[key] = SafeReader(timeout_s=key[0], memory_mb=key[1])
        _STARTED.append(readers[key])
    return readers[key]


def safe_parse(path: str | Path, *, timeout_s: float = DEFAULT_TIMEOUT_S, memory_mb: int = DEFAULT_MEMORY_MB,
               reader: SafeReader | None = None, allow_truncated: bool = False) -> dict[str, Any]:
    """Parse one file safely; reuses this thread's reader for these limits unless `reader` is given."""
    reader = reader or shared_reader(timeout_s, memory_mb)
    return reader.parse(path, allow_truncated=allow_truncated)


@atexit.register
def _close_started() -> None:
    for r in _STARTED:
        r.close()


def _parser_message(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, MemoryError) or "bad_alloc" in text:
        return "parser ran out of memory (damaged sizes in the file?)"
    return f"parser error: {text[:300]}"


def _misbehave(fault: str) -> None:
    """What ezc3d does to damaged files, on demand: segfault, hang, or allocate without bound."""
    if fault.startswith("segv"):
        os.kill(os.getpid(), signal.SIGSEGV)
    elif fault.startswith("hang"):
        time.sleep(3600)
    elif fault.startswith("alloc"):
        blocks = []
        while True:
            blocks.append(bytearray(256 * 1024 * 1024))


def _worker(out_fd: int, memory_mb: int) -> None:
    """Child side: cap memory, then answer (path) requests on stdin with (status, payload, peak MB)."""
    import resource

    cap = memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core dumps from segfaults
    from mocap_ingest.c3d_parse import parse_c3d  # after the caps: numpy and ezc3d load under them

    out = os.fdopen(out_fd, "wb")
    inp = sys.stdin.buffer
    fault = os.environ.get("SPORTSCAP_C3D_WORKER_FAULT", "")  # tests: make the worker misbehave on purpose
    while True:
        head = inp.read(_LEN.size)
        if len(head) < _LEN.size:
            return
        path = pickle.loads(inp.read(_LEN.unpack(head)[0]))
        if fault and fault in Path(path).name:
            _misbehave(fault)
        try:
            reply: tuple = ("ok", parse_c3d(path))
        except C3DFormatError as exc:
            reply = ("err", exc.message)
        except BaseException as exc:  # ezc3d raises plain RuntimeError/MemoryError/IndexError on junk
            reply = ("err", _parser_message(exc))
            del exc
            traceback.clear_frames(sys.exc_info()[2]) if sys.exc_info()[2] else None
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        try:
            _send(out, (reply[0], reply[1], peak))
        except MemoryError:
            _send(out, ("err", "parser ran out of memory (damaged sizes in the file?)", peak))


if __name__ == "__main__":
    _worker(int(sys.argv[1]), int(sys.argv[2]))
