"""A stand-in camera for tests and benchmarks: blank frames paced by the real clock, some of them lost."""
from __future__ import annotations

import time

import numpy as np


class PacedBlankCamera:
    """`n` black frames at `fps` on the wall clock, as `capture.camera.record` reads a camera; the frames
    whose indices are in `drop` are lost by the 'driver' (the next frame arrives at its own time).

    size: (width, height) in pixels. Frames are (height, width, 3) uint8.
    """

    def __init__(self, n: int, size: tuple[int, int] = (32, 24), drop: set[int] = frozenset(), fps: float = 30.0):
        self.n, self.size, self.drop, self.fps = n, size, set(drop), fps
        self.i, self.t0 = 0, None

    def read(self):
        if self.t0 is None:
            self.t0 = time.monotonic()
        while self.i in self.drop:
            self.i += 1
        if self.i >= self.n:
            return False, None
        wait = self.t0 + self.i / self.fps - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self.i += 1
        return True, np.zeros((self.size[1], self.size[0], 3), np.uint8)

    def release(self) -> None:
        pass
