"""Recording: video + per-frame stamps written safely; dropped frames detected from the stamps."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from capture.camera import OpenCVSource, detect_dropped_frames, load_stamps, record
from capture.errors import CameraError
from core.errors import MissingFileError, UserInputError


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeCamera:
    """A 30 fps camera whose driver loses the frames in `drop` (the clock still advances past them)."""

    def __init__(self, clock: FakeClock, n: int, drop: set[int], size=(64, 48)):
        self.fps, self.size, self.clock, self.n, self.drop, self.i = 30.0, size, clock, n, drop, 0

    def read(self):
        while self.i in self.drop:
            self.i += 1
            self.clock.t += 1 / 30
        if self.i >= self.n:
            return False, None
        img = np.full((self.size[1], self.size[0], 3), (self.i * 7) % 256, np.uint8)
        self.i += 1
        self.clock.t += 1 / 30 + np.random.default_rng(self.i).normal(0, 1e-3)
        return True, img

    def release(self):
        pass


class FakeBox:
    class P:
        n, host_s, device_s = 17, 99.5, 1000.25

    latest_pulse = P()
    faults = [{"event": "disconnect"}]


@pytest.mark.parametrize("codec", ["MJPG", "mp4v"])
def test_record_writes_video_and_stamps_and_finds_dropped_frames(tmp_path, codec):
    clock = FakeClock()
    cam = FakeCamera(clock, 60, drop={10, 11, 40})
    res = record(cam, tmp_path / "s", codec=codec, box=FakeBox(), clock=clock)
    assert res.n_frames == 57
    assert res.dropped.n_dropped == 3
    assert res.dropped.gaps == ((10, 2), (38, 1))  # frame index (in the file) after each gap, frames lost
    assert not list((tmp_path / "s").glob(".*")) and not (tmp_path / "s" / "frames.csv.partial").exists()
    st = load_stamps(res.stamps)
    assert st.frame.tolist() == list(range(57)) and (st.pulse_n == 17).all()
    src = OpenCVSource(str(res.video))
    count = 0
    while src.read()[0]:
        count += 1
    src.release()
    assert count == 57 and src.size == (64, 48)
    with pytest.raises(CameraError, match="already recorded"):
        record(FakeCamera(FakeClock(), 5, set()), tmp_path / "s", codec=codec, clock=clock)


def test_detect_dropped_frames_oracle():
    t = np.cumsum(np.r_[0, np.full(9, 0.01), 0.03, np.full(5, 0.01), 0.02])
    d = detect_dropped_frames(t, 100.0)
    assert d.n_dropped == 3 and d.gaps == ((10, 2), (16, 1))
    assert detect_dropped_frames(t).n_dropped == 3  # nominal from the median interval
    assert detect_dropped_frames(np.arange(5) / 30).n_dropped == 0


def test_record_from_file_and_errors(tmp_path):
    clock = FakeClock()
    first = record(FakeCamera(clock, 12, set()), tmp_path / "a", clock=clock)
    res = record(OpenCVSource(str(first.video)), tmp_path / "b", frames=5)
    assert res.n_frames == 5
    with pytest.raises(MissingFileError):
        OpenCVSource(str(tmp_path / "missing.avi"))
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video")
    with pytest.raises(CameraError, match="cannot open"):
        OpenCVSource(str(bad))
    with pytest.raises(UserInputError, match="codec"):
        record(FakeCamera(clock, 3, set()), tmp_path / "c", codec="H264")


class _FirstFrameCamera:
    """A paced camera that says when frame 0 has been recorded (the loop asks for frame 1 after writing it)."""

    def __init__(self, n: int, fps: float):
        from capture.testing import PacedBlankCamera

        self.cam, self.fps, self.size = PacedBlankCamera(n, fps=fps), fps, PacedBlankCamera(n).size
        self.recorded_one, self.reads = threading.Event(), 0

    def read(self):
        self.reads += 1
        if self.reads == 2:
            self.recorded_one.set()
        return self.cam.read()

    def release(self):
        pass


def test_ctrl_c_ends_the_take_and_keeps_it(tmp_path):
    """A live camera with no --frames/--seconds is stopped with Ctrl-C: the take is closed, not thrown away.

    Ctrl-C comes once the first frame is recorded, however long the set-up took (not on a timer)."""
    cam = _FirstFrameCamera(1_000_000, fps=100.0)

    def ctrl_c():
        cam.recorded_one.wait(120.0)
        os.kill(os.getpid(), signal.SIGINT)

    th = threading.Thread(target=ctrl_c, daemon=True)
    th.start()
    res = record(cam, tmp_path / "s")
    th.join()
    assert res.interrupted and 1 <= res.n_frames < 1_000_000
    assert res.video.is_file() and len(load_stamps(res.stamps).frame) == res.n_frames
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the usual Ctrl-C is back


def test_ctrl_c_during_the_set_up_collection_is_a_stop_not_an_abort(tmp_path, monkeypatch):
    """Issue 15.10: Ctrl-C while hold_gc() collects (50-700 ms) is the first Ctrl-C: a clean stop, one line."""
    import gc

    import capture.camera
    from capture.realtime import hold_gc

    def slow_hold_gc():
        hold_gc()
        os.kill(os.getpid(), signal.SIGINT)   # delivered here, in the main thread, before hold_gc returns

    monkeypatch.setattr(capture.camera, "hold_gc", slow_hold_gc)
    try:
        with pytest.raises(CameraError, match="Ctrl-C before the first frame"):
            record(_FirstFrameCamera(100, fps=100.0), tmp_path / "s")
    except KeyboardInterrupt:
        pytest.fail("the Ctrl-C escaped as KeyboardInterrupt: the handler was not installed yet")
    assert not any((tmp_path / "s").iterdir())          # nothing half-made left behind
    assert gc.get_freeze_count() == 0
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_second_ctrl_c_aborts():
    from capture.interrupt import interrupt_flag

    with pytest.raises(KeyboardInterrupt):
        with interrupt_flag() as flag:
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.monotonic() + 60.0
            while not flag.is_set() and time.monotonic() < deadline:
                time.sleep(0.01)
            assert flag.is_set()
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(2.0)  # the handler raises here
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
