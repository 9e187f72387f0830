"""Joint layouts the trainer speaks: SMPL's 24 joints (3D) and OpenPose BODY_25 (2D, SMART's annotation format).

BODY_25 keypoints come from the body model as `body.keypoints` defines them (14 from SMPL joints, 11 from
surface vertices: nose, eyes, ears, toes, heels), the same map the capture export uses.
Left/right are the person's own sides (SMPL: +X is the body's left).
"""
from __future__ import annotations

import numpy as np

from body.keypoints import BODY25_NAMES, Body25Map, body25_map

__all__ = ["BODY25_EDGES", "BODY25_FLIP", "BODY25_NAMES", "MIDHIP", "NECK", "SMPL_FLIP", "body25_layout",
           "mirror_rotvecs"]

NECK, MIDHIP = 1, 8  # the torso used by torso-normalized PCK
# OpenPose's BODY_25 limbs, for drawing.
BODY25_EDGES = ((1, 0), (0, 15), (15, 17), (0, 16), (16, 18), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7),
                (1, 8), (8, 9), (9, 10), (10, 11), (11, 22), (22, 23), (11, 24), (8, 12), (12, 13), (13, 14),
                (14, 19), (19, 20), (14, 21))


def body25_layout(body_model) -> Body25Map:
    """How BODY_25 comes from `body_model` (a body.BodyModel): capture's map, 14 keypoints from joints and
    11 from surface vertices, so that synthetic sets, capture exports and the network agree."""
    a = body_model.arrays
    return body25_map(np.asarray(a.v_template), np.asarray(a.weights), len(a.parents))


_B25_PAIRS = ((2, 5), (3, 6), (4, 7), (9, 12), (10, 13), (11, 14), (15, 16), (17, 18), (19, 22), (20, 23), (21, 24))
_SMPL_PAIRS = ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21), (22, 23))


def _perm(n: int, pairs) -> np.ndarray:
    p = np.arange(n)
    for a, b in pairs:
        p[a], p[b] = b, a
    return p


BODY25_FLIP = _perm(25, _B25_PAIRS)   # index array: mirrored[j] = original[BODY25_FLIP[j]]
SMPL_FLIP = _perm(24, _SMPL_PAIRS)


def mirror_rotvecs(poses):
    """Mirror SMPL poses across the body's sagittal plane (x -> -x). poses: (..., 24, 3) rotvec -> same shape.

    A reflection M = diag(-1, 1, 1) maps a rotation R to M R M, whose rotation vector is (x, -y, -z);
    left and right joints swap. Works on numpy arrays and torch tensors.
    """
    sign = poses.new_tensor([1.0, -1.0, -1.0]) if hasattr(poses, "new_tensor") else np.array([1.0, -1.0, -1.0])
    return poses[..., SMPL_FLIP, :] * sign
