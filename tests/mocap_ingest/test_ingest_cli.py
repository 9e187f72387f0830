"""`sportscap ingest` and `sportscap session list/show`: a bad file gives its one-line error, the batch goes on,
the exit code says something failed, and nothing of the bad files reaches the store."""
from __future__ import annotations

import json

import numpy as np
import pytest

from c3d_cases import LABELS, set_point_rate, set_zero_frames, snapshot, write_simple
from cli import main
from mocap_ingest.c3d_write import write_c3d


@pytest.fixture
def batch(tmp_path):
    d = tmp_path / "lab"
    d.mkdir()
    good = [write_simple(d / f"good{i}.c3d", T=40 + i) for i in range(2)]
    data = good[0].read_bytes()
    (d / "empty.c3d").write_bytes(b"")
    (d / "random.c3d").write_bytes(np.random.default_rng(3).bytes(4000))
    (d / "text.c3d").write_text("not a capture\n" * 50)
    (d / "trunc.c3d").write_bytes(data[: len(data) // 2])
    flipped = bytearray(data)
    flipped[1] ^= 0xFF  # magic byte gone
    (d / "flipped.c3d").write_bytes(bytes(flipped))
    (d / "adir.c3d").mkdir()
    write_c3d(d / "nan.c3d", np.full((20, len(LABELS), 3), np.nan), LABELS, 100.0)
    set_zero_frames(write_simple(d / "zero.c3d", T=10))
    set_point_rate(write_simple(d / "rate0.c3d", T=10), 0.0)
    bad = ["empty", "random", "text", "trunc", "flipped", "adir", "nan", "zero", "rate0"]
    return d, good, bad


def test_batch_goes_on_and_exit_code_says_it_failed(batch, tmp_path, capsys):
    d, good, bad = batch
    store = tmp_path / "store"
    rc = main(["ingest", str(d), "--store", str(store)])
    out, err = capsys.readouterr()
    assert rc == 1
    assert f"sportscap: error: {len(bad)} of {len(bad) + len(good)} files failed" in err
    failed = [line for line in err.splitlines() if line.startswith("failed: ")]
    assert len(failed) == len(bad)
    for name in bad:
        assert sum(f"{name}.c3d" in line for line in failed) == 1
    for reason in ("empty file", "not a C3D file", "truncated", "is a directory", "all samples missing",
                   "zero frames", "POINT:RATE is 0"):
        assert reason in err
    assert "lab/good0" in out and "ingested" in out
    assert main(["session", "list", "--store", str(store), "--json"]) == 0
    (s,) = json.loads(capsys.readouterr().out)
    assert s["session_id"] == "lab" and s["trials"] == 2
    # again: the good ones are unchanged, the bad ones fail again, the store does not change
    before = snapshot(store)
    assert main(["ingest", str(d), "--store", str(store), "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["counts"] == {"unchanged": 2, "failed": len(bad)}
    assert snapshot(store) == before


def test_only_bad_files_leave_an_empty_store(batch, tmp_path, capsys):
    d, _, bad = batch
    store = tmp_path / "store"
    assert main(["ingest", *(str(d / f"{b}.c3d") for b in bad), str(tmp_path / "nothere.c3d"),
                 "--store", str(store)]) == 1
    assert "nothere.c3d: no such file" in capsys.readouterr().err
    assert main(["session", "list", "--store", str(store), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []
    assert not any((store / "objects").rglob("*")) and not any((store / "arrays").rglob("*"))


def test_session_folder_with_manifest(tmp_path, capsys):
    sess = tmp_path / "S-01"
    sess.mkdir()
    write_simple(sess / "static.c3d", T=10)
    write_simple(sess / "dive01.c3d", T=30, subject="Athlete01")
    assert main(["session", "init", str(sess), "--sport", "diving", "--athlete", "A01", "--sex", "female",
                 "--marker-set", "plug-in-gait-39", "--date", "2026-12-13"]) == 0
    store = tmp_path / "store"
    assert main(["ingest", str(sess), "--store", str(store)]) == 0
    capsys.readouterr()
    assert main(["session", "show", "S-01", "--store", str(store), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["session"]["athlete"] == "A01" and doc["session"]["sport"] == "diving"
    kinds = {t["name"]: (t["kind"], t["subject"], t["frames"]) for t in doc["trials"]}
    assert kinds == {"static": ("static", None, 10), "dive01": ("motion", "Athlete01", 30)}
    assert main(["session", "show", "nope", "--store", str(store)]) == 1
    assert "no session 'nope'" in capsys.readouterr().err


def test_folder_without_c3d_is_an_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["ingest", str(tmp_path / "empty"), "--store", str(tmp_path / "st")]) == 1
    assert "holds no .c3d file" in capsys.readouterr().err


def test_shared_folder_ingests_with_two_clear_refusals(c3d_dir, tmp_path, capsys):
    store = tmp_path / "store"
    rc = main(["ingest", str(c3d_dir), "--store", str(store), "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 1 and rep["counts"] == {"ingested": 27, "failed": 2}
    errors = sorted(r["error"] for r in rep["results"] if r["status"] == "failed")
    assert "no points (markerless export)" in errors[0] and "truncated" in errors[1]


def test_ingest_without_caps_uses_the_library_defaults(tmp_path, monkeypatch):
    # the command restates no cap: the reader gets safe_read's DEFAULT_TIMEOUT_S / DEFAULT_MEMORY_MB
    import inspect

    import commands.ingest as cmd
    import mocap_ingest.safe_read as safe_read

    seen = []
    real = safe_read.SafeReader

    class Spy(real):
        def __init__(self, **kw):
            seen.append(kw)
            super().__init__(**kw)

    monkeypatch.setattr(safe_read, "SafeReader", Spy)
    write_simple(tmp_path / "a.c3d")
    main(["ingest", str(tmp_path / "a.c3d"), "--store", str(tmp_path / "store"), "--json"])
    assert seen[-1] == {"timeout_s": safe_read.DEFAULT_TIMEOUT_S, "memory_mb": safe_read.DEFAULT_MEMORY_MB}
    main(["ingest", str(tmp_path / "a.c3d"), "--store", str(tmp_path / "store"), "--json", "--timeout", "7",
          "--memory-mb", "999"])
    assert seen[-1] == {"timeout_s": 7.0, "memory_mb": 999}
    src = inspect.getsource(cmd.ingest)
    assert f"the library's {safe_read.DEFAULT_TIMEOUT_S:g} s" in src and f"the library's {safe_read.DEFAULT_MEMORY_MB}" in src
