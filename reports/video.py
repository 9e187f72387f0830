"""Short MP4 clips (OpenCV mp4v; H.264 is not in the opencv wheel), written to a temp name then renamed."""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from core.atomic import atomic_path
from core.errors import SportscapError


class VideoWriteError(SportscapError):
    """OpenCV could not open or write the video file."""


def write_mp4(frames: Iterable[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write RGB uint8 frames (H, W, 3), all the same size, to an MP4 file at `fps`."""
    import cv2

    path = Path(path)
    with atomic_path(path.with_suffix(".mp4")) as tmp:
        tmp_mp4 = tmp.with_name(tmp.name + ".mp4")  # OpenCV picks the container from the extension
        writer = None
        n = 0
        try:
            for frame in frames:
                if writer is None:
                    h, w = frame.shape[:2]
                    writer = cv2.VideoWriter(str(tmp_mp4), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
                    if not writer.isOpened():
                        raise VideoWriteError("OpenCV cannot open an mp4v writer", path=path)
                writer.write(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR))
                n += 1
        finally:
            if writer is not None:
                writer.release()
        if n == 0:
            raise VideoWriteError("no frames to write", path=path)
        tmp_mp4.replace(tmp)
    return path.with_suffix(".mp4")
