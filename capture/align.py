"""Map each video frame to a (fractional) mocap frame through the sync box's pulse train.

The chain: a frame's host grab time -> box time through the clock fit of the capture's epoch (offset +
drift, `capture.clock`) -> pulse position on the box's own clock -> mocap frame. The box triggers the
mocap system: pulse n (1 = the first after START) exposes mocap frame `(n - first_pulse) *
mocap_frames_per_pulse`. Pulse times on the box clock are fitted with a line in n (least squares), so
the pulse period is measured, not assumed, and lost PULSE lines do not matter.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.camera import FrameStamps, load_stamps
from capture.clock import ClockFit
from capture.errors import AlignmentError
from capture.synclog import SyncLog, load_sync_log
from core.atomic import atomic_write_text


@dataclass(frozen=True, eq=False)
class FrameAlignment:
    """video_frame (N,) int64; host_s, device_s (N,) float64 seconds; mocap_frame (N,) float64, fractional
    (frame k exposed at integer k); in_capture (N,) bool: between the first and the last pulse seen."""

    video_frame: np.ndarray
    host_s: np.ndarray
    device_s: np.ndarray
    mocap_frame: np.ndarray
    in_capture: np.ndarray
    clock: ClockFit
    pulse_period_s: float     # measured on the box clock
    first_pulse_device_s: float
    n_pulses: int             # highest pulse count seen
    epoch: int
    faults: dict

    @property
    def mocap_rate_hz(self) -> float:
        return 1.0 / self.pulse_period_s

    def nearest_mocap_frame(self) -> np.ndarray:
        """(N,) int64 nearest mocap frame, -1 outside the capture."""
        return np.where(self.in_capture, np.rint(self.mocap_frame), -1).astype(np.int64)

    def summary(self) -> dict:
        inside = self.mocap_frame[self.in_capture]
        return {"frames": int(self.video_frame.size), "frames_in_capture": int(self.in_capture.sum()),
                "mocap_frames": [float(inside.min()), float(inside.max())] if inside.size else None,
                "pulse_rate_hz": self.mocap_rate_hz, "n_pulses": self.n_pulses, "drift_ppm": self.clock.drift_ppm,
                "clock_residual_rms_us": self.clock.residual_rms_us, "epoch": self.epoch, "faults": self.faults}


def align_frames(sync: SyncLog, stamps: FrameStamps, *, first_pulse: int = 1, mocap_frames_per_pulse: int = 1,
                 epoch: int | None = None) -> FrameAlignment:
    """Align video frames (their host grab times) to mocap frames through the box's pulses."""
    e = sync.last_epoch() if epoch is None else epoch
    sel = sync.pulse_epoch == e
    n = sync.pulse_n[sel].astype(np.float64)
    d = sync.pulse_device_s[sel]
    if n.size < 2:
        raise AlignmentError(f"sync log has {n.size} pulse(s) in box epoch {e}; need >= 2 to align",
                             path=sync.source or None, hint="was the box STARTed during the recording?")
    clock = sync.clock_fit(e)
    A = np.stack([np.ones_like(n), n], axis=1)
    (c0, period), *_ = np.linalg.lstsq(A, d, rcond=None)
    if not period > 0:
        raise AlignmentError("pulse times do not increase with the pulse count", path=sync.source or None)
    dev = clock.host_to_device(stamps.host_s)
    pulse_pos = (dev - c0) / period                       # fractional pulse count at each frame
    mocap = (pulse_pos - first_pulse) * mocap_frames_per_pulse
    inside = (pulse_pos >= n.min() - 0.5) & (pulse_pos <= n.max() + 0.5) & (mocap >= -0.5)
    return FrameAlignment(stamps.frame, stamps.host_s, dev, mocap, inside, clock, float(period),
                          float(c0 + period * first_pulse), int(n.max()), e, sync.fault_counts())


def align_session(session: str | Path, **kwargs) -> FrameAlignment:
    """Align a recorded session folder (sync.jsonl + frames.csv)."""
    session = Path(session)
    stamps = session / "frames.csv"
    if not stamps.exists() and (session / "frames.csv.partial").exists():
        stamps = session / "frames.csv.partial"
    return align_frames(load_sync_log(session / "sync.jsonl"), load_stamps(stamps), **kwargs)


def write_alignment_csv(alignment: FrameAlignment, path: str | Path) -> Path:
    """video_frame, host_s, device_s, mocap_frame, in_capture per row (atomic write)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["video_frame", "host_s", "device_s", "mocap_frame", "in_capture"])
    for row in zip(alignment.video_frame, alignment.host_s, alignment.device_s, alignment.mocap_frame,
                   alignment.in_capture):
        w.writerow([int(row[0]), repr(float(row[1])), repr(float(row[2])), f"{row[3]:.6f}", int(row[4])])
    return atomic_write_text(path, buf.getvalue())


__all__ = ["FrameAlignment", "align_frames", "align_session", "write_alignment_csv"]
