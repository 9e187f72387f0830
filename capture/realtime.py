"""Keep Python's garbage collector from stalling a capture.

A full collection walks every tracked object: in a process that has imported torch, VTK and the rest of the
pipeline that is 50-70 ms (measured here: 300,000 objects), longer than a camera frame period and enough to
delay the sync-box reader thread's host timestamps by as much. While a capture runs, the objects that exist
at its start are moved to the collector's permanent generation (`gc.freeze`), so a collection only walks
what the capture itself allocates; they are handed back when the last capture in the process ends.
"""
from __future__ import annotations

import gc
import threading

__all__ = ["hold_gc", "release_gc"]

_lock = threading.Lock()
_depth = 0


def hold_gc() -> None:
    """Start a capture window (nestable: a recording inside an open sync-box session)."""
    global _depth
    with _lock:
        if _depth == 0:
            gc.collect()   # what is garbage now is not frozen with the rest
            gc.freeze()
        _depth += 1


def release_gc() -> None:
    """End a capture window; the last one unfreezes."""
    global _depth
    with _lock:
        if _depth == 0:
            return
        _depth -= 1
        if _depth == 0:
            gc.unfreeze()
