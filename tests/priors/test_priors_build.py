"""Building priors from simulated fits: per-bin spaces beat the general one; representations; npz fits folder."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from core.errors import UserInputError
from priors.bins import BinningConfig
from priors.build import BuildConfig, build_prior
from priors.errors import PriorError
from priors.evaluate import format_evaluation
from priors.sources import sequences_from_npz_folder
from priors.synthetic import make_synthetic_sequences
from priors.taxonomy import GENERAL


def test_per_bin_spaces_need_fewer_components_than_general(built):
    art = built.artifact
    k_general = art.spaces[GENERAL].num_components
    for m in ("take-off", "somersault", "twist", "entry"):
        assert art.spaces[m].num_components < k_general
        s = art.evaluation["summary"][m]
        assert s["k_bin_for_same_error"] is not None and s["k_bin_for_same_error"] < k_general
        cmp = art.evaluation["per_bin_vs_general"][m]
        i = art.evaluation["k"].index(3)
        assert cmp["bin"][i] < cmp["general"][i]  # equal K: the bin's own space reconstructs better
    ev = art.evaluation
    assert ev["units"] == "deg" and ev["held_out_athletes"] and ev["mm_available"]
    assert all(e is not None for e in ev["spaces"]["twist"]["error_mm"])
    assert "K" in format_evaluation(ev)
    sp = art.spaces["twist"]
    assert sp.n_frames == built.binning.frames_per_bin["twist"]
    assert np.isclose(sp.cumulative_ratio[-1], 1.0) and sp.total_variance > sp.eigenvalues.sum()
    assert art.body_model_digest and art.sources[0]["content_hash"]


def test_continuity_fix_keeps_a_root_near_pi_compact(diving, toy_body):
    """A root rotation oscillating about pi (a handstand) flips between +x*pi and -x*pi in canonical rotvecs."""
    from body.rotations import canonicalize_rotvecs
    from priors.sources import make_sequence

    seqs = []
    for a in range(3):
        t = np.linspace(0, 6 * np.pi, 300)
        poses = np.zeros((300, 24, 3))
        poses[:, 0, 0] = np.pi + 0.3 * np.sin(t + a)
        poses[:, 1:] = np.random.default_rng(a).normal(0, 0.01, (300, 23, 3))
        poses[:, 0] = canonicalize_rotvecs(poses[:, 0])
        seqs.append(make_sequence(poses, athlete=f"A{a}", trial_id=f"t{a}", trial_label="entry"))
    assert np.var(np.concatenate([s.poses[:, 0, 0] for s in seqs])) > 5.0  # the raw flips
    res = build_prior(seqs, diving, BuildConfig("d", "1.0.0", representation="smpl_full"), toy_body)
    g = res.artifact.spaces[GENERAL]
    assert g.total_variance < 0.1  # 0.3 rad amplitude: variance 0.045 + noise
    assert abs(abs(g.reference[0, 0]) - np.pi) < 0.05
    assert abs(g.components[0, 0]) > 0.99 and abs(g.eigenvalues[0] - 0.045) < 0.01  # PC1 = the root swing


@pytest.mark.parametrize("rep, units", [("joints3d", "mm"), ("joints2d", "normalized")])
def test_joint_representations(diving, toy_body, rep, units):
    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=30, seed=3)
    res = build_prior(seqs, diving, BuildConfig("j", "1.0.0", representation=rep, variance=0.9), toy_body)
    art = res.artifact
    assert art.dim == (72 if rep == "joints3d" else 48) and art.evaluation["units"] == units
    if rep == "joints2d":
        assert art.spaces[GENERAL].n_frames == 4 * sum(res.binning.frames_per_bin.values())  # 4 views
        from priors.representations import JointModel, project_views

        xy = project_views(JointModel(toy_body).joints(seqs[0].poses[:5])).reshape(-1, 24, 2)
        np.testing.assert_allclose(xy.mean(axis=1), 0.0, atol=1e-12)  # centred
        np.testing.assert_allclose(np.sqrt((xy ** 2).sum(-1).mean(-1)), 1.0)  # unit RMS radius
    else:
        j = art.spaces[GENERAL].mean.reshape(24, 3)
        assert np.allclose(j[0], 0.0) and 0.3 < np.linalg.norm(j[15]) < 1.0  # pelvis-relative head, metres


def test_events_mirror_and_body_model_mismatch(diving, toy_body):
    seqs = make_synthetic_sequences(n_athletes=3, trials_per_athlete=1, frames_per_segment=30,
                                    labels_from="events", body_model_digest="f" * 64)
    with pytest.raises(PriorError, match="not the given"):
        build_prior(seqs, diving, BuildConfig("e", "1.0.0"), toy_body)
    res = build_prior(seqs, diving, BuildConfig("e", "1.0.0", binning=BinningConfig(mirror=True)))
    assert res.binning.label_sources == {"events": 3} and res.artifact.spaces["twist"].n_frames == 3 * 30 * 2
    assert res.artifact.body_model_digest == "f" * 64


def test_npz_folder_with_side_files(tmp_path, diving):
    seqs = make_synthetic_sequences(n_athletes=2, trials_per_athlete=1, frames_per_segment=20, seed=4)
    for s in seqs:
        folder = tmp_path / s.athlete
        folder.mkdir()
        np.savez(folder / f"{s.trial_id}.npz", poses=s.poses.reshape(-1, 72), trans=np.zeros((s.num_frames, 3)),
                 betas=np.zeros(10), mocap_framerate=120.0, residual_mm=np.r_[np.full(s.num_frames - 5, 3.0), [99.0] * 5])
        (folder / f"{s.trial_id}.labels.json").write_text(json.dumps(
            [{"start": iv.start, "end": iv.end, "label": iv.label} for iv in s.intervals]))
    loaded = sequences_from_npz_folder(tmp_path)
    assert [s.athlete for s in loaded] == ["A00", "A01"] and loaded[0].intervals == seqs[0].intervals
    res = build_prior(loaded, diving, BuildConfig("n", "1.0.0", min_frames=5))
    assert res.binning.dropped["residual"] == 10
    assert res.artifact.sources[0]["trial_id"] == "A00/A00_t0"


def test_npz_reader_edge_cases(tmp_path):
    from priors.sources import read_npz_fit

    np.savez(tmp_path / "A_t.npz", poses=np.zeros((5, 156)), betas=np.zeros(16), mocap_framerate=np.array(60.0),
             gender=np.array(["female"], dtype=object), trans=np.zeros((5, 3)))
    s = read_npz_fit(tmp_path / "A_t.npz")  # SMPL-H poses, a pickled key that is skipped, athlete from the name
    assert (s.athlete, s.rate_hz, s.poses.shape) == ("A", 60.0, (5, 24, 3))
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(PriorError, match="no zip header"):
        read_npz_fit(tmp_path / "bad.npz")
    np.savez(tmp_path / "short.npz", poses=np.zeros((5, 10)))
    with pytest.raises(PriorError, match=r"expected \(T, 72\)"):
        read_npz_fit(tmp_path / "short.npz")


def test_npz_reader_reads_what_fit_export_writes(tmp_path):
    """`fit export`'s AMASS file: invalid frames are `frame_valid` False, SMPL's hand joints in smpl_hand_pose."""
    from priors.sources import read_npz_fit

    hands = np.full((4, 6), 0.25)
    np.savez(tmp_path / "A_t.npz", poses=np.zeros((4, 156)), smpl_hand_pose=hands,
             frame_valid=np.array([True, False, True, True]), mocap_framerate=np.array(100.0))
    s = read_npz_fit(tmp_path / "A_t.npz")
    assert s.valid.tolist() == [True, False, True, True]
    np.testing.assert_array_equal(s.poses[:, 22:].reshape(4, 6), hands)


def test_one_athlete_is_split_by_trial(diving, toy_body):
    """One athlete: no athlete can be held out, so the build says how to hold out trials instead; with
    --split-by trial the named trials (and their mirrored copies) are the evaluation set and nothing else."""
    from priors.build import _group_keys
    from priors.bins import bin_sequences

    seqs = make_synthetic_sequences(n_athletes=1, trials_per_athlete=6, frames_per_segment=30, seed=3)
    res = build_prior(seqs, diving, BuildConfig("solo", "1.0.0"), toy_body)
    assert "--split-by trial" in res.artifact.evaluation["skipped"]
    held = ("A00_t2", "A00_t5")
    cfg = BuildConfig("solo", "1.0.0", split_by="trial", held_out=held, binning=BinningConfig(mirror=True))
    ev = build_prior(seqs, diving, cfg, toy_body).artifact.evaluation
    assert ev["split_by"] == "trial" and tuple(ev["held_out"]) == held and "held_out_athletes" not in ev
    assert sorted(ev["train"]) == [f"A00_t{i}" for i in (0, 1, 3, 4)]
    assert ev["spaces"][GENERAL]["n_frames"] == 2 * 2 * 4 * 30  # 2 trials x mirrored x 4 bins x 30 frames
    assert ev["summary"]["twist"]["k_bin_for_same_error"] < ev["summary"]["twist"]["k_general"]
    assert format_evaluation(ev).startswith("held-out trials: A00_t2, A00_t5")
    binned, _ = bin_sequences(seqs, diving, BinningConfig(mirror=True))
    keys = _group_keys(binned, "trial")
    assert [k for b, k in zip(binned, keys) if b.mirrored] == [k for b, k in zip(binned, keys) if not b.mirrored]
    twin = [dataclasses.replace(s, session_id="other") for s in seqs[:1]]  # the same trial id in two sessions
    assert _group_keys(bin_sequences(seqs[:1] + twin, diving, BinningConfig())[0], "trial") == ["SA00/A00_t0", "other/A00_t0"]
    with pytest.raises(UserInputError, match="held-out trial"):
        build_prior(seqs, diving, BuildConfig("solo", "1.0.0", split_by="trial", held_out=("nope",)), toy_body)
    with pytest.raises(UserInputError, match="--split-by"):
        build_prior(seqs, diving, BuildConfig("solo", "1.0.0", split_by="session"), toy_body)
