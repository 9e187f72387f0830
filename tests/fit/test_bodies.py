"""One body per person: before stage 1 pools trials, a check that their rigid marker distances are one body's
(the subject identity given at ingest: tests/mocap_ingest/test_subject_identity.py)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from mocap_ingest.c3d_read import read_trial
from mocap_ingest.c3d_write import write_c3d
from simulate import FaultConfig, simulate_session
from mocap_ingest.store import Store

torch.set_num_threads(1)
FAST = {"calib_frames": 10, "calib_iters": 3, "anneal": (1.0, 0.25)}


@pytest.fixture(scope="module")
def model():
    from body.loaders import load_body_model

    return load_body_model("default")


@pytest.fixture
def fast_config(monkeypatch):
    from fit import config

    defaults = config.FitConfig.__init__.__defaults__
    names = [f for f in config.FitConfig.__dataclass_fields__]
    monkeypatch.setattr(config.FitConfig.__init__, "__defaults__",
                        tuple(FAST.get(n, d) for n, d in zip(names, defaults)))


def _loose(sim, folder, *, names=None, subject=None):
    """Every simulated trial rewritten unprefixed (or with one shared `subject` prefix) into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for t in sim.trials:
        person = "abc"[int(t.athlete[-2:]) - 1]
        tr = read_trial(t.c3d)
        name = names(t, person) if names else f"{'static' if t.kind == 'static' else 'move'}-{person}.c3d"
        out.append(write_c3d(folder / name, tr.markers, tr.labels, tr.rate_hz, subject=subject, up_axis="+Z",
                             is_static=t.kind == "static"))
    return out


def _people(tmp_path, model, heights, trials=1, seed=3):
    return simulate_session(tmp_path / "sim", "gymnastics", athletes=len(heights), trials=trials, seed=seed,
                            heights=heights, faults=FaultConfig(noise_mm=1.5, gap_rate=0.05, swap_rate=0.0,
                                                                ghost_rate=0.0),
                            body_model=model, marker_set="plug-in-gait-39", rate_hz=30.0)


def test_loose_files_of_three_people_are_calibrated_separately(tmp_path, model, fast_config, capsys):
    # `sportscap ingest raw/` on three unprefixed people of clearly different heights, then `fit raw`:
    # three bodies, each calibrated from its own two trials, and the fit says so.
    from cli import main

    sim = _people(tmp_path, model, (1.50, 1.70, 1.90))
    _loose(sim, tmp_path / "raw")
    store = tmp_path / "store"
    assert main(["ingest", str(tmp_path / "raw"), "--store", str(store)]) == 0
    capsys.readouterr()
    assert main(["fit", "raw", "--store", str(store)]) == 0
    out = capsys.readouterr().out
    with Store.open(store) as st:
        heights = {f.trial_id[-1]: round(f.summary["height_m"], 2) for f in st.latest_fits("raw").values()}
    assert len(set(heights.values())) == 3, heights     # pooled, all three would get one body's height
    assert ("note: trials without a subject id of session raw: 3 bodies, calibrated separately: "
            "[raw/move-a, raw/static-a]; [raw/move-b, raw/static-b]; [raw/move-c, raw/static-c]") in out
    with Store.open(store) as st:
        fits = st.latest_fits("raw")
        assert len(fits) == 6
        heights = {}
        for tid, f in fits.items():
            person = tid[-1]
            assert f.summary["calibration_group"] == [f"raw/move-{person}", f"raw/static-{person}"]
            assert any("3 bodies" in n for n in f.summary["calibration_notes"])
            heights.setdefault(person, set()).add(round(f.summary["height_m"], 3))
        # one calibration per body: its trials share a height, and the heights are the people's
        assert all(len(h) == 1 for h in heights.values())
        got = [next(iter(heights[p])) for p in "abc"]
        assert np.all(np.abs(np.array(got) - np.array([1.50, 1.70, 1.90])) < 0.06), got
        for t in st.trials():  # nothing named these people: recorded as such
            assert (t.summary["details"]["subject_id"], t.summary["details"]["subject_source"]) == (None, "none")


def test_two_trials_of_one_person_are_pooled(tmp_path, model):
    from fit.pipeline import split_bodies, subject_key
    from mocap_ingest.ingest import ingest_paths

    sim = _people(tmp_path, model, (1.62,), trials=2)
    _loose(sim, tmp_path / "raw", names=lambda t, p: f"{t.trial.split('_')[1].lower()}.c3d")
    with Store.open(tmp_path / "store") as st:
        assert ingest_paths([tmp_path / "raw"], st).ok
        recs = st.trials("raw")
        assert len(recs) == 3 and {subject_key(r) for r in recs} == {None}
        split = split_bodies(recs, {r.trial_id: st.load_trial(r.trial_id) for r in recs}, None)
        assert split.groups == ((0, 1, 2),) and not split.notes


def test_one_prefix_on_two_bodies_is_split(tmp_path, model):
    # Vicon's default subject name on two different people: the identity says one, the markers say two.
    from fit.pipeline import split_bodies, subject_key
    from mocap_ingest.ingest import ingest_paths

    sim = _people(tmp_path, model, (1.55, 1.85), trials=0)
    _loose(sim, tmp_path / "raw", subject="New Subject")
    with Store.open(tmp_path / "store") as st:
        assert ingest_paths([tmp_path / "raw"], st).ok
        recs = st.trials("raw")
        assert {subject_key(r) for r in recs} == {"New Subject"}
        assert recs[0].summary["details"]["subject_source"] == "label prefix"
        split = split_bodies(recs, {r.trial_id: st.load_trial(r.trial_id) for r in recs}, "New Subject")
        assert split.groups == ((0,), (1,))
        assert "subject New Subject of session raw: 2 bodies" in split.notes[0]
        assert "raw/static-b is another body" in split.notes[1]


def test_rigid_distances_and_mismatch():
    from fit.bodies import TOLERANCE, body_mismatch, group_bodies, rigid_distances

    rng = np.random.default_rng(0)
    labels = ["LKNE", "LANK", "RKNE", "RANK", "LASI", "RASI", "LFHD", "RFHD"]
    base = np.array([[0.1, 0.5, 0], [0.1, 0.08, 0], [-0.1, 0.5, 0], [-0.1, 0.08, 0], [0.12, 1.0, 0.05],
                     [-0.12, 1.0, 0.05], [0.05, 1.6, 0.08], [-0.05, 1.6, 0.08]])
    one = base[None] + rng.normal(0, 0.001, (50, 8, 3))
    same = base[None] + rng.normal(0, 0.001, (40, 8, 3))
    taller = 1.12 * base[None] + rng.normal(0, 0.001, (40, 8, 3))
    da, db, dc = (rigid_distances(x, labels) for x in (one, same, taller))
    assert set(da) == {"LFHD-RFHD", "LASI-RASI", "LKNE-LANK", "RKNE-RANK"}
    assert body_mismatch(da, db)[0] < 0.01 < TOLERANCE < body_mismatch(da, dc)[0]
    assert body_mismatch(da, {"LKNE-LANK": 0.4})[0] is None         # too few shared pairs: no verdict
    # unidentified trials the check cannot judge stay apart; identified ones stay with their subject
    assert group_bodies(["a", "b"], [da, {"LKNE-LANK": 0.4}], identified=False).groups == ((0,), (1,))
    assert group_bodies(["a", "b"], [da, {"LKNE-LANK": 0.4}], identified=True).groups == ((0, 1),)
