"""One BLAS thread for a block of small products, without threadpoolctl's per-call library scan.

`threadpoolctl.threadpool_limits` walks every loaded shared library on each call (6-10 ms here with torch,
numba and two OpenBLAS builds loaded); the fitter enters such a block per trial and per subject, so a demo
spent ~0.3 s scanning. A `ThreadpoolController` scans once; it is rebuilt when modules were imported since
(a new import may have loaded another BLAS), which stops happening once a process has warmed up.
"""
from __future__ import annotations

import sys
import threading
from contextlib import contextmanager
from typing import Iterator

from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]

_LOCK = threading.Lock()
_STATE: dict[str, object] = {}


def _controller() -> ThreadpoolController:
    with _LOCK:
        n = len(sys.modules)
        if _STATE.get("modules") != n:
            _STATE["controller"] = ThreadpoolController()
            _STATE["modules"] = n
        return _STATE["controller"]  # type: ignore[return-value]


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Limit every loaded BLAS to one thread for the block (restored after)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
