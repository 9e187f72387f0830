"""Joint layouts the trainer speaks: SMPL's 24 joints (3D) and OpenPose BODY_25 (2D, SMART's annotation format).

BODY_25 joints come from SMPL joints through a fixed (25, 24) linear map. Joints SMPL has no joint for
(eyes, ears, small toes, heels) are "not labeled" (visibility 0, as in COCO/SMART) in everything the trainer
makes; the nose is approximated by SMPL's head joint and MidHip by the mean of the hips.
Left/right are the person's own sides (SMPL: +X is the body's left).
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "BODY25_FLIP", "BODY25_FROM_SMPL", "BODY25_LABELED", "BODY25_NAMES", "BODY25_EDGES",
    "NECK", "MIDHIP", "SMPL_FLIP", "mirror_rotvecs",
]

BODY25_NAMES = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
    "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
    "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
NECK, MIDHIP = 1, 8  # the torso used by torso-normalized PCK
# Skeleton edges for drawing (OpenPose's limb pairs restricted to the labeled joints).
BODY25_EDGES = ((1, 0), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7), (1, 8), (8, 9), (9, 10), (10, 11),
                (8, 12), (12, 13), (13, 14), (14, 19), (11, 22))

_SOURCES = {0: (15,), 1: (12,), 2: (17,), 3: (19,), 4: (21,), 5: (16,), 6: (18,), 7: (20,), 8: (1, 2),
            9: (2,), 10: (5,), 11: (8,), 12: (1,), 13: (4,), 14: (7,), 19: (10,), 22: (11,)}


def _body25_from_smpl() -> np.ndarray:
    M = np.zeros((25, 24), dtype=np.float32)
    for b, sources in _SOURCES.items():
        M[b, list(sources)] = 1.0 / len(sources)
    return M


BODY25_FROM_SMPL = _body25_from_smpl()                 # (25, 24): joints25 = M @ joints24
BODY25_LABELED = BODY25_FROM_SMPL.sum(axis=1) > 0      # (25,) bool: which joints SMPL can give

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
