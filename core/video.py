"""Video clips a web browser plays: VP8 in WebM, through the FFmpeg inside the OpenCV wheel.

The OpenCV wheel's FFmpeg has libvpx but no H.264 encoder, and browsers refuse MPEG-4 Part 2 (mp4v) with
MEDIA_ERR_SRC_NOT_SUPPORTED; VP8 WebM plays in Chromium, Firefox and Safari (14.1+). VP8 is used rather than
VP9 because it encodes about 3x faster here at the same small size. Written to a temp name beside the
target (OpenCV picks the container from the file name) and renamed when complete.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from core.atomic import atomic_path
from core.errors import SportscapError

SUFFIX = ".webm"
FOURCC = "VP80"


class VideoWriteError(SportscapError):
    """OpenCV could not open or write the video file."""


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Capture what C code writes to fd 2 (FFmpeg's 'tag VP80 is not supported with codec id 139' note on
    every WebM open is noise to a user; other threads writing to stderr in those milliseconds land there too);
    the text is handed back so a real failure can still say why."""
    text: list[str] = []
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield text
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text.append(sink.read().decode("utf-8", "replace"))


def write_webm(frames: Iterable[np.ndarray], path: str | Path, fps: float, *, bgr: bool = False) -> Path:
    """Write uint8 frames (H, W, 3), RGB (or BGR with bgr=True), all the same size, to `path` (.webm).

    Returns the path written; raises VideoWriteError (naming the file) when there are no frames or OpenCV
    cannot open a VP8 writer. A failure leaves no file behind.
    """
    import cv2

    path = Path(path)
    if path.suffix != SUFFIX:
        raise ValueError(f"a WebM video needs a {SUFFIX} name, not {path.name}")
    with atomic_path(path) as tmp:
        named = tmp.with_name(tmp.name + SUFFIX)
        writer = None
        n = 0
        try:
            for frame in frames:
                frame = np.ascontiguousarray(frame)
                if writer is None:
                    h, w = frame.shape[:2]
                    with _captured_stderr() as said:
                        writer = cv2.VideoWriter(str(named), cv2.VideoWriter_fourcc(*FOURCC), float(fps), (w, h))
                    if not writer.isOpened():
                        why = [line for line in said[0].splitlines() if "not supported" not in line]
                        raise VideoWriteError("OpenCV cannot open a VP8 (WebM) writer"
                                              + (f": {why[-1].strip()}" if why else ""), path=path,
                                              hint="the opencv-python wheel's FFmpeg has libvpx; a system "
                                                   "OpenCV may lack it")
                writer.write(frame if bgr else cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
                n += 1
            if n == 0:
                raise VideoWriteError("no frames to write", path=path)
            writer.release()
            named.replace(tmp)
        except BaseException:
            if writer is not None:
                writer.release()
            named.unlink(missing_ok=True)
            raise
    return path
