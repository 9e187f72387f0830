"""Hostile and damaged input at the reader and through `sportscap ingest`: non-UTF-8 text and file names,
any exception is one file's failure, and plausibility checks (rates, frame range, units/scale, wild
samples, body height) that refuse or flag what used to be accepted silently."""
from __future__ import annotations

import os

import numpy as np
import pytest

from c3d_cases import LABELS, set_header, set_param, snapshot, standing_body, write_simple
from cli import main
from mocap_ingest.c3d_read import read_trial
from mocap_ingest.c3d_write import write_c3d
from mocap_ingest.errors import C3DFormatError
from mocap_ingest.store import Store
from mocap_ingest.trial import Event

SUSPECT = "suspect data: "  # the prefix of the plausibility warnings


def _latin1_file(path, T=40):
    """A Vicon-style file of subject 'Dérrick' written by Latin-1 software: prefix, names and an event."""
    p = write_c3d(path, standing_body(T), LABELS, 100.0, subject="Derrick",
                  events=[Event("saut", "Gauche", 10, 0.1)])
    data = p.read_bytes().replace(b"Derrick", b"D\xe9rrick").replace(b"Gauche", b"\xc9PAULE")
    p.write_bytes(data)
    return p


# ------------------------------------------------------------------ 15.2 text and paths
def test_latin1_text_is_decoded_once_at_the_reader_and_recorded(tmp_path):
    t = read_trial(_latin1_file(tmp_path / "l.c3d"))  # through the safe child-process reader
    assert t.subject == "Dérrick" and t.raw_labels[0] == "Dérrick:LFHD" and t.labels == tuple(LABELS)
    assert t.events[0].context == "ÉPAULE"
    latin1 = [c for c in t.conversions if c.startswith("text not UTF-8, read as Latin-1")]
    assert latin1 and "POINT:LABELS" in latin1[0] and "EVENT:CONTEXTS" in latin1[0]


def test_latin1_files_and_names_do_not_stop_the_batch(tmp_path, capsys):
    lab = tmp_path / "lab"
    lab.mkdir()
    _latin1_file(lab / "a_latin1.c3d")
    odd_name = lab / os.fsdecode(b"b_\xc9PAULE.c3d")  # a file name that is not UTF-8
    os.replace(write_simple(lab / "b.c3d"), odd_name)
    assert read_trial(odd_name).num_frames == 60  # the reader opens it (ezc3d takes UTF-8 names only)
    write_simple(lab / "c_good.c3d")
    store = tmp_path / "store"
    assert main(["ingest", str(lab), "--store", str(store)]) == 0
    out = capsys.readouterr().out
    assert out.count("ingested") >= 3 and "b_\\xc9PAULE.c3d" in out  # the display form of the name
    with Store.open(store) as st:
        recs = st.trials()
        assert len(recs) == 3 and st.verify().ok and not st.verify().orphans
        (odd,) = [r for r in recs if "PAULE" in r.source]
        assert odd.source.endswith("b_\\xc9PAULE.c3d")
        t = st.load_trial([r.trial_id for r in recs if r.name.startswith("a")][0])
        assert t.subject == "Dérrick" and any("Latin-1" in c for c in t.conversions)


def test_an_unexpected_exception_is_that_files_failure_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    from mocap_ingest.store import arrays

    lab = tmp_path / "lab"
    lab.mkdir()
    for name in ("a", "b", "c"):
        write_simple(lab / f"{name}.c3d", T=30 + ord(name))
    real = arrays.write_trial_h5

    def boom(path, trial, **kw):  # a bug in the writer, after the raw object went into the store
        if trial.source.endswith("b.c3d"):
            raise RuntimeError("simulated bug\nsecond line")
        return real(path, trial, **kw)

    monkeypatch.setattr(arrays, "write_trial_h5", boom)
    store = tmp_path / "store"
    assert main(["ingest", str(lab), "--store", str(store)]) == 1
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if x.startswith("failed: ")]
    assert "b.c3d" in line and "internal error RuntimeError: simulated bug second line" in line
    with Store.open(store) as st:
        assert sorted(r.name for r in st.trials()) == ["a", "c"]
        v = st.verify()
        assert v.ok and v.orphans == ()  # the object of b.c3d was removed again


# ------------------------------------------------------------------ 15.3 plausibility
@pytest.mark.parametrize("bad", [1e-6, 4.6e-41, 1e9, -50.0])
def test_a_point_rate_that_is_no_frame_rate_gives_way_to_the_header(tmp_path, bad):
    p = write_simple(tmp_path / "r.c3d", rate=120.0)
    set_param(p, "POINT", "RATE", bad)
    t = read_trial(p)
    assert t.rate_hz == 120.0
    assert any(w.startswith(SUSPECT) and "not a frame rate" in w for w in t.warnings)
    assert any(c.startswith("frame rate:") and "used the header's 120 Hz" in c for c in t.conversions)


def test_disagreeing_rates_use_the_one_the_file_confirms_or_refuse(tmp_path):
    p = write_simple(tmp_path / "r.c3d", rate=50.0)
    set_param(p, "POINT", "RATE", 100.0)  # TRIAL:CAMERA_RATE still says 50
    t = read_trial(p)
    assert t.rate_hz == 50.0 and any("TRIAL:CAMERA_RATE says so" in c for c in t.conversions)
    set_param(p, "TRIAL", "CAMERA_RATE", 75.0)  # now nothing decides
    with pytest.raises(C3DFormatError, match="POINT:RATE says 100 Hz, the header 50 Hz"):
        read_trial(p)
    set_param(p, "POINT", "RATE", 50.2)  # close is not equal (a 240 Hz file read at 241 Hz drifts 4 ms/s)
    with pytest.raises(C3DFormatError, match="POINT:RATE says 50.2 Hz, the header 50 Hz"):
        read_trial(p)


