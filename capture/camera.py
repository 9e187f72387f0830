"""Reference cameras: read frames (OpenCV device or video file), write them with per-frame stamps.

A session folder after `record`:

    video.avi | video.mp4   frames as captured (MJPG/AVI or mp4v/MP4; H.264 is not in the OpenCV wheel)
    frames.csv              one row per written frame: frame, host_s, pulse_n, pulse_host_s, pulse_device_s
    sync.jsonl              the sync-box log, when a box was used (capture.synclog)
    record.json             summary: source, fps, size, codec, frames, dropped frames, box faults

The video is written to a hidden temp name with the right extension (OpenCV picks the container from it)
and renamed when complete. `frames.csv` is appended and flushed per frame as `frames.csv.partial`, renamed
at the end, so an interrupted recording keeps every stamp written (the partial file is the record).
`host_s` is the host monotonic clock when the frame was grabbed; `pulse_n` the last box pulse seen
then (-1 without a box). Dropped frames show as gaps in `host_s` (`detect_dropped_frames`).
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from capture.errors import AlignmentError, CameraError
from capture.interrupt import interrupt_flag
from capture.realtime import hold_gc, release_gc
from core.atomic import atomic_write_text
from core.errors import MissingFileError, UserInputError

log = logging.getLogger(__name__)

CODECS = {"MJPG": ".avi", "mp4v": ".mp4"}
STAMP_COLUMNS = ("frame", "host_s", "pulse_n", "pulse_host_s", "pulse_device_s")


class FrameSource(Protocol):
    """What `record` reads from: OpenCV capture or a fake in tests."""

    fps: float
    size: tuple[int, int]  # (width, height) pixels

    def read(self) -> tuple[bool, np.ndarray | None]: ...

    def release(self) -> None: ...


class OpenCVSource:
    """cv2.VideoCapture on a device index ("0") or a video file. `is_file` sources can be paced to fps."""

    def __init__(self, spec: str | int):
        import cv2

        self.spec = str(spec)
        self.is_file = not self.spec.isdigit()
        if self.is_file and not Path(self.spec).is_file():
            raise MissingFileError("video file not found", path=self.spec,
                                   hint="give a camera index such as 0 or an existing video file")
        self._cap = cv2.VideoCapture(self.spec if self.is_file else int(self.spec))
        if not self._cap.isOpened():
            what = "video file" if self.is_file else f"camera {self.spec}"
            raise CameraError(f"cannot open {what}", path=self.spec if self.is_file else None,
                              hint="is it a readable video?" if self.is_file else "is a camera plugged in?")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if 1.0 <= fps <= 1000.0 else 30.0
        self.size = (int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))

    def read(self) -> tuple[bool, np.ndarray | None]:
        ok, frame = self._cap.read()
        return bool(ok), frame if ok else None

    def release(self) -> None:
        self._cap.release()


@dataclass(frozen=True)
class DroppedFrames:
    """Gaps in the frame times: `gaps` are (index of the frame after the gap, frames missing there)."""

    n_dropped: int
    gaps: tuple[tuple[int, int], ...]
    nominal_interval_s: float

    def to_dict(self) -> dict:
        return {"n_dropped": self.n_dropped, "gaps": [list(g) for g in self.gaps],
                "nominal_interval_s": self.nominal_interval_s}


def detect_dropped_frames(host_s: np.ndarray, fps: float | None = None) -> DroppedFrames:
    """Frames missing between stamps, robust to host stalls.

    host_s: (N,) float64 seconds, the grab time of each written frame (monotonic clock).
    fps:    nominal rate; default: measured (median interval, refined by a line fit over the frames).

    With period T, frame i "should" be at t0 + (i + dropped_before_i) T, so D_i = round((t_i - t0)/T) - i
    counts drops so far, plus a transient excess while the host stalls and then catches up with a burst of
    queued frames. Drops only accumulate, so the count is the running minimum of D taken from the end:
    a stall followed by catch-up is not a drop; frames never delivered are.
    """
    t = np.asarray(host_s, dtype=np.float64)
    if t.size < 2:
        return DroppedFrames(0, (), 1.0 / fps if fps else float("nan"))
    period = 1.0 / fps if fps else float(np.median(np.diff(t)))
    if not period > 0:
        raise AlignmentError(f"frame times do not increase (median interval {period} s)")
    i = np.arange(t.size)
    for _ in range(2 if fps is None else 1):
        D = np.rint((t - t[0]) / period).astype(np.int64) - i
        drops = np.minimum.accumulate(D[::-1])[::-1]
        drops = np.maximum(drops - drops[0], 0)
        if fps is None:  # measure the period over the whole run (a "30 fps" camera may run at 29.97)
            period = float(np.polyfit(i + drops, t, 1)[0])
    inc = np.diff(drops, prepend=0)
    idx = np.flatnonzero(inc > 0)
    return DroppedFrames(int(drops[-1]), tuple((int(k), int(inc[k])) for k in idx), period)


@dataclass(frozen=True)
class RecordResult:
    video: Path
    stamps: Path
    summary: Path
    n_frames: int
    fps: float
    size: tuple[int, int]
    codec: str
    dropped: DroppedFrames
    box_faults: tuple[dict, ...]
    interrupted: bool = False   # ended by Ctrl-C (the take is complete up to there)


class _PulseSource(Protocol):
    @property
    def latest_pulse(self): ...


def _video_temp(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


def record(source: FrameSource, session: str | Path, *, frames: int | None = None, duration_s: float | None = None,
           codec: str = "MJPG", box: _PulseSource | None = None, pace: bool = False,
           clock: Callable[[], float] = time.monotonic, overwrite: bool = False,
           stop_when: Callable[[], bool] | None = None) -> RecordResult:
    """Record frames from `source` into the session folder until `frames`/`duration_s`/`stop_when()`/end of input.

    box:  anything with `.latest_pulse` (a `SyncBox`): its last pulse is stamped on each frame.
    pace: sleep to the source's fps (for file sources standing in for a live camera).
    stop_when: checked before each grab (e.g. "Nexus announced the capture stop").
    The first Ctrl-C (in the main thread) also ends the take normally (`interrupted`); a second one aborts.
    Ctrl-C counts from the call on: one before the first frame is grabbed is a `CameraError` (nothing recorded).
    """
    import cv2

    if codec not in CODECS:
        raise UserInputError(f"codec {codec!r} is not one of {sorted(CODECS)} (H.264 is not in the OpenCV wheel)")
    if frames is not None and frames < 1:
        raise UserInputError(f"--frames must be >= 1, got {frames}")
    session = Path(session)
    session.mkdir(parents=True, exist_ok=True)
    video = session / f"video{CODECS[codec]}"
    stamps = session / "frames.csv"
    for p in (video, stamps):
        if p.exists() and not overwrite:
            raise CameraError("already recorded here", path=p, hint="use a new --session folder")
    partial = session / "frames.csv.partial"
    tmp_video = _video_temp(video)
    writer = None
    n = 0
    times: list[float] = []
    # Ctrl-C means "stop" from here on, before hold_gc()'s collection (50-700 ms with the pipeline imported):
    # a Ctrl-C during it would otherwise abort with KeyboardInterrupt.
    with interrupt_flag() as ctrl_c:
        interrupted = held = False
        try:
            hold_gc()   # a full collection mid-capture would stall grabs and stamps by tens of ms (it collects now)
            held = True
            t_start = clock()   # after the collection: it must not eat into the pacing or the duration
            with open(partial, "w", encoding="utf-8", newline="") as fh:
                out = csv.writer(fh)
                out.writerow(STAMP_COLUMNS)
                fh.flush()
                while frames is None or n < frames:
                    if duration_s is not None and clock() - t_start >= duration_s:
                        break
                    if stop_when is not None and stop_when():
                        break
                    if ctrl_c.is_set():  # the first Ctrl-C ends the take; what was recorded is kept
                        interrupted = True
                        break
                    if pace:
                        wait = t_start + n / source.fps - clock()
                        if wait > 0:
                            time.sleep(wait)
                    ok, img = source.read()
                    t = clock()
                    p = box.latest_pulse if box is not None else None  # at the grab, not after the write
                    if not ok or img is None:
                        break
                    if img.ndim == 2:
                        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
                    if writer is None:
                        h, w = img.shape[:2]
                        writer = cv2.VideoWriter(str(tmp_video), cv2.VideoWriter_fourcc(*codec), float(source.fps),
                                                 (w, h))
                        if not writer.isOpened():
                            raise CameraError(f"OpenCV cannot write {codec} video", path=video)
                        size = (w, h)
                    elif img.shape[1::-1] != size:
                        raise CameraError(f"frame {n} is {img.shape[1]}x{img.shape[0]}, expected {size[0]}x{size[1]}")
                    writer.write(np.ascontiguousarray(img))
                    out.writerow([n, repr(t), p.n if p else -1, repr(p.host_s) if p else "nan",
                                  repr(p.device_s) if p else "nan"])
                    fh.flush()
                    times.append(t)
                    n += 1
                os.fsync(fh.fileno())
            if writer is None and interrupted:
                raise CameraError("recording stopped with Ctrl-C before the first frame: nothing was recorded",
                                  path=session)
            if writer is None:
                raise CameraError("no frames could be read from the source",
                                  path=getattr(source, "spec", None), hint="is the camera busy or the file empty?")
            writer.release()
            writer = None
            os.replace(tmp_video, video)
            os.replace(partial, stamps)
        finally:
            if held:
                release_gc()
            if writer is not None:
                writer.release()
            with contextlib.suppress(FileNotFoundError):
                tmp_video.unlink()
            if n == 0:  # nothing recorded: leave no half-made session behind
                with contextlib.suppress(FileNotFoundError):
                    partial.unlink()
        nominal = None if getattr(source, "is_file", False) and not pace else source.fps
        dropped = detect_dropped_frames(np.array(times), nominal)
        if dropped.n_dropped:
            log.warning("%d frame(s) dropped in %d gap(s)", dropped.n_dropped, len(dropped.gaps))
        faults = tuple(getattr(box, "faults", ()) or ())
        summary = session / "record.json"
        atomic_write_text(summary, json.dumps({
            "format": "sportscap.record", "version": 1, "source": getattr(source, "spec", type(source).__name__),
            "video": video.name, "stamps": stamps.name, "frames": n, "fps": float(source.fps), "size": list(size),
            "codec": codec, "dropped": dropped.to_dict(), "box_faults": list(faults), "interrupted": interrupted,
        }, indent=2))
        return RecordResult(video, stamps, summary, n, float(source.fps), size, codec, dropped, faults, interrupted)


@dataclass(frozen=True)
class FrameStamps:
    """frames.csv as arrays: frame (N,) int64, host_s (N,) float64, pulse_n (N,) int64 (-1: none),
    pulse_host_s, pulse_device_s (N,) float64 (NaN: none)."""

    frame: np.ndarray
    host_s: np.ndarray
    pulse_n: np.ndarray
    pulse_host_s: np.ndarray
    pulse_device_s: np.ndarray
    source: str = ""


def load_stamps(path: str | Path) -> FrameStamps:
    """Read a frames.csv (or an interrupted frames.csv.partial)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("frame stamps not found", path=path)
    text = path.read_text(encoding="utf-8")
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != STAMP_COLUMNS:
        raise AlignmentError(f"not a frame-stamp file (header must be {','.join(STAMP_COLUMNS)})", path=path)
    body = [r for r in rows[1:] if r]
    if body and len(body[-1]) != len(STAMP_COLUMNS):
        body = body[:-1]  # torn last row of an interrupted recording
    try:
        arr = np.array([[float(v) for v in r] for r in body], dtype=np.float64).reshape(-1, len(STAMP_COLUMNS))
    except ValueError as exc:
        raise AlignmentError(f"malformed row: {exc}", path=path) from None
    return FrameStamps(arr[:, 0].astype(np.int64), arr[:, 1], arr[:, 2].astype(np.int64), arr[:, 3], arr[:, 4],
                       source=str(path))


__all__ = ["CODECS", "DroppedFrames", "FrameSource", "FrameStamps", "OpenCVSource", "RecordResult",
           "detect_dropped_frames", "load_stamps", "record"]
