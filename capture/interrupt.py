"""Ctrl-C as "stop" rather than "abort" for open-ended captures (a live camera with no --frames/--seconds).

Without this, SIGINT raises KeyboardInterrupt somewhere inside the grab loop: the half-written video is
thrown away and a technician who ends a take with Ctrl-C loses it. Inside `interrupt_flag()` the first
Ctrl-C only sets a flag that the loop checks between frames, so the take is closed like any other; a second
Ctrl-C raises KeyboardInterrupt as usual (a hard abort). Signal handlers can only be set from the main
thread; elsewhere the flag is never set and Ctrl-C behaves as before.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["interrupt_flag"]


@contextlib.contextmanager
def interrupt_flag() -> Iterator[threading.Event]:
    """An Event set by the first SIGINT while the block runs; the previous handler is restored on exit."""
    ev = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield ev
        return

    def handler(signum, frame):
        if ev.is_set():
            raise KeyboardInterrupt
        ev.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield ev
    finally:
        signal.signal(signal.SIGINT, previous)
