"""Building from the lab store: the fitter's fits of one sport, annotation files from the manifest, provenance."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mocap_ingest.c3d_write import write_c3d
from fit import Fit, write_fit
from mocap_ingest.manifest import ManifestTrial, SessionManifest
from mocap_ingest.store import Store
from priors.errors import PriorError
from priors.sources import sequences_from_store
from priors.synthetic import make_synthetic_sequences

LABELS = ["LASI", "RASI", "LKNE", "RKNE"]


def _fit(trial_id: str, poses: np.ndarray, subject: str, digest: str) -> Fit:
    T, M = len(poses), len(LABELS)
    res = np.full((T, M), 4.0)
    res[:5] = 80.0  # five bad frames for the gate
    return Fit(trial_id=trial_id, subject=subject, rate_hz=120.0, betas=np.zeros(10), poses=poses,
               trans=np.zeros((T, 3)), frame_valid=np.ones(T, bool), marker_labels=tuple(LABELS),
               marker_residual_mm=res, outlier=np.zeros((T, M), bool), marker_anchors=np.arange(M),
               marker_points=np.zeros((M, 3)), marker_drift_mm=np.zeros(M), layout_vertex_ids=np.arange(M),
               layout_name="test", body_model_id="toy", body_model_digest=digest, config={"iterations": 3})


@pytest.fixture
def store(tmp_path):
    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=20, seed=5)
    root = tmp_path / "store"
    with Store.open(root) as st:
        for s in seqs:
            sess = tmp_path / s.athlete
            sess.mkdir()
            T = s.num_frames
            c3d = write_c3d(sess / "dive.c3d", np.random.default_rng(0).normal(0, 0.3, (T, 4, 3)) + [0, 1, 0],
                            LABELS, 120.0)
            ann = sess / "dive.submotions.json"
            ann.write_text(json.dumps([{"start": i.start, "end": i.end, "label": i.label} for i in s.intervals]))
            m = SessionManifest(session_id=f"2026-diving-{s.athlete}", date="2026-12-13", athlete=s.athlete,
                                sex="female", sport="diving", marker_set="x",
                                trials=(ManifestTrial("dive", ("dive.c3d",), "motion", ann.name),), folder=sess)
            rec = st.ingest_file(c3d, manifest=m, trial_name="dive", annotation=ann).trials[0]
            fit_file = write_fit(tmp_path / f"{s.athlete}.fit.h5", _fit(rec.trial_id, s.poses, s.athlete, "d" * 64))
            st.add_fit(rec.trial_id, fit_file, {"iterations": 3}, {"residual_mean_mm": 4.0}, "d" * 64)
    return root


def test_sequences_and_build_from_the_store(store, tmp_path):
    from priors.actions import build

    seqs = sequences_from_store(store, "diving")
    assert [s.athlete for s in seqs] == ["A00", "A01", "A02"]
    s = seqs[0]
    assert s.intervals and s.body_model_digest == "d" * 64 and s.fitter_config == {"iterations": 3}
    assert np.isnan(s.outlier_frac).sum() == 0 and s.residual_mm[0] == 80.0
    with pytest.raises(PriorError, match="no fits of boxing trials.*diving"):
        sequences_from_store(store, "boxing")
    out = build(sport="diving", name="diving", version="1.0.0", store=store, registry=tmp_path / "reg",
                body_model=None)
    assert out.status == "published" and out.binning["dropped"]["residual"] == 3 * 5
    assert out.artifact.body_model_digest == "d" * 64
    assert out.artifact.fitter_config == {"iterations": 3}
    with Store.open(store) as st:
        assert sorted(st.prior_provenance("diving@1.0.0")) == sorted(x.fit_id for x in seqs)


def test_sequence_from_a_slice_of_a_fit():
    """One repetition cut out of a long trial: arrays sliced, events re-based to the slice, gate inputs kept."""
    import dataclasses

    from mocap_ingest.trial import Event
    from priors.sources import sequence_from_fit

    poses = np.random.default_rng(1).normal(0, 0.2, (40, 24, 3))
    fit = dataclasses.replace(_fit("long", poses, "solo", "e" * 64),
                              events=(Event("swing", "General", 3, 0.025), Event("toss", "General", 25, 0.21)))
    s = sequence_from_fit(fit, athlete="solo", trial_id="long#2", frames=slice(20, 30))
    assert s.num_frames == 10 and np.array_equal(s.poses, poses[20:30])
    assert [(e.label, e.frame) for e in s.events] == [("toss", 5)]
    assert s.body_model_digest == "e" * 64 and s.fit_id == "long#2" and len(s.content_hash) == 64
    assert np.allclose(s.residual_mm, 4.0) and not np.isnan(s.outlier_frac).any()
    whole = sequence_from_fit(fit, athlete="solo", trial_id="long")
    assert whole.residual_mm[0] == 80.0 and len(whole.events) == 2


def test_labels_come_from_the_intervals_parsed_at_ingest(store):
    """The build reads what ingest parsed, not the stored file; old revisions (raw object only) are parsed on read."""
    import sqlite3
    from pathlib import Path

    want = [s.intervals for s in sequences_from_store(store, "diving")]
    assert all(want)
    with Store.open(store, create=False) as st:
        objects = {Path(t.annotation_path) for t in st.trials()}
    kept = {p: p.read_bytes() for p in objects}
    for p in objects:
        p.chmod(0o644)
        p.write_text("not an annotation")
    assert [s.intervals for s in sequences_from_store(store, "diving")] == want
    for p, data in kept.items():
        p.write_bytes(data)
    con = sqlite3.connect(store / "catalog.sqlite")   # as an older sportscap wrote them
    for rowid, summary in con.execute("SELECT rowid, summary FROM revisions").fetchall():
        doc = json.loads(summary)
        del doc["annotation"]
        con.execute("UPDATE revisions SET summary = ? WHERE rowid = ?", (json.dumps(doc), rowid))
    con.commit()
    con.close()
    assert [s.intervals for s in sequences_from_store(store, "diving")] == want
