"""The MoSh-like fitter on synthetic trials of the toy model: Jacobian, recovery, gaps, swaps, resume, file format."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from body.model import BodyModel
from body.testing import make_toy_smpl_arrays
from body.markers import MarkerLayout
from fit import FitConfig, FitFormatError, fit_trials, read_fit, write_fit
from fit.calibrate import CalibrationInput, calibrate_subject
from fit.pipeline import fit_trial
from fit.prior import default_pose_prior, fit_pose_prior
from body.kinematics import BodyShape, build_marker_rig
from body.rotations import rotvec_to_rotmat
from simulate.synthetic_trial import make_synthetic_trial

# Small calibration for speed; the real settings are exercised by bench/fit_accuracy.py.
FAST = FitConfig(calib_frames=12, calib_iters=4, anneal=(1.0, 0.25), chunk_frames=100)


@pytest.fixture(scope="module")
def toy():
    return make_toy_smpl_arrays(num_betas=4)


def _layout(st, model):
    M = len(st.vertex_ids)
    return MarkerLayout("toy", st.trial.labels, st.vertex_ids, np.full(M, 0.0095), ("",) * M, model.model_id,
                        model.digest)


def _lbs_joints(model, poses, betas, trans):
    with torch.no_grad():
        out = BodyModel(model, dtype=torch.float64)(torch.tensor(poses), torch.tensor(np.tile(betas, (len(poses), 1))),
                                                    torch.tensor(trans))
    return out.joints.numpy()


def _joint_error_mm(model, fit, st):
    """Mean joint error, both bodies posed by body.lbs (the oracle, not the fitter's chain)."""
    v = fit.frame_valid
    pf = _lbs_joints(model, fit.poses[v], fit.betas, fit.trans[v])
    pg = _lbs_joints(model, st.poses[v], st.betas, st.trans[v])
    return float(np.linalg.norm(pf - pg, axis=-1).mean() * 1000)


def test_rig_jacobian_matches_finite_differences(toy):
    model = dataclasses.replace(toy, posedirs=None)  # the Jacobian leaves pose blend shapes out by design
    shape = BodyShape.from_model(model)
    rng = np.random.default_rng(1)
    betas = rng.normal(size=4) * 0.5
    ids = rng.choice(model.num_vertices, 30, replace=False)
    rig = build_marker_rig(shape, betas, ids, shape.rest_vertices(betas, ids))
    R = rotvec_to_rotmat(rng.normal(size=(2, 24, 3)) * 0.5)
    t = rng.normal(size=(2, 3))
    _, bones = rig.forward(R, t, with_bones=True)
    J = np.zeros((2, 30, 3, 75))
    for mids, cols, jac in rig.jacobian_blocks(bones):
        J[:, mids[:, None, None], np.arange(3)[None, :, None], cols[None, None, :]] = jac
    eps = 1e-6
    for j in range(24):
        for i in range(3):
            d = np.zeros(3)
            d[i] = eps
            Rp, Rm = R.copy(), R.copy()
            Rp[:, j] = R[:, j] @ rotvec_to_rotmat(d)
            Rm[:, j] = R[:, j] @ rotvec_to_rotmat(-d)
            fd = (rig.forward(Rp, t) - rig.forward(Rm, t)) / (2 * eps)
            np.testing.assert_allclose(J[..., 3 * j + i], fd, atol=1e-7)
    np.testing.assert_allclose(J[..., 72:], np.broadcast_to(np.eye(3), (2, 30, 3, 3)), atol=0)


@pytest.fixture(scope="module")
def noisy_fit(toy):
    st = make_synthetic_trial(toy, frames=240, noise_m=0.002, gap_fraction=0.1, seed=4)
    (fit,) = fit_trials(toy, [st.trial], _layout(st, toy), FAST)
    return st, fit


def test_fit_recovers_ground_truth(toy, noisy_fit):
    st, fit = noisy_fit
    assert fit.poses.shape == (240, 24, 3) and fit.frame_valid.all()
    assert _joint_error_mm(toy, fit, st) < 20.0
    shape = BodyShape.from_model(toy)
    assert abs(shape.height(fit.betas) - shape.height(st.betas)) < 0.02
    assert fit.summary["residual_median_mm"] < 6.0
    # residuals are NaN exactly where the marker is missing
    assert np.array_equal(np.isnan(fit.marker_residual_mm), st.trial.missing)


def test_marker_missing_in_all_frames_still_fits(toy):
    st = make_synthetic_trial(toy, frames=120, noise_m=0.001, seed=5)
    markers = st.trial.markers.copy()
    missing = st.trial.missing.copy()
    markers[:, 3] = np.nan
    missing[:, 3] = True
    trial = dataclasses.replace(st.trial, markers=markers, missing=missing)
    st = dataclasses.replace(st, trial=trial)
    (fit,) = fit_trials(toy, [trial], _layout(st, toy), FAST)
    assert fit.frame_valid.all()
    assert np.isnan(fit.marker_residual_mm[:, 3]).all()
    assert fit.summary["markers_never_seen"] == [trial.labels[3]]
    assert _joint_error_mm(toy, fit, st) < 20.0


def test_frames_without_markers_stay_nan(toy):
    st = make_synthetic_trial(toy, frames=150, noise_m=0.001, seed=6)
    markers = st.trial.markers.copy()
    missing = st.trial.missing.copy()
    markers[40:55] = np.nan
    missing[40:55] = True
    trial = dataclasses.replace(st.trial, markers=markers, missing=missing)
    (fit,) = fit_trials(toy, [trial], _layout(st, toy), FAST)
    assert fit.poses.shape[0] == 150 and fit.trans.shape[0] == 150
    assert not fit.frame_valid[40:55].any() and fit.frame_valid[:40].all() and fit.frame_valid[55:].all()
    assert np.isnan(fit.poses[40:55]).all() and np.isnan(fit.trans[40:55]).all()
    assert np.isfinite(fit.poses[55:]).all()
    assert fit.summary["frames_invalid"] == 15


def test_label_swap_is_flagged(toy):
    st = make_synthetic_trial(toy, frames=160, noise_m=0.001, seed=7)
    markers = st.trial.markers.copy()
    pos = st.points
    a, b = 0, int(np.argmax(np.linalg.norm(pos - pos[0], axis=1)))  # two far-apart markers
    markers[60:80, [a, b]] = markers[60:80, [b, a]]
    trial = dataclasses.replace(st.trial, markers=markers)
    (fit,) = fit_trials(toy, [trial], _layout(st, toy), FAST)
    assert fit.outlier[60:80, a].mean() > 0.9 and fit.outlier[60:80, b].mean() > 0.9
    assert fit.outlier[:60].mean() < 0.01
    assert _joint_error_mm(toy, fit, st) < 20.0  # the swap does not drag the body


def test_resume_after_interruption_equals_uninterrupted(toy, tmp_path):
    st = make_synthetic_trial(toy, frames=330, noise_m=0.002, seed=8)
    shape = BodyShape.from_model(toy, FAST.num_betas)
    prior = default_pose_prior()
    lay = _layout(st, toy)
    inp = [CalibrationInput(st.trial.markers, ~st.trial.missing, st.trial.times)]
    calib = calibrate_subject(shape, inp, lay.labels, lay.vertex_ids, lay.offsets_m, prior, FAST)
    whole = fit_trial(shape, calib, st.trial, lay, prior, FAST)

    class Killed(Exception):
        pass

    def kill_after_two(done, total):
        if done >= 200:
            raise Killed

    with pytest.raises(Killed):
        fit_trial(shape, calib, st.trial, lay, prior, FAST, work_dir=tmp_path, progress=kill_after_two)
    assert len(list(tmp_path.glob("chunk-*.npz"))) == 2
    seen = []
    resumed = fit_trial(shape, calib, st.trial, lay, prior, FAST, work_dir=tmp_path,
                        progress=lambda d, t: seen.append(d))
    np.testing.assert_array_equal(resumed.poses, whole.poses)
    np.testing.assert_array_equal(resumed.trans, whole.trans)
    assert resumed.summary["stage2_frames_per_s"] is not None and seen[-1] == 330


def test_fit_file_round_trip_and_version_check(noisy_fit, tmp_path):
    import h5py

    _, fit = noisy_fit
    path = write_fit(tmp_path / "a.h5", fit)
    back = read_fit(path)
    for name in ("betas", "poses", "trans", "frame_valid", "marker_residual_mm", "outlier", "marker_points"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fit, name))
    assert back.marker_labels == fit.marker_labels and back.summary == fit.summary
    with h5py.File(path, "a") as f:
        f.attrs["version"] = 99
    with pytest.raises(FitFormatError, match="newer"):
        read_fit(path)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(FitFormatError, match="not an HDF5"):
        read_fit(tmp_path / "junk.h5")


