"""The capture window freezes the GC's existing objects, nests, and always hands them back."""
from __future__ import annotations

import gc

import pytest

from capture.realtime import hold_gc, release_gc


def test_nested_windows_unfreeze_only_at_the_last():
    assert gc.get_freeze_count() == 0
    keep = [object() for _ in range(1000)]
    hold_gc()
    frozen = gc.get_freeze_count()
    assert frozen >= len(keep)
    hold_gc()                               # a recording inside an open sync-box session
    assert gc.get_freeze_count() >= frozen
    release_gc()
    assert gc.get_freeze_count() >= frozen  # the outer window still holds
    release_gc()
    assert gc.get_freeze_count() == 0
    release_gc()                            # an unmatched release is harmless
    assert gc.get_freeze_count() == 0


class _UnpluggedCamera:
    fps = 30.0

    def read(self):
        raise RuntimeError("camera unplugged")

    def release(self) -> None:
        pass


def test_window_is_released_when_the_capture_fails(tmp_path):
    from capture.camera import record

    with pytest.raises(RuntimeError):
        record(_UnpluggedCamera(), tmp_path / "s")
    assert gc.get_freeze_count() == 0


def test_record_and_syncbox_leave_the_gc_as_they_found_it(tmp_path):
    from capture.boxsim import PtyBox
    from capture.camera import record
    from capture.syncbox import SyncBox
    from capture.testing import PacedBlankCamera

    with PtyBox(rate_hz=120) as sim:
        with SyncBox(sim.port, log_path=tmp_path / "sync.jsonl") as box:
            assert gc.get_freeze_count() > 0
            record(PacedBlankCamera(3, (32, 24)), tmp_path / "s", box=box)
            assert gc.get_freeze_count() > 0    # the box session still holds its window
    assert gc.get_freeze_count() == 0
