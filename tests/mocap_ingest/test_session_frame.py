"""One lab frame per session: the up axis is decided once per session (static trials, else all trials
jointly, from upright frames only), stated axes win, disagreeing trials are warned, re-ingest makes a
revision with the reason. Simulated sessions in labs with +Z, +Y and -Z up."""
from __future__ import annotations

import dataclasses
import json
import sqlite3

import numpy as np
import pytest
import torch

from mocap_ingest.ingest import ingest_paths
from mocap_ingest.manifest import read_manifest, write_manifest
from simulate import FaultConfig, load_truth, simulate_session
from simulate.library import gymnastics as G
from mocap_ingest.store import Store, config_hash
from mocap_ingest.store.store import READER_VERSION

torch.set_num_threads(1)
FAULTS = FaultConfig(noise_mm=1.5, gap_rate=0.05, swap_rate=0.0, ghost_rate=0.3)


@pytest.fixture(scope="module")
def model():
    from body.loaders import load_body_model

    return load_body_model("default")


def _session(out, model, axis, *, moves=None, sport="gymnastics", trials=None, static=True, seed=1, declare=None):
    """One athlete's simulated session in a lab with `axis` up; its session.toml states `declare` (None: no axis)."""
    sim = simulate_session(out, sport, athletes=1, trials=len(moves) if moves else trials, seed=seed, faults=FAULTS,
                           body_model=model, marker_set="cmu-41", moves=moves, up_axis=axis, static=static,
                           rate_hz=60.0)
    folder = sim.session_dirs[0]
    write_manifest(dataclasses.replace(read_manifest(folder), up_axis=declare), folder, overwrite=True)
    return sim, folder


def _by_name(st):
    return {t.name: t for t in st.trials()}


def _assert_in_the_true_frame(st, sim):
    """Stored markers are the ground truth's (Y up): a world turned by 90 degrees would be metres off."""
    for t in sim.trials:
        stored = st.load_trial(next(r.trial_id for r in st.trials() if r.name == t.trial)).markers
        err = np.linalg.norm(stored - load_truth(t.truth).markers_true, axis=-1)
        assert np.nanmedian(err) < 0.005, t.trial


SOMERSAULTS = [G.multi_somersault(2, pit_s=1.0), G.multi_somersault(3, pit_s=1.5), G.floor_roll(2)]


@pytest.mark.parametrize("axis,moves", [
    ("+Z", SOMERSAULTS),
    ("+Y", [G.multi_somersault(3, back=False, pit_s=2.0), G.multi_somersault(2, jumps=2, turn_s=0.7, pit_s=1.0),
            G.floor_roll(2)]),
    ("-Z", SOMERSAULTS),
])
def test_multi_somersault_session_is_in_the_static_trials_frame(tmp_path, model, axis, moves):
    # Trials that turn two or three times and end lying in a pit, and a floor roll: alone, each points a
    # different way (the median head-foot vector over the trial); the session has one frame, the static's.
    sim, folder = _session(tmp_path / "sim", model, axis, moves=moves)
    with Store.open(tmp_path / "store") as st:
        report = ingest_paths([folder], st)
        assert report.ok
        trials = _by_name(st)
        assert len(trials) == 1 + len(moves)
        assert {n: t.summary["details"]["up_axis_found"] for n, t in trials.items()} == {n: axis for n in trials}
        for t in trials.values():
            d = t.summary["details"]
            assert d["up_axis_session"]["source"] == "static" and "Static01" in d["up_axis_session"]["how"]
        _assert_in_the_true_frame(st, sim)
        # the lab frame is recorded with how it was found, in the trial's conversions too
        conv = st.load_trial(trials["Athlete01_Tumble01"].trial_id).conversions
        assert any(c.startswith(f"{axis}-up -> +Y-up (session: static trial Athlete01_Static01") for c in conv) \
            or axis == "+Y"


def test_floor_roll_follows_the_session_and_is_warned(tmp_path, model):
    # A body lying and rolling on the floor: its own markers suggest another up axis; it follows the session
    # and the warning names the trial.
    sim, folder = _session(tmp_path / "sim", model, "+Y", moves=[G.floor_roll(2)], seed=4)
    with Store.open(tmp_path / "store") as st:
        report = ingest_paths([folder], st)
        roll = next(r for r in report.rows if r.trial_id.endswith("Tumble01"))
        assert _by_name(st)["Athlete01_Tumble01"].summary["details"]["up_axis_found"] == "+Y"
        warned = [w for w in roll.warnings if w.startswith("up axis:")]
        assert warned and "trial Athlete01_Tumble01" in warned[0] and "following the session" in warned[0]
        assert "session's is +Y (static trial Athlete01_Static01" in warned[0]
        assert not [w for r in report.rows if r is not roll for w in r.warnings if w.startswith("up axis:")]
        _assert_in_the_true_frame(st, sim)


