"""The lab store: content addressing, idempotent and atomic ingest (SIGKILL at any point), revisions,
HDF5 round trips with format versions, fits and prior provenance, verify."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from c3d_cases import snapshot, write_simple
from core.errors import NotFoundError
from mocap_ingest.c3d_read import read_trial
from mocap_ingest.errors import C3DFormatError, StoreVersionError
from mocap_ingest.manifest import ManifestTrial, SessionManifest
from mocap_ingest.store import Store, config_hash, read_trial_h5, write_trial_h5

REPO = Path(__file__).resolve().parents[2]


def test_ingest_is_content_addressed_and_idempotent(tmp_path):
    src = write_simple(tmp_path / "in" / "walk.c3d", T=50)
    with Store.open(tmp_path / "store") as st:
        r = st.ingest_file(src, session_id="S1")
        assert r.status == "ingested" and len(r.trials) == 1
        rec = r.trials[0]
        assert rec.trial_id == "S1/walk" and rec.revision == 1 and rec.frames == 50
        raw = st.raw_path(rec.sha256)
        assert raw.read_bytes() == src.read_bytes() and raw.stat().st_mode & 0o222 == 0  # read-only
        before = snapshot(st.root)
        again = st.ingest_file(src, session_id="S1")
        assert again.status == "unchanged" and again.trials[0].revision == 1
        assert snapshot(st.root) == before
        t = st.load_trial("S1/walk")
        ref = read_trial(src)
        np.testing.assert_array_equal(t.missing, ref.missing)
        np.testing.assert_allclose(t.markers[~t.missing], ref.markers[~ref.missing])
        assert t.labels == ref.labels and t.events == ref.events and t.rate_hz == ref.rate_hz
        assert st.verify().ok and not st.verify().orphans


def test_changed_file_becomes_a_new_revision_and_the_old_one_stays(tmp_path):
    src = write_simple(tmp_path / "walk.c3d", T=40)
    with Store.open(tmp_path / "store") as st:
        r1 = st.ingest_file(src, session_id="S")
        write_simple(src, T=45)  # re-exported after gap filling
        r2 = st.ingest_file(src, session_id="S")
        assert r2.status == "new revision" and r2.trials[0].revision == 2
        assert st.trial("S/walk").frames == 45
        assert st.load_trial("S/walk", revision=1).num_frames == 40
        assert st.raw_path(r1.sha256).is_file() and r1.sha256 != r2.sha256
        assert [t.revision for t in st.trials("S", all_revisions=True)] == [1, 2]
        assert [t.revision for t in st.trials("S")] == [2]


def test_bad_file_leaves_the_store_unchanged(tmp_path):
    good = write_simple(tmp_path / "good.c3d")
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(good.read_bytes()[:3000])
    with Store.open(tmp_path / "store") as st:
        st.ingest_file(good)
        before = snapshot(st.root)
        with pytest.raises(C3DFormatError, match="truncated") as info:
            st.ingest_file(bad)
        assert str(bad) in str(info.value)  # names the user's file, not a staged copy
        assert snapshot(st.root) == before and st.verify().ok


def test_session_manifest_metadata_reaches_the_records(tmp_path):
    src = write_simple(tmp_path / "dive01.c3d")
    ann = tmp_path / "dive01.submotions.csv"
    ann.write_text("start,end,label\n0,10,take-off\n")
    m = SessionManifest(session_id="2026-12-13-diving-A01", date="2026-12-13", athlete="A01", sex="female",
                        sport="diving", marker_set="plug-in-gait-39",
                        trials=(ManifestTrial("dive01", ("dive01.c3d",), "motion", ann.name),), folder=tmp_path)
    with Store.open(tmp_path / "store") as st:
        rec = st.ingest_file(src, manifest=m, trial_name="dive01", annotation=ann).trials[0]
        assert (rec.session_id, rec.athlete, rec.sport, rec.sex) == ("2026-12-13-diving-A01", "A01", "diving", "female")
        assert Path(rec.annotation_path).read_text() == ann.read_text()
        s = st.session("2026-12-13-diving-A01")
        assert s.trials == 1 and s.manifest["session"]["marker_set"] == "plug-in-gait-39"
        with pytest.raises(NotFoundError):
            st.session("nope")


def test_trial_file_format_version_is_checked(tmp_path):
    t = read_trial(write_simple(tmp_path / "a.c3d"))
    p = write_trial_h5(tmp_path / "t.h5", t)
    assert read_trial_h5(p).labels == t.labels
    import h5py

    with h5py.File(p, "a") as f:
        f.attrs["encoding-version"] = "99"
    with pytest.raises(StoreVersionError, match="upgrade"):
        read_trial_h5(p)


def test_newer_store_is_refused(tmp_path):
    Store.open(tmp_path / "s").close()
    (tmp_path / "s" / "store.json").write_text(json.dumps({"format": "sportscap.store", "version": 99}))
    with pytest.raises(StoreVersionError, match="upgrade sportscap"):
        Store.open(tmp_path / "s")


def test_verify_finds_damaged_and_missing_files(tmp_path):
    src = write_simple(tmp_path / "a.c3d")
    with Store.open(tmp_path / "store") as st:
        rec = st.ingest_file(src).trials[0]
        obj = Path(rec.raw_path)
        os.chmod(obj, 0o644)
        obj.write_bytes(b"x" + obj.read_bytes()[1:])
        Path(rec.array_path).unlink()
        rep = st.verify()
        assert not rep.ok and any("damaged" in p for p in rep.problems) and any("cannot open" in p for p in rep.problems)


def test_fits_are_copied_in_idempotently(tmp_path):
    src = write_simple(tmp_path / "a.c3d")
    fit = tmp_path / "fit.h5"
    fit.write_bytes(b"pretend hdf5 written by the fitter")
    cfg = {"iterations": 20, "prior": "gmm"}
    with Store.open(tmp_path / "store") as st:
        tid = st.ingest_file(src, session_id="S").trials[0].trial_id
        assert st.find_fit(tid, config_hash(cfg)) is None
        fid = st.add_fit(tid, fit, cfg, {"residual_mm": 4.2}, "sha256:abc")
        assert st.add_fit(tid, fit, dict(reversed(cfg.items())), {}, "sha256:abc") == fid
        assert st.find_fit(tid, config_hash(cfg)) == fid
        assert st.fit_path(fid).read_bytes() == fit.read_bytes()
        (rec,) = st.fits("S")
        assert rec.summary == {"residual_mm": 4.2} and rec.session_id == "S" and rec.revision == 1
        assert st.fit(fid) == rec
        with pytest.raises(NotFoundError, match="no fit 'fit-nope'"):
            st.fit("fit-nope")
        st.add_prior_provenance("diving@1.0.0", [fid], {"bins": 4})
        assert st.prior_provenance("diving@1.0.0") == [fid]
        with pytest.raises(NotFoundError):
            st.add_prior_provenance("x@1", ["fit-nope"])
        assert st.verify().ok


def test_latest_fit_is_the_newest_revisions_newest_fit(tmp_path):
    src = write_simple(tmp_path / "a.c3d")
    fit = tmp_path / "fit.h5"
    fit.write_bytes(b"first fit")
    with Store.open(tmp_path / "store") as st:
        tid = st.ingest_file(src, session_id="S").trials[0].trial_id
        first = st.add_fit(tid, fit, {"v": 1}, {}, "sha256:abc")
        assert st.latest_fits()[tid].fit_id == first
        fit.write_bytes(b"second fit, another config")
        second = st.add_fit(tid, fit, {"v": 2}, {}, "sha256:abc")
        assert {r.fit_id for r in st.fits("S")} == {first, second}
        assert st.latest_fits("S")[tid].fit_id == second
        assert st.latest_fits("no-such-session") == {}


_CHILD = """
import sys
from mocap_ingest.store import Store
st = Store.open(sys.argv[1])
for f in sys.argv[2:]:
    st.ingest_file(f, session_id="K")
    print("done", f, flush=True)
