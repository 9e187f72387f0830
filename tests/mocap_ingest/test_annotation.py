"""Sub-motion annotation files: one parser (CSV, JSON, TOML), run at ingest so that a bad file is refused naming
the user's file and line; the store keeps the parsed intervals and the later stages read those, not the file."""
from __future__ import annotations

import json
import sqlite3

import pytest

from c3d_cases import snapshot, write_simple
from cli import main
from core.errors import SportscapError


def _session(tmp_path, ann_name: str, ann_text: str, T: int = 30):
    sess = tmp_path / "S-01"
    sess.mkdir()
    write_simple(sess / "dive01.c3d", T=T)
    (sess / ann_name).write_text(ann_text)
    assert main(["session", "init", str(sess), "--sport", "diving", "--athlete", "A01", "--sex", "female",
                 "--marker-set", "plug-in-gait-39", "--date", "2026-12-13"]) == 0
    return sess


def test_bad_annotation_csv_is_refused_at_ingest_naming_the_users_file(tmp_path, capsys):
    """It used to be stored unread and to fail at `priors build`, naming STORE/objects/ab/..."""
    sess = _session(tmp_path, "dive01.submotions.csv", "start,end,label\n0,9,take-off\n10,x,flight\n")
    store = tmp_path / "store"
    capsys.readouterr()
    assert main(["ingest", str(sess), "--store", str(store)]) == 1
    err = capsys.readouterr().err
    ann = sess / "dive01.submotions.csv"
    assert f"{ann}: line 3: start and end must be integer frames" in err and "objects" not in err
    assert main(["session", "list", "--store", str(store), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []   # nothing of the refused trial reached the store

    from mocap_ingest.manifest import read_manifest
    from mocap_ingest.store import Store

    m = read_manifest(sess / "session.toml")
    with Store.open(tmp_path / "store2") as st:
        before = snapshot(st.root)
        with pytest.raises(SportscapError, match="line 3") as info:
            st.ingest_file(sess / "dive01.c3d", manifest=m, trial_name="dive01", annotation=ann)
        assert info.value.path == ann and snapshot(st.root) == before


def test_parser_rules(tmp_path):
    from mocap_ingest.annotation import Annotation, Interval, load_annotation
    from mocap_ingest.errors import AnnotationError

    csv = tmp_path / "a.labels.csv"
    csv.write_text("start_frame,end_frame,label\n0,9,Take Off\n10,19,tuck\n")
    a = load_annotation(csv)
    assert a == Annotation((Interval(0, 9, "Take Off"), Interval(10, 19, "tuck")), None, str(csv))
    assert a.spans(20) == [(0, 9, "Take Off"), (10, 19, "tuck")]
    js = tmp_path / "b.labels.json"
    js.write_text(json.dumps({"label": "entry"}))
    whole = load_annotation(js)
    assert (whole.intervals, whole.label) == (None, "entry") and whole.spans(7) == [(0, 6, "entry")]
    js.write_text(json.dumps([{"start": 0, "end": 10, "label": "a"}, {"start": 5, "end": 12, "label": "b"}]))
    with pytest.raises(AnnotationError, match="overlap") as info:
        load_annotation(js)
    assert info.value.path == js
    csv.write_text("begin,label\n0,x\n")
    with pytest.raises(AnnotationError, match="'start' column"):
        load_annotation(csv)
    csv.write_text("start,end,label\n0,9,a\n\n12,4,b\n")   # a blank line: the error still says the file's line
    with pytest.raises(AnnotationError, match=r"line 4: interval 12\.\.4 is empty"):
        load_annotation(csv)
    csv.write_text("start,end,label\n0,9,  \n")
    with pytest.raises(AnnotationError, match="line 2: empty label"):
        load_annotation(csv)
    with pytest.raises(SportscapError, match="not found"):
        load_annotation(tmp_path / "nope.csv")


def test_toml_form_parses(tmp_path, capsys):
    """`session init` attaches `<stem>.submotions.toml`; it used to be read as CSV (and refused)."""
    from mocap_ingest.annotation import Interval, load_annotation
    from mocap_ingest.errors import AnnotationError

    text = ('[[intervals]]\nstart = 0\nend = 14\nlabel = "take-off"\n\n'
            '[[intervals]]\nstart_frame = 15\nend_frame = 29\nlabel = "flight"\n')
    sess = _session(tmp_path, "dive01.submotions.toml", text)
    assert load_annotation(sess / "dive01.submotions.toml").intervals == (Interval(0, 14, "take-off"),
                                                                        Interval(15, 29, "flight"))
    store = tmp_path / "store"
    assert main(["ingest", str(sess), "--store", str(store)]) == 0
    from mocap_ingest.store import Store

    with Store.open(store, create=False) as st:
        assert st.trial("S-01/dive01").annotation.intervals == (Interval(0, 14, "take-off"), Interval(15, 29, "flight"))
    t = tmp_path / "w.submotions.toml"
    t.write_text('label = "twist"\n')
    assert load_annotation(t).label == "twist"
    t.write_text('[[intervals]]\nstart = 0\nend = "x"\nlabel = "a"\n')
    with pytest.raises(AnnotationError, match="interval 0: start and end must be integer frames"):
        load_annotation(t)
    t.write_text("[[intervals]\n")
    with pytest.raises(AnnotationError, match="not valid TOML.*line 1"):
        load_annotation(t)


def _store_with_annotation(tmp_path):
    from mocap_ingest.store import Store

    sess = _session(tmp_path, "dive01.submotions.csv", "start,end,label\n0,9,take-off\n10,29,flight\n")
    store = tmp_path / "store"
    assert main(["ingest", str(sess), "--store", str(store)]) == 0
    with Store.open(store, create=False) as st:
        rec = st.trial("S-01/dive01")
    return store, rec


def test_the_store_keeps_the_parsed_intervals_and_readers_use_them(tmp_path):
    from pathlib import Path

    from mocap_ingest.annotation import Interval
    from mocap_ingest.store import Store

    store, rec = _store_with_annotation(tmp_path)
    assert rec.summary["annotation"]["intervals"] == [[0, 9, "take-off"], [10, 29, "flight"]]
    obj = Path(rec.annotation_path)
    assert obj.read_text() == "start,end,label\n0,9,take-off\n10,29,flight\n"   # the raw object stays
    obj.chmod(0o644)
    obj.write_text("garbage")   # the parsed form is what is read: the object is not parsed again
    with Store.open(store, create=False) as st:
        ann = st.trial("S-01/dive01").annotation
    assert ann.intervals == (Interval(0, 9, "take-off"), Interval(10, 29, "flight"))
    assert ann.source.endswith("dive01.submotions.csv")


def test_old_store_revisions_without_parsed_intervals_are_parsed_on_read(tmp_path):
    from mocap_ingest.annotation import Interval
    from mocap_ingest.errors import AnnotationError
    from mocap_ingest.store import Store

    store, rec = _store_with_annotation(tmp_path)
    con = sqlite3.connect(store / "catalog.sqlite")   # as an older sportscap wrote it: the raw object only
    summary = json.loads(con.execute("SELECT summary FROM revisions").fetchone()[0])
    del summary["annotation"]
    con.execute("UPDATE revisions SET summary = ?", (json.dumps(summary),))
    con.commit()
    con.close()
    with Store.open(store, create=False) as st:
        old = st.trial("S-01/dive01")
    assert "annotation" not in old.summary
    assert old.annotation.intervals == (Interval(0, 9, "take-off"), Interval(10, 29, "flight"))
    from pathlib import Path

    obj = Path(old.annotation_path)
    obj.chmod(0o644)
    obj.write_text("start,end,label\n0,x,a\n")
    with pytest.raises(AnnotationError, match="line 2") as info:
        old.annotation
    assert "stored by an older sportscap" in str(info.value)
