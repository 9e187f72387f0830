"""The fitter on a real recording (../shared): tennis serves, where a fast toss arm once wound the elbow."""
from __future__ import annotations

import numpy as np

from fit.prior import default_pose_prior
from body.rotations import rotvec_to_rotmat
from fit.track import OUT_OF_RANGE_RAD, out_of_range


def test_out_of_range_flags_a_wound_elbow():
    prior = default_pose_prior(24)
    poses = np.zeros((3, 24, 3))
    poses[1, 18] = [1.49, -1.95, 0.28]   # left elbow flexed with a large twist: unusual but inside the limits
    poses[2, 18] = [-2.22, 1.91, -0.12]  # the same elbow after its twist wound past 180 deg: reads hyperextended
    assert out_of_range(rotvec_to_rotmat(poses), prior).tolist() == [False, False, True]


def test_no_joint_leaves_its_range_on_real_serves(c3d_dir):
    """At serve 1's contact the toss arm's elbow used to wind through 180 deg of twist and stay wound for 52
    frames (left elbow 'hyperextended' by 1.5 rad, forearm residuals up to 45 mm); the key-frame restart
    (FitConfig.restart_out_of_range) takes it out of that basin. Without the restart this test fails."""
    from body import load_body_arrays
    from mocap_ingest.c3d_read import read_trial
    from fit import FitConfig, fit_trials

    prior = default_pose_prior(24)
    trial = read_trial(c3d_dir / "kineticstoolkit" / "kinematics_tennis_serve.c3d")
    (fit,) = fit_trials(load_body_arrays("default"), [trial], cfg=FitConfig())
    over = np.maximum(fit.poses - prior.hi, 0.0) + np.maximum(prior.lo - fit.poses, 0.0)
    assert int((over.max(axis=(1, 2)) > OUT_OF_RANGE_RAD).sum()) == 0
    r = fit.marker_residual_mm[np.isfinite(fit.marker_residual_mm)]
    assert np.median(r) < 6.0 and np.percentile(r, 95) < 20.0


def test_re_solves_out_of_a_wound_basin_agree_between_solvers_and_are_needed(c3d_dir, monkeypatch):
    """The serve with NaN samples: with stage 1's re-solved placement the serving elbow wound through its
    twist (frames 260-288) and the restart from the last key found the same basin; the retry with the limits
    held hard, judged with them, takes it out. Both solvers take the same ways out; with the hard limits no
    harder (HARD_LIMITS = 1, in stage 1's tracking too) 89 frames stay wound."""
    from body import load_body_arrays
    from body.kinematics import BodyShape
    from body.markers import resolve_layout
    from mocap_ingest.c3d_read import read_trial
    from fit import FitConfig, track
    from fit.pipeline import calibrate_trials, fit_trial

    prior = default_pose_prior(24)
    model = load_body_arrays("default")
    trial = read_trial(c3d_dir / "kineticstoolkit" / "kinematics_tennis_serve_nan.c3d")
    shape = BodyShape.from_model(model, 10)
    spec = resolve_layout(None, model, labels=trial.labels)

    def wound(cfg, calib=None):
        calib = calib or calibrate_trials(shape, [trial], spec, prior, cfg)   # its re-solve tracks as well
        fit = fit_trial(shape, calib, trial, spec, prior, cfg)
        return fit, calib, int(out_of_range(rotvec_to_rotmat(fit.poses[fit.frame_valid]), prior).sum())

    a, calib, na = wound(FitConfig())
    b, _, nb = wound(FitConfig(solver="numpy"), calib)
    assert na == nb == 0
    assert np.abs(a.poses - b.poses).max() < 1e-6
    monkeypatch.setattr(track, "HARD_LIMITS", 1.0)
    *_, soft = wound(FitConfig())
    assert soft > 10, soft