def test_pose_prior_from_fits(noisy_fit):
    _, fit = noisy_fit
    prior = fit_pose_prior(fit.poses)
    assert prior.mean.shape == (24, 3) and np.all(np.linalg.eigvalsh(prior.precision[1:]) > 0)


def test_hidden_share_sees_both_sides_of_a_joint(toy):
    """Legs seen, trunk gone (a diver under water): the hips cannot be told from the pelvis, so they count as
    hidden; one occluded marker in a well-seen frame leaves them free; the root is hidden only by its markers."""
    from fit.track import hidden_share

    shape = BodyShape.from_model(toy)
    ids = np.random.default_rng(3).choice(toy.num_vertices, 200, replace=False)
    rig = build_marker_rig(shape, np.zeros(4), ids, shape.rest_vertices(np.zeros(4), ids))
    legs = [1, 2, 4, 5, 7, 8, 10, 11]
    on_legs = np.isin(rig.bones[:, 0], legs) & (rig.bone_w[:, 0] > 0.9)
    assert on_legs.sum() >= 10
    only_legs = hidden_share(rig, on_legs[None])[0]
    assert only_legs[1] > 0.5 and only_legs[2] > 0.5       # hips: nothing on the pelvis side
    assert only_legs[0] > 0.5                              # root: most of the body is gone
    assert only_legs[16] > 0.9                             # a shoulder: its arm is gone
    one_gap = np.ones(len(ids), dtype=bool)
    one_gap[np.flatnonzero(rig.bones[:, 0] == 0)[0]] = False
    almost = hidden_share(rig, one_gap[None])[0]
    assert almost.max() < 0.2 and almost[1] < 0.05
    np.testing.assert_allclose(hidden_share(rig, np.ones((1, len(ids)), dtype=bool)), 0.0, atol=1e-12)
