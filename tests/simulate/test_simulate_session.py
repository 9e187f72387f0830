"""Simulated sessions end to end: C3D round trip through read_trial, ground truth consistent with the files,
faults at their configured rates, markers on the skin in clean mode, determinism, and the CLI + ingest."""
from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from body.markers import is_unlabeled
from mocap_ingest.c3d_read import read_trial
from simulate import FaultConfig, load_truth, simulate_session

torch.set_num_threads(1)
FAULTS = FaultConfig(noise_mm=1.5, gap_rate=0.08, swap_rate=0.02, ghost_rate=0.5)


@pytest.fixture(scope="module")
def model():
    from body.loaders import load_body_model

    return load_body_model("default")


@pytest.fixture(scope="module")
def faulty(tmp_path_factory, model):
    return simulate_session(tmp_path_factory.mktemp("faulty"), "diving", athletes=1, trials=2, seed=7,
                            faults=FAULTS, body_model=model)


@pytest.fixture(scope="module")
def clean(tmp_path_factory, model):
    return simulate_session(tmp_path_factory.mktemp("clean"), "boxing", athletes=1, trials=1, seed=3,
                            faults=FaultConfig.clean(), body_model=model)


def _pairs(sim):
    return [(t, load_truth(t.truth), read_trial(t.c3d)) for t in sim.trials]


def test_every_array_has_T_rows_and_events_round_trip(faulty):
    assert [t.kind for t in faulty.trials] == ["static", "motion", "motion"]
    for st, truth, trial in _pairs(faulty):
        T = st.num_frames
        assert trial.num_frames == T and trial.rate_hz == 120.0 and trial.subject == "Athlete01"
        for name in ("poses", "trans", "joints", "markers_true", "missing", "occluded"):
            assert truth.arrays[name].shape[0] == T, name
        assert truth.poses.shape == (T, 24, 3) and truth.markers_true.shape == (T, len(trial.labels), 3)
        assert trial.labels == tuple(truth.marker_labels)
        # One event per sub-motion start, label = sub-motion, context General, at the right frame.
        assert [(e.label, e.context, e.frame) for e in trial.events] == [(l, "General", a) for l, a, _ in
                                                                          truth.submotions]
        with open(st.annotation) as fh:
            rows = list(csv.DictReader(fh))
        assert [(r["label"], int(r["start_frame"]), int(r["end_frame"])) for r in rows] == list(truth.submotions)
        assert truth.submotions[0][1] == 0 and truth.submotions[-1][2] == T - 1


def test_gaps_swaps_ghosts_and_noise_match_the_truth(faulty):
    total_swaps = 0
    for st, truth, trial in _pairs(faulty):
        T, K = truth.missing.shape
        np.testing.assert_array_equal(trial.missing, truth.missing)
        assert FAULTS.gap_rate * 0.95 <= truth.missing.mean() <= 0.35
        assert truth.occluded.sum() <= truth.missing.sum() and not (truth.occluded & ~truth.missing).any()
        # Ghosts: unlabeled points kept apart, as many tracks and samples as the truth says.
        assert trial.unlabeled.shape[1] == truth.ghost_count > 0
        assert all(is_unlabeled(l) for l in trial.unlabeled_labels)
        assert int(np.isfinite(trial.unlabeled).all(-1).sum()) == truth.ghost_samples
        # Swaps: inside each listed range column a holds marker b (and vice versa); nowhere else.
        swapped = np.zeros((T, K), bool)
        for sw in truth.swaps:
            a, b = trial.marker_index(sw.a), trial.marker_index(sw.b)
            fr = slice(sw.start, sw.stop)
            err = np.linalg.norm(trial.markers[fr, [a, b]] - truth.markers_true[fr, [b, a]], axis=-1)
            assert err.max() < 0.01
            swapped[fr, [a, b]] = True
        total_swaps += len(truth.swaps)
        if st.kind == "motion":
            frames_in_swaps = sum(s.stop - s.start for s in truth.swaps)
            assert frames_in_swaps <= 3 * FAULTS.swap_rate * T + FAULTS.swap_frames[1]
        ok = ~truth.missing & ~swapped
        err = (trial.markers - truth.markers_true)[ok]
        assert abs(err.std() - FAULTS.noise_mm * 1e-3) < 0.3e-3          # 1.5 mm per axis
        assert np.abs(err).max() < 0.01
    assert total_swaps >= 1


def test_occlusion_grows_when_the_body_folds_and_under_water(faulty):
    share = {}
    for st, truth, _ in _pairs(faulty):
        for label, a, b in truth.submotions:
            share.setdefault(label, []).append(truth.occluded[a:b + 1].mean())
    share = {k: float(np.mean(v)) for k, v in share.items()}
    assert share["static"] < 0.01
    assert share["somersault"] > 3 * share["take-off"] + 0.01      # tucked/piked: thighs against the chest
    assert share["entry"] > 0.3                                     # hands and head below the water surface


