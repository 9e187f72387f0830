"""Venue nuisances for rendered pairs (trainer.clutter)."""
from __future__ import annotations

import numpy as np

from trainer.clutter import LIMB_KEYPOINTS, background, limb_occluder, occluded_keypoints


def test_background_shapes_add_structure_to_the_flat_noisy_colour():
    plain = background(np.random.default_rng(0), 64, shapes=0)
    busy = background(np.random.default_rng(0), 64, shapes=12)
    assert plain.shape == busy.shape == (64, 64, 3) and busy.dtype == np.uint8
    # the plain background is one colour plus noise; shapes bring other colours: far larger spread
    assert busy.reshape(-1, 3).std(0).mean() > 2 * plain.reshape(-1, 3).std(0).mean()


def test_the_limb_occluder_covers_a_limb_keypoint_and_only_what_lies_under_it():
    rng = np.random.default_rng(4)
    uv = rng.uniform(10, 54, (25, 2))
    hit = np.zeros(25, bool)
    for _ in range(20):
        mask, colour = limb_occluder(rng, uv, 64, torso_px=12.0)
        under = occluded_keypoints(mask, uv)
        assert mask.any() and colour.shape == (3,)
        px = np.floor(uv).astype(int)
        np.testing.assert_array_equal(under, mask[px[:, 1], px[:, 0]])
        hit |= under
    assert hit[list(LIMB_KEYPOINTS)].any()


def test_keypoints_outside_the_frame_are_not_under_the_occluder():
    mask = np.ones((32, 32), bool)
    uv = np.array([[-3.0, 5.0], [5.0, 40.0], [10.0, 10.0]])
    np.testing.assert_array_equal(occluded_keypoints(mask, uv), [False, False, True])
