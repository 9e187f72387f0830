"""The safe reader: bad files give one clear C3DFormatError naming the file; the parent never crashes."""
from __future__ import annotations

import os

import numpy as np
import pytest

from c3d_cases import LABELS, set_point_rate, set_zero_frames, write_simple
from core.errors import MissingFileError
from mocap_ingest.c3d_read import read_trial
from mocap_ingest.c3d_write import write_c3d
from mocap_ingest.errors import C3DFormatError
from mocap_ingest.safe_read import SafeReader, precheck


@pytest.fixture
def good(tmp_path):
    return write_simple(tmp_path / "good.c3d", T=200)


def _refused(path, match):
    with pytest.raises(C3DFormatError, match=match) as info:
        read_trial(path)
    msg = str(info.value)
    assert str(path) in msg and "\n" not in msg
    return msg


def test_empty_random_text_directory(tmp_path):
    (tmp_path / "empty.c3d").write_bytes(b"")
    _refused(tmp_path / "empty.c3d", "empty file")
    (tmp_path / "random.c3d").write_bytes(np.random.default_rng(0).bytes(5000))
    _refused(tmp_path / "random.c3d", "not a C3D file")
    (tmp_path / "notes.c3d").write_text("trial notes\n" * 100)
    _refused(tmp_path / "notes.c3d", r"not a C3D file \(first bytes 74 72")
    (tmp_path / "folder.c3d").mkdir()
    _refused(tmp_path / "folder.c3d", "is a directory")
    with pytest.raises(MissingFileError, match="no such file"):
        read_trial(tmp_path / "absent.c3d")


def test_truncated_half_file_is_refused_not_shortened(good, tmp_path):
    data = good.read_bytes()
    for frac in (0.5, 0.9):
        p = tmp_path / f"trunc{frac}.c3d"
        p.write_bytes(data[: int(len(data) * frac)])
        _refused(p, "truncated: header says 200 frames, file holds")
    p = tmp_path / "headonly.c3d"
    p.write_bytes(data[:600])
    _refused(p, "truncated|damaged")


def test_zero_frames_rate_zero_nan_everywhere(tmp_path):
    p = write_simple(tmp_path / "zero.c3d", T=10)
    set_zero_frames(p)
    _refused(p, "zero frames")
    p = write_simple(tmp_path / "rate0.c3d", T=10)
    set_point_rate(p, 0.0)
    _refused(p, "POINT:RATE is 0")
    m = np.full((30, len(LABELS), 3), np.nan)
    p = write_c3d(tmp_path / "nan.c3d", m, LABELS, 100.0)
    _refused(p, "all samples missing")


def test_markerless_export(c3d_dir):
    _refused(c3d_dir / "ezc3d/C3DRotationExample.c3d", r"no points \(markerless export\)")


def test_byte_flips_never_crash_the_parent(good, tmp_path):
    data = good.read_bytes()
    rng = np.random.default_rng(1)
    outcomes = {"ok": 0, "refused": 0}
    with SafeReader(timeout_s=10) as reader:
        for i in range(25):
            b = bytearray(data)
            for pos in rng.integers(0, 2048, size=3):  # header and parameter section: the fragile part
                b[pos] ^= 1 << int(rng.integers(0, 8))
            p = tmp_path / f"flip{i}.c3d"
            p.write_bytes(bytes(b))
            try:
                from mocap_ingest.c3d_read import trials_from_parsed

                trials_from_parsed(reader.parse(p), p)
                outcomes["ok"] += 1
            except C3DFormatError as exc:
                assert str(p) in str(exc) and "\n" not in str(exc)
                outcomes["refused"] += 1
    assert sum(outcomes.values()) == 25


# Only the hang case uses a short timeout: on a loaded machine the crash and allocation cases could
# otherwise time out before they fail the way they are meant to.
@pytest.mark.parametrize("fault,match,timeout_s", [
    ("segv", r"parser crashed \(signal 11, SIGSEGV\)", 30.0),
    ("hang", r"parser timed out after 1.5 s", 1.5),
    ("alloc", r"out of memory|signal|killed", 30.0),
])
def test_worker_crash_hang_and_runaway_memory_become_errors(good, tmp_path, monkeypatch, fault, match, timeout_s):
    monkeypatch.setenv("SPORTSCAP_C3D_WORKER_FAULT", fault)
    bad = tmp_path / f"{fault}.c3d"
    bad.write_bytes(good.read_bytes())
    with SafeReader(timeout_s=timeout_s, memory_mb=512) as reader:
        with pytest.raises(C3DFormatError, match=match):
            reader.parse(bad)
        # the next file goes through a fresh worker
        assert reader.parse(good)["points"].shape == (3, len(LABELS), 200)
        assert reader.restarts == 1


def test_precheck_accepts_good_files_and_reader_reports_memory(good):
    head = precheck(good)
    assert head.num_frames == 200 and head.num_points == len(LABELS) and head.processor == "Intel"
    with SafeReader() as reader:
        reader.parse(good)
        assert 10 < reader.last_peak_rss_mb < 2048
    assert os.path.exists(good)
