"""One body per person: a subject identity at ingest (prefix, SUBJECTS, manifest, file name, or none)."""
from __future__ import annotations

from mocap_ingest.store import Store


def test_subject_identity_sources(tmp_path):
    from c3d_cases import write_simple
    from mocap_ingest.manifest import ManifestTrial, SessionManifest

    raw = tmp_path / "raw"
    files = {"prefix": write_simple(raw / "jump.c3d", subject="Derrick"),
             "name": write_simple(raw / "41_01.c3d"), "date": write_simple(raw / "2024-05-01_walk.c3d"),
             "word": write_simple(raw / "walk_fast.c3d")}
    with Store.open(tmp_path / "store") as st:
        got = {k: st.ingest_file(p).details[0] for k, p in files.items()}
        m = SessionManifest(session_id="S", date="2026-01-01", athlete="A01", sex="female", sport="gymnastics",
                            marker_set="plug-in-gait-39", trials=(ManifestTrial("t", ("41_01.c3d",)),))
        got["manifest"] = st.ingest_file(files["name"], manifest=m, trial_name="t").details[0]
    ids = {k: (d["subject_id"], d["subject_source"]) for k, d in got.items()}
    assert ids == {"prefix": ("Derrick", "label prefix"), "name": ("41", "file name"), "date": (None, "none"),
                   "word": (None, "none"), "manifest": ("A01", "session manifest athlete")}