def test_clean_markers_sit_on_the_skin_at_their_offset(clean, model):
    for st, truth, trial in _pairs(clean):
        assert not trial.missing.any() and trial.unlabeled.shape[1] == 0 and not truth.swaps
        np.testing.assert_allclose(trial.markers, truth.markers_true, atol=2e-5)      # C3D keeps 0.01 mm
        frames = np.linspace(0, st.num_frames - 1, 5).round().astype(int)
        with torch.no_grad():
            out = model(torch.as_tensor(truth.poses[frames], dtype=torch.float32),
                        torch.as_tensor(np.tile(truth.betas, (5, 1)), dtype=torch.float32),
                        torch.as_tensor(truth.trans[frames], dtype=torch.float32))
            normals = model.vertex_normals(out.vertices).numpy()
        verts = out.vertices.numpy()
        vid = truth.marker_vertex_ids
        d = truth.markers_true[frames] - verts[:, vid]
        dist = np.linalg.norm(d, axis=-1)
        np.testing.assert_allclose(dist, np.broadcast_to(truth.marker_offsets_m, dist.shape), atol=5e-4)
        cos = (d / dist[..., None] * normals[:, vid]).sum(-1)
        assert cos.min() > 0.99                                      # along the outward normal
        np.testing.assert_allclose(out.joints.numpy(), truth.joints[frames], atol=1e-4)
        # Boxing is on the floor: the lowest point of the body touches y = 0.
        assert np.abs(verts[..., 1].min(axis=1)).max() < 0.02
        # Placement jitter stays near the layout vertex (the fitter's sliding range).
        rest = model.v_template.numpy()
        assert np.linalg.norm(rest[vid] - rest[truth.layout_vertex_ids], axis=-1).max() < 0.03


def test_same_seed_same_files(tmp_path, model):
    def run(out):
        return simulate_session(out, "gymnastics", athletes=1, trials=1, seed=11, static=False,
                                faults=FAULTS, body_model=model)

    a, b = run(tmp_path / "a"), run(tmp_path / "b")
    for x, y in zip(a.trials, b.trials):
        assert x.c3d.read_bytes() == y.c3d.read_bytes()
        ta, tb = load_truth(x.truth), load_truth(y.truth)
        for k in ta.arrays:
            np.testing.assert_array_equal(ta.arrays[k], tb.arrays[k], err_msg=k)
    c = simulate_session(tmp_path / "c", "gymnastics", athletes=1, trials=1, seed=12, static=False,
                         faults=FAULTS, body_model=model)
    assert not np.array_equal(load_truth(c.trials[0].truth).betas, load_truth(a.trials[0].truth).betas)
    # The faults draw from their own stream: a clean run of the same seed has the same motion.
    d = simulate_session(tmp_path / "d", "gymnastics", athletes=1, trials=1, seed=11, static=False,
                         faults=FaultConfig.clean(), body_model=model)
    np.testing.assert_array_equal(load_truth(d.trials[0].truth).poses, load_truth(a.trials[0].truth).poses)


def test_cli_session_is_accepted_by_ingest(tmp_path, capsys):
    from cli import main

    out = tmp_path / "sim"
    assert main(["simulate", "session", str(out), "--sport", "boxing", "--athletes", "1", "--trials", "1",
                 "--marker-set", "cmu-41", "--seed", "2"]) == 0
    folder = out / "boxing-Athlete01"
    assert (folder / "session.toml").is_file() and (out / "simulation.json").is_file()
    trial = read_trial(folder / "Athlete01_Round01.c3d")
    assert len(trial.labels) == 41 and not trial.unknown_labels
    assert main(["ingest", str(folder), "--store", str(tmp_path / "store")]) == 0
    assert "ingested" in capsys.readouterr().out
    # Existing output needs --force; a bad sport is a one-line usage error.
    assert main(["simulate", "session", str(out), "--sport", "boxing", "--athletes", "1", "--trials", "0"]) == 2
    assert main(["simulate", "session", str(tmp_path / "x"), "--sport", "curling"]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "unknown sport 'curling'" in err and "Traceback" not in err


def test_load_truth_refuses_what_is_not_ground_truth(tmp_path):
    from core.errors import MissingFileError, UserInputError

    with pytest.raises(MissingFileError):
        load_truth(tmp_path / "none.truth.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(UserInputError, match="not a readable"):
        load_truth(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(UserInputError, match="not a simulation ground-truth"):
        load_truth(tmp_path / "other.npz")


def test_simulate_command_passes_only_what_was_given(stop_at, tmp_path):
    # no option restated in the command: simulate_session's and FaultConfig's own defaults apply, and the help
    # text states the library's values
    import dataclasses
    import inspect

    import cli
    import commands.simulate as cmd
    import simulate

    seen = stop_at(simulate, "simulate_session")
    with pytest.raises(stop_at.Stopped):
        cli.main(["simulate", "session", str(tmp_path / "s")])
    assert seen[-1] == {"faults": simulate.FaultConfig(), "body_model": "default", "overwrite": False}
    with pytest.raises(stop_at.Stopped):
        cli.main(["simulate", "session", str(tmp_path / "s"), "--athletes", "2", "--seed", "0", "--noise-mm", "0",
                  "--no-static"])
    assert seen[-1]["athletes"] == 2 and seen[-1]["seed"] == 0 and seen[-1]["static"] is False
    assert seen[-1]["faults"] == dataclasses.replace(simulate.FaultConfig(), noise_mm=0.0)
    src = inspect.getsource(cmd.session)
    params = inspect.signature(simulate_session).parameters  # the module's import: the real one
    for name in ("sport", "athletes", "trials", "seed", "marker_set"):
        assert f"the library's {params[name].default}" in src, name
    f = simulate.FaultConfig()
    for v in (f.noise_mm, f.gap_rate, f.swap_rate, f.ghost_rate):
        assert f"the library's {v}" in src
