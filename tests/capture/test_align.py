"""A recorded session (simulated box on a pty + a live-paced camera) aligned to mocap frames vs the truth."""
from __future__ import annotations


import numpy as np
import pytest

from capture.align import align_frames, align_session, write_alignment_csv
from capture.boxsim import PtyBox
from capture.camera import FrameStamps, record
from capture.errors import AlignmentError
from capture.synclog import load_sync_log
from capture.testing import PacedBlankCamera
from capture.syncbox import SyncBox


def test_session_alignment_within_a_frame(tmp_path):
    session = tmp_path / "session"
    with PtyBox(rate_hz=120, drift_ppm=100.0, offset_s=50.0) as sim:
        with SyncBox(sim.port, log_path=session / "sync.jsonl") as box:
            box.arm(rate_hz=120)
            box.start()
            assert box.wait_until(lambda b: b.latest_pulse is not None, 60)
            res = record(PacedBlankCamera(60, drop={20, 21}), session, box=box)
            for _ in range(3):
                box.ping()
            box.stop()
        start_dev = sim.start_device_s
        truth_of = lambda host: (np.array([sim.device_time(h) for h in host]) - start_dev) * 120.0
    # The two lost frames (source frames 20 and 21) are found. The count is exact; where it is put is not,
    # when the host stalls around the drop: a stall that spans it moves the gap to the stall's start (found
    # in an idle CI run: (16, 2)), never later. A stall at the very end adds drops no stamp can tell from
    # lost frames, so only gaps up to frame 20 are counted.
    assert sum(n for k, n in res.dropped.gaps if k <= 20) == 2, res.dropped.gaps
    al = align_session(session)
    err = np.abs(al.mocap_frame - truth_of(al.host_s))
    print(f"alignment error: max {err.max():.4f} mocap frames (120 Hz), drift {al.clock.drift_ppm:.1f} ppm")
    assert al.in_capture.all() and err.max() < 1.0
    # In practice ~0.01 frame: latency, not drift, bounds it. On a busy host (ms-late stretches of pulses,
    # see test_syncbox.py's drift test) the clock fit is off by up to ~its envelope scatter: allow 4 x that.
    assert err.max() < 0.25 + 4 * al.clock.residual_rms_us * 1e-6 * 120.0
    assert abs(al.mocap_rate_hz - 120.0) < 0.01
    # Stamped pulse counts agree with the alignment (the pulse seen before the grab is at most ~1 behind).
    st_pulse = np.loadtxt(res.stamps, delimiter=",", skiprows=1)[:, 2]
    assert np.all(al.mocap_frame + 1 - st_pulse > -0.5)
    out = write_alignment_csv(al, session / "alignment.csv")
    assert out.read_text().count("\n") == 59


def test_drift_matters_and_is_corrected():
    """Synthetic log, 10 min at 100 ppm: ignoring drift is 7 frames off at the end; the fit is not."""
    from capture.synclog import SyncLog

    rate, T = 120.0, 600.0
    n = np.arange(1, int(rate * T) + 1)
    dev = 10.0 + (n - 1) / rate
    host = 500.0 + (dev - 10.0) / (1 + 100e-6) + 3e-4
    sync = SyncLog(n, dev, host, np.zeros_like(n), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, np.int64),
                   (10.0,), (0,), rate, (), "SIM", "sim", "")
    frames = np.arange(0, int(T * 25))
    h = 500.0 + frames / 25.0
    al = align_frames(sync, FrameStamps(frames, h, -np.ones_like(frames), h * np.nan, h * np.nan))
    truth = (10.0 + (1 + 100e-6) * (h - 500.0) - 10.0) * rate
    assert np.abs(al.mocap_frame - truth).max() < 0.1
    naive = (h - 500.0) * rate
    assert np.abs(naive - truth).max() > 7.0


def test_no_pulses_is_a_clear_error(tmp_path):
    with PtyBox() as sim:
        with SyncBox(sim.port, log_path=tmp_path / "sync.jsonl") as box:
            box.ping()
    sync = load_sync_log(tmp_path / "sync.jsonl")
    f = np.arange(3)
    with pytest.raises(AlignmentError, match="STARTed"):
        align_frames(sync, FrameStamps(f, f * 1.0, f, f * 1.0, f * 1.0))
