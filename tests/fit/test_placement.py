"""fit.placement: each marker's rest point re-solved from tracked frames (poses fixed), and stage 1's use of it."""
from __future__ import annotations

import numpy as np
import pytest

from body.kinematics import BodyShape, build_marker_rig
from body.rotations import rotvec_to_rotmat
from body.testing import make_toy_smpl_arrays
from fit.config import FitConfig
from fit.placement import _WINDOW, placement_frames, refit_placement, solve_points
from fit.prior import default_pose_prior
from simulate.synthetic_trial import make_synthetic_trial


@pytest.fixture(scope="module")
def toy():
    model = make_toy_smpl_arrays(num_betas=4)
    return model, BodyShape.from_model(model)


def _rigs(shape, rng, M=20, shift_m=0.02):
    """The true rig (markers on vertices of the toy, some skinned to several bones) and one whose points are
    off by ~shift_m."""
    ids = np.arange(0, shape.model.num_vertices, max(1, shape.model.num_vertices // M))[:M]
    betas = rng.normal(size=shape.num_betas) * 0.5
    true = build_marker_rig(shape, betas, ids, shape.rest_vertices(betas, ids))
    off = true.points + rng.normal(size=true.points.shape) * shift_m
    return true, build_marker_rig(shape, betas, ids, off)


@pytest.mark.parametrize("solver", ["compiled", "numpy"])
def test_exact_poses_give_back_the_true_points(toy, solver):
    _, shape = toy
    rng = np.random.default_rng(0)
    true, start = _rigs(shape, rng)
    T = 40
    R = rotvec_to_rotmat(rng.normal(size=(T, true.num_joints, 3)) * 0.4)
    tr = rng.normal(size=(T, 3))
    obs = true.forward(R, tr)
    w = np.ones((T, true.num_markers))
    got = solve_points(start, R, tr, obs, w, np.full(true.num_markers, 1e-9), FitConfig(solver=solver))
    assert np.abs(got - true.points).max() < 1e-7
    # a prior weight pulls toward the rig's own points; a marker never seen (w = 0) keeps its point exactly
    w[:, 3] = 0.0
    got = solve_points(start, R, tr, obs, w, np.full(true.num_markers, 1e-9), FitConfig(solver=solver))
    assert np.array_equal(got[3], start.points[3])
    # as much prior as data: between the two
    half = solve_points(start, R, tr, obs, np.ones_like(w), np.full(true.num_markers, float(T)),
                        FitConfig(solver=solver))
    gap = np.linalg.norm(true.points - start.points, axis=1)
    assert np.all(np.linalg.norm(half - start.points, axis=1) < gap)
    assert np.all(np.linalg.norm(half - true.points, axis=1) < gap)


def _tracked_residual_mm(rig, trial, prior):
    from fit.track import track_frames

    vis = ~trial.missing
    tr = track_frames(rig, trial.markers, vis, trial.times, prior, FitConfig())
    return float(np.median(np.linalg.norm(rig.forward(tr.R, tr.trans) - np.nan_to_num(trial.markers), axis=-1)[vis]))


def test_a_tracked_trial_moves_displaced_points_back_and_swaps_do_not_drag_them(toy):
    """The whole step on a synthetic trial tracked with points 1 cm off: the re-solved points are nearer the
    truth and the trial fits better; labels swapped in 3 % of frames change nothing that matters (robust
    weights)."""
    model, shape = toy
    prior = default_pose_prior(model.num_joints)
    errs = []
    for swaps in (0.0, 0.03):
        st = make_synthetic_trial(model, frames=240, noise_m=0.001, swap_fraction=swaps, seed=1)
        assert bool(st.swaps) == (swaps > 0)
        t, ids = st.trial, st.vertex_ids
        off = st.points + np.random.default_rng(2).normal(size=st.points.shape) * 0.01
        start = build_marker_rig(shape, st.betas, ids, off)
        pts, res_mm = refit_placement(start, [t.markers], [~t.missing], [t.times], prior, FitConfig(),
                                      np.full(len(ids), 24.0))
        before = np.median(np.linalg.norm(off - st.points, axis=1))
        errs.append(np.median(np.linalg.norm(pts - st.points, axis=1)))
        assert errs[-1] < 0.8 * before
        fitted = build_marker_rig(shape, st.betas, ids, pts)
        assert _tracked_residual_mm(fitted, t, prior) < 0.75 * _tracked_residual_mm(start, t, prior)
        assert 0.0 < res_mm < 10.0
    assert abs(errs[1] - errs[0]) < 0.001


def test_frames_are_all_frames_under_the_budget_and_even_windows_over_it():
    assert [len(i) for i in placement_frames([100, 50], 1000)] == [100, 50]
    idx = placement_frames([5000, 1000, 40], 1500)
    total = sum(len(i) for i in idx)
    assert 0.8 * 1500 <= total <= 1.3 * 1500
    for n, i in zip([5000, 1000, 40], idx):
        assert len(i) and i.min() >= 0 and i.max() < n and np.all(np.diff(i) > 0)
    runs = np.split(idx[0], np.flatnonzero(np.diff(idx[0]) > 1) + 1)   # contiguous windows, spread over the trial
    assert len(runs) >= 3 and all(len(r) == _WINDOW for r in runs)
    assert runs[0][0] == 0 and runs[-1][-1] == 4999


def test_stage_one_with_the_re_solve_fits_its_trial_better(toy):
    from fit.calibrate import CalibrationInput, calibrate_subject

    model, shape = toy
    st = make_synthetic_trial(model, frames=240, noise_m=0.001, seed=3)
    t = st.trial
    inp = [CalibrationInput(t.markers, ~t.missing, t.times)]
    prior = default_pose_prior(model.num_joints)
    fast = dict(calib_frames=12, calib_iters=4, anneal=(1.0, 0.25))
    a = calibrate_subject(shape, inp, t.labels, st.vertex_ids, np.full(len(st.vertex_ids), 0.0095), prior,
                          FitConfig(placement_refits=0, **fast))
    b = calibrate_subject(shape, inp, t.labels, st.vertex_ids, np.full(len(st.vertex_ids), 0.0095), prior,
                          FitConfig(**fast))
    assert np.array_equal(a.betas, b.betas) and np.array_equal(a.anchors, b.anchors)   # only the points move
    moved = np.linalg.norm(b.points - a.points, axis=1)
    assert moved.max() > 0 and moved.max() < 0.02
    # what the summary says the re-solve moved is in the reported height and slide
    assert not np.array_equal(a.skin_m, b.skin_m) and not np.array_equal(a.drift_m, b.drift_m)
    err_a = np.linalg.norm(a.points - st.points, axis=1)
    err_b = np.linalg.norm(b.points - st.points, axis=1)
    assert np.median(err_b) <= np.median(err_a)
