"""Filming given poses (trainer.synthetic.render_poses): camera, venue, occluders and motion blur."""
from __future__ import annotations

import numpy as np
import pytest

from trainer.synthetic import SceneConfig, render_poses


def _poses(n, S=1, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, 0.15, (n, 1, 72)).repeat(S, 1)
    p[..., :3] = 0.0   # upright in the world: the view alone sets the root
    return p, np.zeros((n, S, 3))


def _film(body_model, poses, trans, **kw):
    n = len(poses)
    cfg = SceneConfig(**{"size": 32, "seed": 5, "source_px": None, **kw})
    return render_poses(body_model, poses, trans, np.zeros((n, 10)), np.arange(n) % 2, ("a", "b"), cfg)


def test_labels_are_consistent_with_the_pose_as_filmed(body_model):
    import torch

    p, t = _poses(6)
    d = _film(body_model, p, t, height=(2.0, 3.0))
    assert d.images.shape == (6, 32, 32, 3) and d.submotions == ("a", "b")
    assert d.poses.shape == (6, 72) and (d.visibility > 0).all()
    # the stored pose (root in the camera frame) through the body model gives the stored 3D joints
    with torch.no_grad():
        out = body_model(torch.as_tensor(d.poses, dtype=body_model.dtype).view(-1, 24, 3),
                         torch.as_tensor(d.betas, dtype=body_model.dtype))
    j = out.joints.double().numpy()
    j = j - j[:, :1]
    np.testing.assert_allclose(j, d.joints3d - d.joints3d[:, :1], atol=1e-4)
    # a camera 2-3 m above the pelvis looks down: the body's up axis tilts toward the camera (+z)
    from scipy.spatial.transform import Rotation

    up = Rotation.from_rotvec(d.poses[:, :3]).apply([0.0, 1.0, 0.0])
    assert (up[:, 2] > 0.2).all()


def test_an_occluder_hides_keypoints_as_labeled_but_not_visible(body_model):
    p, t = _poses(8)
    clear = _film(body_model, p, t, occluder=0.0, clutter=0)
    hidden = _film(body_model, p, t, occluder=1.0, clutter=0)
    assert (hidden.visibility == 1).sum() > (clear.visibility == 1).sum()
    np.testing.assert_allclose(hidden.joints2d, clear.joints2d)       # same views, same labels
    assert not np.array_equal(hidden.images, clear.images)


def test_motion_blur_averages_sub_frames_and_a_still_exposure_costs_nothing(body_model):
    p, t = _poses(4, S=3)
    still = _film(body_model, p[:, :1], t[:, :1], clutter=0, occluder=0.0)
    same = _film(body_model, p, t, clutter=0, occluder=0.0)            # three equal sub-frames
    np.testing.assert_array_equal(same.images, still.images)
    moving = t.copy()
    moving[:, 0, 0], moving[:, 2, 0] = -0.25, 0.25                     # the athlete crosses 0.5 m in the exposure
    blurred = _film(body_model, p, moving, clutter=0, occluder=0.0)
    np.testing.assert_allclose(blurred.joints2d, still.joints2d, atol=1e-4)   # labels: the middle sub-frame
    diff = np.abs(blurred.images.astype(int) - still.images.astype(int))
    assert diff.mean() > 1.0


def test_a_lower_source_resolution_loses_detail(body_model):
    p, t = _poses(4)
    sharp = _film(body_model, p, t, clutter=8, occluder=0.0, size=64)
    coarse = _film(body_model, p, t, clutter=8, occluder=0.0, size=64, source_px=(16, 16))

    def detail(x):  # mean absolute horizontal gradient
        return np.abs(np.diff(x.astype(float), axis=2)).mean()

    assert detail(coarse.images) < 0.8 * detail(sharp.images)


def test_bad_shapes_and_settings_are_refused(body_model):
    from core.errors import SportscapError

    p, t = _poses(2)
    with pytest.raises(SportscapError, match="render_poses needs"):
        render_poses(body_model, p, t[:1], np.zeros((2, 10)), np.zeros(2, int), ("a",), SceneConfig(size=32))
    with pytest.raises(SportscapError, match="occluder"):
        SceneConfig(occluder=1.5).check()