@pytest.mark.parametrize("axis", ["+Y", "-Z"])
def test_dives_without_a_static_are_decided_jointly(tmp_path, model, axis, capsys):
    from cli import main

    sim, folder = _session(tmp_path / "sim", model, axis, sport="diving", trials=3, static=False)
    with Store.open(tmp_path / "store") as st:
        assert ingest_paths([folder], st).ok
        trials = st.trials()
        assert len(trials) == 3
        for t in trials:
            s = t.summary["details"]["up_axis_session"]
            assert t.summary["details"]["up_axis_found"] == axis and s["source"] == "joint"
            assert s["how"].startswith("jointly over 3 trials")
        _assert_in_the_true_frame(st, sim)
        sid = trials[0].session_id
    capsys.readouterr()
    assert main(["session", "show", sid, "--store", str(tmp_path / "store")]) == 0
    out = capsys.readouterr().out
    assert f"  up axis {axis} (jointly over 3 trials: the upright frames of 3 of 3 agree" in out
    header = next(line for line in out.splitlines() if line.split()[:1] == ["trial"])
    rows = [line for line in out.splitlines() if line.startswith(f"  {sid}/")]
    assert out.count("up axis") == 1 and len(rows) == 3
    assert all(row[header.index("subject"):].split()[0] == "Athlete01" for row in rows)  # the subject column


def test_static_ingested_later_in_the_same_session_is_used(tmp_path, model):
    # Files ingested one at a time: the session's stored trials are evidence for the next one.
    sim, folder = _session(tmp_path / "sim", model, "-Z", moves=[G.multi_somersault(2, pit_s=2.0)], seed=2)
    with Store.open(tmp_path / "store") as st:
        assert ingest_paths([folder / "Athlete01_Static01.c3d"], st).ok
        assert ingest_paths([folder / "Athlete01_Tumble01.c3d"], st).ok
        t = _by_name(st)["Athlete01_Tumble01"]
        assert t.summary["details"]["up_axis_found"] == "-Z"
        assert t.summary["details"]["up_axis_session"]["source"] == "static"


def test_stated_axis_wins_and_disagreeing_trials_are_warned(tmp_path, model, capsys):
    from cli import main

    sim, folder = _session(tmp_path / "sim", model, "+Y", moves=[G.multi_somersault(2)], seed=3, declare="+Z")
    with Store.open(tmp_path / "store") as st:
        report = ingest_paths([folder], st)
        for t in st.trials():
            assert t.summary["details"]["up_axis_found"] == "+Z"
            assert t.summary["details"]["up_axis_session"]["how"] == "session.toml up_axis"
        for r in report.rows:
            assert any(w.startswith(f"up axis: trial {r.trial_id.split('/')[1]}'s own markers say +Y") for w in r.warnings)
    # session init --up-axis writes it; ingest --up-axis overrides it
    (folder / "session.toml").unlink()
    assert main(["session", "init", str(folder), "--sport", "gymnastics", "--athlete", "A01", "--sex", "female",
                 "--marker-set", "cmu-41", "--up-axis", "y"]) == 0
    assert read_manifest(folder).up_axis == "y"
    assert main(["ingest", str(folder), "--store", str(tmp_path / "s2")]) == 0
    with Store.open(tmp_path / "s2") as st:
        assert {t.summary["details"]["up_axis_found"] for t in st.trials()} == {"+Y"}
    assert main(["ingest", str(folder), "--store", str(tmp_path / "s3"), "--up-axis", "-X"]) == 0
    with Store.open(tmp_path / "s3") as st:
        assert {t.summary["details"]["up_axis_session"]["how"] for t in st.trials()} == {"given (--up-axis)"}
    capsys.readouterr()
    assert main(["ingest", str(folder), "--store", str(tmp_path / "s4"), "--up-axis", "sideways"]) == 2  # usage
    err = capsys.readouterr().err
    assert "unknown up axis 'sideways'" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s4").exists()