def test_units_m_on_mm_data_is_refused_with_the_likely_fix(tmp_path):
    p = write_simple(tmp_path / "u.c3d")  # mm
    set_param(p, "POINT", "UNITS", "m")
    with pytest.raises(C3DFormatError) as e:
        read_trial(p)
    msg = str(e.value)
    assert "u.c3d: implausible size: the markers span" in msg and "in mm it would be" in msg
    assert "\n" not in msg


def test_point_scale_damage_is_refused(tmp_path):
    p = write_simple(tmp_path / "s.c3d")
    set_header(p, 12, "<f", 3e27)  # integer data with a huge scale
    set_param(p, "POINT", "SCALE", 3e27)
    with pytest.raises(C3DFormatError, match="implausible"):
        read_trial(p)


def test_wild_samples_are_marked_missing_and_said(tmp_path):
    m = standing_body(60)
    m[5, 2] = [7e6, 0.0, 0.0]  # what a flipped exponent bit gives
    m[9, 4] = [1.0, -6e4, 3.0]
    p = write_c3d(tmp_path / "w.c3d", m, LABELS, 100.0)
    t = read_trial(p)
    assert t.missing[5, 2] and t.missing[9, 4] and t.missing.sum() == 2
    assert np.nanmax(np.abs(t.markers)) < 10
    (w,) = [w for w in t.warnings if w.startswith(SUSPECT)]
    assert "2 samples lie more than 100 m from the other markers" in w and "marked missing" in w


def test_a_body_taller_than_3_m_is_refused(tmp_path):
    p = write_c3d(tmp_path / "tall.c3d", standing_body(40) * 2.0, LABELS, 100.0)  # 3.4 m
    with pytest.raises(C3DFormatError, match="implausible body: the body is 3.3.* m tall"):
        read_trial(p)


def test_a_shifted_first_frame_is_refused_or_flagged(tmp_path):
    p = write_simple(tmp_path / "f.c3d", T=60)
    set_header(p, 6, "<H", 4)  # first frame 1 -> 4: the header now claims 57 frames, POINT:FRAMES 60
    with pytest.raises(C3DFormatError, match="damaged header: it says 57 frames .* POINT:FRAMES and the data hold 60"):
        read_trial(p)
    q = write_simple(tmp_path / "g.c3d", T=60)
    set_param(q, "TRIAL", "ACTUAL_START_FIELD", 9)
    t = read_trial(q)
    assert t.first_frame == 0 and any("TRIAL:ACTUAL_START_FIELD 9" in w for w in t.warnings)


def test_suspect_data_warnings_reach_the_user_in_one_line_naming_the_file(tmp_path, capsys):
    (tmp_path / "lab").mkdir()
    p = write_simple(tmp_path / "lab" / "r.c3d", rate=120.0)
    set_param(p, "POINT", "RATE", 1e9)
    assert main(["ingest", str(p), "--store", str(tmp_path / "store")]) == 0
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if "suspect data" in x]
    assert line.startswith("sportscap: warning: ") and "r.c3d: suspect data: POINT:RATE 1e+09 Hz" in line


def test_damaged_files_leave_the_store_unchanged(tmp_path):
    p = write_simple(tmp_path / "u.c3d")
    set_param(p, "POINT", "UNITS", "m")
    store = tmp_path / "store"
    assert main(["ingest", str(write_simple(tmp_path / "ok.c3d")), "--store", str(store)]) == 0
    before = snapshot(store)
    assert main(["ingest", str(p), "--store", str(store)]) == 1
    assert snapshot(store) == before


@pytest.mark.parametrize("group,name,value", [("POINT", "RATE", 1e9), ("POINT", "RATE", 120.0), ("ANALOG", "RATE", 480.0)])
def test_a_rate_that_changes_the_frame_layout_is_refused(c3d_dir, tmp_path, group, name, value):
    """ezc3d lays frames out by ANALOG:RATE / POINT:RATE: with analog data a damaged rate reads every frame
    from the wrong bytes (Walk1: 60 Hz points, 960 Hz analog)."""
    p = tmp_path / "walk.c3d"
    p.write_bytes((c3d_dir / "c3d_org/sample00_MAC_Walk1.c3d").read_bytes())
    set_param(p, group, name, value)
    with pytest.raises(C3DFormatError, match="damaged file: frames read with .* analog samples each"):
        read_trial(p)


def test_real_files_pass_the_checks_without_suspicion(c3d_dir):
    """The checks are quiet on every shared real file (the two refused ones keep their reasons)."""
    from mocap_ingest.c3d_read import read_trials

    for f in sorted(c3d_dir.rglob("*.c3d")):
        try:
            trials = read_trials(f, allow_truncated=True)
        except C3DFormatError as exc:
            assert "no points" in str(exc), f
            continue
        for t in trials:
            assert not [w for w in t.warnings if w.startswith(SUSPECT)], (f, t.warnings)


def test_a_shifted_first_frame_on_a_real_file_is_refused(c3d_dir, tmp_path):
    """gait-pig: header first frame 1 -> 5 (last unchanged); ezc3d still reads POINT:FRAMES' 142 frames."""
    p = tmp_path / "walk.c3d"
    p.write_bytes((c3d_dir / "c3d_org/sample03_gait-pig.c3d").read_bytes())
    set_header(p, 6, "<H", 5)
    with pytest.raises(C3DFormatError, match="damaged header: it says 138 frames .* POINT:FRAMES and the data hold 142"):
        read_trial(p)
    t = read_trial(c3d_dir / "ezc3d/Optotrak.c3d", allow_truncated=True)  # short, not shifted: no such warning
    assert not [w for w in t.warnings if "POINT:FRAMES" in w]