"""


def _run_child(store: Path, files, env_extra=None, kill_after: tuple[int, float] | None = None) -> int:
    """Ingest `files` in a child; with kill_after=(n, s) SIGKILL it s seconds after its n-th file is in."""
    env = dict(os.environ, **(env_extra or {}))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(store), *map(str, files)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    if kill_after is not None:
        n, delay = kill_after
        for _ in range(n):
            proc.stdout.readline()
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=120)
    return proc.returncode


def _check_consistent_then_complete(store: Path, files) -> None:
    with Store.open(store) as st:
        rep = st.verify()
        assert rep.ok, rep.problems
        n_before = len(st.trials())
        for f in files:
            st.ingest_file(f, session_id="K")
        assert len(st.trials()) == len(files) >= n_before
        assert all(t.revision == 1 for t in st.trials("K", all_revisions=True))
        assert st.verify().ok
        for t in st.trials():
            st.load_trial(t.trial_id)


@pytest.mark.parametrize("point", ["after_parse", "after_object", "after_arrays", "before_commit"])
def test_sigkill_at_each_write_step_leaves_a_consistent_store(tmp_path, point):
    files = [write_simple(tmp_path / f"t{i}.c3d", T=30 + i) for i in range(3)]
    store = tmp_path / "store"
    Store.open(store).close()
    with Store.open(store) as st:
        st.ingest_file(files[0], session_id="K")  # one already in: the kill hits the second
    rc = _run_child(store, files[1:], {"SPORTSCAP_STORE_CRASH_AT": point})
    assert rc == -signal.SIGKILL
    with Store.open(store) as st:
        assert [t.trial_id for t in st.trials()] == ["K/t0"]  # the interrupted one is not half there
    _check_consistent_then_complete(store, files)


def test_sigkill_at_random_moments(tmp_path):
    files = [write_simple(tmp_path / f"r{i}.c3d", T=200) for i in range(8)]
    rng = np.random.default_rng(0)
    for n, after in enumerate((1, 3, 5, 6)):
        store = tmp_path / f"store{n}"
        rc = _run_child(store, files, kill_after=(after, float(rng.uniform(0.0, 0.04))))
        assert rc == -signal.SIGKILL  # killed mid-batch, not finished
        with Store.open(store) as st:
            assert after <= len(st.trials()) < len(files)
        _check_consistent_then_complete(store, files)


def test_reads_the_kept_version_1_trial_file():
    """A trial file written by format version 1, kept in tests/data: every later reader must read it."""
    t = read_trial_h5(REPO / "tests" / "data" / "mocap_ingest" / "trial_v1.h5")
    assert t.subject == "Athlete01" and t.rate_hz == 100.0 and t.first_frame == 9
    assert t.labels == ("LASI", "RASI", "C7") and t.markers.shape == (5, 3, 3)
    assert t.missing.sum() == 1 and t.missing[2, 1] and np.isnan(t.markers[2, 1]).all()
    assert t.markers[4, 2, 2] == pytest.approx(0.44)
    assert t.events[0].label == "take-off" and t.events[0].frame == 3
    assert t.model_outputs["LKneeAngles"].shape == (5, 3) and t.unlabeled_labels == ("*0",)
    assert t.conversions[0] == "mm -> m" and t.meta == {"manufacturer": "Vicon"}


def test_different_files_never_share_a_trial_id(tmp_path, capsys):
    # `a b.c3d` and `a-b.c3d` slug to the same name: two trials (a-b, a-b-2), as `session init` names them,
    # whether they come in one batch or one at a time; a revision is only a newer copy of one file name.
    from cli import main

    raw = tmp_path / "raw"
    a, b = write_simple(raw / "a b.c3d", T=30), write_simple(raw / "a-b.c3d", T=35)
    assert main(["ingest", str(raw), "--store", str(tmp_path / "s1")]) == 0
    with Store.open(tmp_path / "s1") as st:
        assert {t.trial_id: t.frames for t in st.trials()} == {"raw/a-b": 30, "raw/a-b-2": 35}
        assert {t.trial_id: Path(t.source).name for t in st.trials()} == {"raw/a-b": "a b.c3d", "raw/a-b-2": "a-b.c3d"}
        write_simple(b, T=38)  # a-b.c3d re-exported: a new revision of its own trial, the other untouched
        r = st.ingest_file(b)
        assert r.status == "new revision" and r.trials[0].trial_id == "raw/a-b-2"
        assert st.ingest_file(a).status == "unchanged"
        assert [(t.trial_id, t.revision) for t in st.trials(all_revisions=True)] == \
            [("raw/a-b", 1), ("raw/a-b-2", 1), ("raw/a-b-2", 2)]
    with Store.open(tmp_path / "s2") as st:  # one at a time, the other order
        assert st.ingest_file(b).trials[0].trial_id == "raw/a-b"
        assert st.ingest_file(a).trials[0].trial_id == "raw/a-b-2"
        assert st.ingest_file(b).status == "unchanged" and st.ingest_file(a).status == "unchanged"
        assert len(st.trials(all_revisions=True)) == 2


def test_two_ingests_of_one_file_at_once_make_one_revision(tmp_path, monkeypatch):
    # Both ingests are held just after their "is it unchanged?" query until the other has made its own (or
    # a generous timeout says the other is waiting for the write lock): the query must run under the lock.
    import threading

    src = write_simple(tmp_path / "walk.c3d", T=40)
    Store.open(tmp_path / "store").close()
    barrier = threading.Barrier(2)
    original = Store._latest

    def latest_then_wait(self, *args):
        rows = original(self, *args)
        try:
            barrier.wait(timeout=3.0)
        except threading.BrokenBarrierError:  # the other one is blocked on the lock: as it should be
            pass
        return rows

    monkeypatch.setattr(Store, "_latest", latest_then_wait)
    results, errors = [], []

    def ingest():
        try:
            with Store.open(tmp_path / "store") as st:
                results.append(st.ingest_file(src, session_id="S").status)
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=ingest) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors and sorted(results) == ["ingested", "unchanged"]
    with Store.open(tmp_path / "store") as st:
        assert [(t.trial_id, t.revision) for t in st.trials(all_revisions=True)] == [("S/walk", 1)]