def test_reingest_changes_a_trial_only_by_a_new_revision_with_the_reason(tmp_path, model, capsys):
    # A store made before the session frame: each trial's axis detected alone (options hashed with up_axis
    # None), the somersault trial in a wrong frame. Re-ingesting the session keeps the right one unchanged and
    # gives the wrong one a new revision that says why; the old revision stays.
    from commands._ingest_view import print_report

    sim, folder = _session(tmp_path / "sim", model, "+Y", moves=[G.multi_somersault(2, pit_s=1.5)], seed=5)
    m = read_manifest(folder)
    store = tmp_path / "store"
    with Store.open(store) as st:
        for t in m.trials:
            st.ingest_file(folder / t.files[0], manifest=m, trial_name=t.name, kind=t.kind,
                           annotation=folder / t.annotation, up_axis="+Y" if t.kind == "static" else "-X")
    legacy = config_hash({"reader": READER_VERSION, "up_axis": None, "allow_truncated": False})[:8]
    con = sqlite3.connect(store / "catalog.sqlite")
    for tid, summary in con.execute("SELECT trial_id, summary FROM revisions").fetchall():
        s = json.loads(summary)
        s["options"] = legacy
        for k in ("opts", "reason"):
            s.pop(k, None)
        for k in ("up_axis_session", "axis_evidence", "subject_id", "subject_source"):
            s["details"].pop(k, None)
        con.execute("UPDATE revisions SET summary = ? WHERE trial_id = ?", (json.dumps(s), tid))
    con.commit()
    con.close()
    with Store.open(store) as st:
        report = ingest_paths([folder], st)
        status = {r.trial_id.split("/")[1]: r for r in report.rows}
        assert status["Athlete01_Static01"].status == "unchanged"
        tumble = status["Athlete01_Tumble01"]
        assert tumble.status == "new revision"
        assert tumble.warnings[0].startswith("new revision: up axis -X -> +Y (static trial Athlete01_Static01")
        revs = [t for t in st.trials(all_revisions=True) if t.name == "Athlete01_Tumble01"]
        assert [r.revision for r in revs] == [1, 2]
        assert revs[0].summary["details"]["up_axis_found"] == "-X"
        assert revs[1].summary["reason"].startswith("up axis -X -> +Y")
        _assert_in_the_true_frame(st, sim)
        print_report(report)
        assert "new revision: up axis -X -> +Y" in capsys.readouterr().out
        # and again: nothing changes
        assert {r.status for r in ingest_paths([folder], st).rows} == {"unchanged"}


def test_axis_evidence_counts_only_upright_frames():
    # A synthetic body: 0.5 s standing (Z up), then 3 s turning about X at 2 turns/s (head-foot vector
    # through every direction), then 1 s lying along -Y. Only the standing frames are upright evidence.
    from mocap_ingest.axes import detect_up_axis

    rate = 100.0
    t = np.arange(int(4.5 * rate)) / rate
    ang = np.where(t < 0.5, 0.0, np.where(t < 3.5, (t - 0.5) * 4 * np.pi, 0.5 * np.pi))
    up = np.stack([np.zeros_like(t), -np.sin(ang), np.cos(ang)], axis=1)       # head direction
    pelvis = np.array([0.3, -0.2, 0.9])
    pts = np.stack([pelvis + 0.75 * up, pelvis + 0.75 * up, pelvis - 0.85 * up, pelvis - 0.85 * up], axis=1)
    pts[t >= 3.5] += np.array([0.0, 0.0, -0.85])                                # lying on the floor
    labels = ["LFHD", "RFHD", "LHEE", "RHEE"]
    assert detect_up_axis(pts, labels)[0] == "+Z"
    from mocap_ingest.axes import axis_evidence

    ev = axis_evidence(pts, labels, rate)
    assert ev.axis == "+Z" and abs(ev.votes["+Z"] - 0.5) < 0.1 and set(ev.votes) == {"+Z", "-Y"}


def test_each_file_is_read_once(tmp_path, monkeypatch):
    # The up-axis pass reads the files of a session without a stated axis; the ingest pass reuses that parse.
    import mocap_ingest.c3d_read as reader
    from c3d_cases import write_simple

    files = [write_simple(tmp_path / "raw" / f"t{i}.c3d", T=40 + i) for i in range(3)]
    calls = []
    original = reader.read_trials
    monkeypatch.setattr(reader, "read_trials", lambda path, **kw: calls.append(path) or original(path, **kw))
    with Store.open(tmp_path / "store") as st:
        assert ingest_paths([tmp_path / "raw"], st).ok
        assert len(calls) == 3 and len(st.trials()) == 3
        write_simple(files[0], T=50)  # a changed file is read once more; the others are known to the store
        calls.clear()
        assert [r.status for r in ingest_paths([tmp_path / "raw"], st).rows] == ["new revision", "unchanged",
                                                                                  "unchanged"]
        assert len(calls) == 1
