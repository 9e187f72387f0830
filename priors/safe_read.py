"""Check a user-named prior artifact in a worker process before this one opens it.

`read_artifact` refuses links, unknown members and oversized declarations before it reads data, but the
HDF5 library itself segfaults on some damaged metadata (random single-bit flips of an artifact: about 1 in
800 measured, inside h5py's attribute read). So the CLI reads files the user names (`priors verify FILE`,
`priors show FILE`, ...) once in `python -m priors.safe_read` with a memory cap and a timeout; a crash
there is one ArtifactFormatError naming the file. Registry pulls need no worker: their bytes are checked
against the published sha256 before HDF5 sees them.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from core import errors as core_errors
from core.errors import SportscapError
from priors import errors as prior_errors
from priors.artifact import require_file
from priors.errors import ArtifactFormatError

__all__ = ["DEFAULT_TIMEOUT_S", "DEFAULT_MEMORY_MB", "check_artifact_file"]

DEFAULT_TIMEOUT_S = 60.0
DEFAULT_MEMORY_MB = 2048


def check_artifact_file(path: str | Path, *, timeout_s: float = DEFAULT_TIMEOUT_S,
                        memory_mb: int = DEFAULT_MEMORY_MB) -> None:
    """Read and verify `path` in a capped worker; raise what `read_artifact` would, or ArtifactFormatError
    when the worker crashed, ran out of memory or time. Returns None when the file reads cleanly."""
    path = require_file(path, "prior artifact")
    env = dict(os.environ)
    # one thread each: BLAS pools reserve address space and would eat the memory cap
    env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "priors.safe_read", str(memory_mb), str(path)]  # same cwd: errors name it as given
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env,
                              start_new_session=True)
    except subprocess.TimeoutExpired:
        raise ArtifactFormatError(f"reading it did not finish in {timeout_s:.0f} s; the file is damaged",
                                  path=path) from None
    if proc.returncode < 0:
        name = signal.Signals(-proc.returncode).name
        raise ArtifactFormatError(f"the HDF5 library crashed reading it ({name}); the file is damaged", path=path)
    try:
        reply = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise ArtifactFormatError(f"reading it failed ({last[:200]})", path=path) from None
    if reply.get("ok"):
        return
    cls = getattr(prior_errors, reply.get("type", ""), None) or getattr(core_errors, reply.get("type", ""), None)
    if not (isinstance(cls, type) and issubclass(cls, SportscapError)):
        cls = ArtifactFormatError
    raise cls(reply.get("message", "unreadable"), path=reply.get("path"), hint=reply.get("hint"))


def _fault(name: str) -> None:
    """Tests: behave like the HDF5 library on a file it cannot cope with."""
    fault = os.environ.get("SPORTSCAP_PRIOR_WORKER_FAULT", "")
    if fault and fault in name:
        if fault.startswith("segv"):
            os.kill(os.getpid(), signal.SIGSEGV)
        elif fault.startswith("alloc"):
            blocks = []
            while True:
                blocks.append(bytearray(256 * 1024 * 1024))


def _worker(memory_mb: int, path: str) -> None:
    import resource

    cap = memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core dumps from segfaults
    from priors.artifact import read_artifact

    try:
        _fault(Path(path).name)
        read_artifact(path, verify=True)
        reply: dict = {"ok": True}
    except SportscapError as exc:
        reply = {"type": type(exc).__name__, "message": exc.message, "hint": exc.hint,
                 "path": None if exc.path is None else str(exc.path)}
    except MemoryError:
        reply = {"type": "ArtifactFormatError", "message": f"reading it needs more than {memory_mb} MB; the file "
                 "is damaged", "path": path}
    print(json.dumps(reply), flush=True)


if __name__ == "__main__":
    _worker(int(sys.argv[1]), sys.argv[2])
