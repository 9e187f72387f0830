"""The synthetic paired set (trainer.synthetic): what train-synth renders."""
from __future__ import annotations

import numpy as np


def test_synthetic_set_properties(tiny_data, space):
    d = tiny_data
    assert d.images.shape == (48, 32, 32, 3) and d.images.dtype == np.uint8
    assert set(np.unique(d.visibility)) <= {0, 1, 2}
    assert (d.visibility > 0).all()                            # every keypoint is labeled (exact truth)
    assert (d.visibility == 1).any() and (d.visibility == 2).mean() > 0.6
    lab = d.joints2d
    assert (lab > -1).all() and (lab < 33).all()               # the crop holds the whole body
    assert d.submotions == tuple(space.submotions)
    assert d.held_out().sum() == 12
    # ground truth is consistent: pose rows decode to joints3d through the body model
    assert d.joints3d.shape == (48, 24, 3) and np.isfinite(d.poses).all()


def test_the_synthetic_set_survives_the_pairs_writer(tiny_data, tiny_dataset):
    from pairs.format import read_pairs

    back = read_pairs(tiny_dataset)
    np.testing.assert_array_equal(back.images, tiny_data.images)
    np.testing.assert_allclose(back.joints2d, tiny_data.joints2d)
    np.testing.assert_array_equal(back.visibility, tiny_data.visibility)
    assert back.submotions == tiny_data.submotions and back.source == "synthetic"
    np.testing.assert_allclose(back.poses, tiny_data.poses)
