"""body.mirror: side names, permutations (SMPL, BODY_25, marker labels), exact dtype-preserving rotvec mirroring."""
from __future__ import annotations

import numpy as np
import pytest

from body.arrays import SMPL_JOINT_NAMES
from body.keypoints import BODY25_MIRROR, BODY25_NAMES
from body.mirror import SMPL_MIRROR, mirror_joint_name, mirror_permutation, mirror_rotvecs, reflect_rotvecs


def test_names_and_permutations():
    assert mirror_joint_name("left_hip") == "right_hip" and mirror_joint_name("right_wrist") == "left_wrist"
    assert mirror_joint_name("LShoulder") == "RShoulder" and mirror_joint_name("REar") == "LEar"
    assert mirror_joint_name("Nose") == "Nose" and mirror_joint_name("pelvis") == "pelvis"
    assert mirror_joint_name("L") == "L" and mirror_joint_name("Lx") == "Lx"
    # the pairs the trainer used to hard-code
    smpl_pairs = ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21), (22, 23))
    b25_pairs = ((2, 5), (3, 6), (4, 7), (9, 12), (10, 13), (11, 14), (15, 16), (17, 18), (19, 22), (20, 23), (21, 24))
    for perm, pairs, n in ((SMPL_MIRROR, smpl_pairs, 24), (BODY25_MIRROR, b25_pairs, 25)):
        want = np.arange(n)
        for a, b in pairs:
            want[a], want[b] = b, a
        np.testing.assert_array_equal(perm, want)
        assert perm.dtype == np.int64
    np.testing.assert_array_equal(mirror_permutation(SMPL_JOINT_NAMES), SMPL_MIRROR)
    np.testing.assert_array_equal(mirror_permutation(BODY25_NAMES), BODY25_MIRROR)
    # a marker without its twin in the set stays itself
    np.testing.assert_array_equal(mirror_permutation(("LASI", "RASI", "RBAK", "C7")), [1, 0, 2, 3])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_numpy_mirroring_is_exact_keeps_dtype_and_copies(dtype):
    p = np.random.default_rng(0).normal(size=(6, 24, 3)).astype(dtype)
    m = mirror_rotvecs(p)
    assert m.dtype == dtype and not np.shares_memory(m, p)
    np.testing.assert_array_equal(mirror_rotvecs(m), p)
    np.testing.assert_array_equal(m[:, 2], p[:, 1] * np.array([1, -1, -1], dtype))
    np.testing.assert_array_equal(m[:, 0], reflect_rotvecs(p[:, 0]))
    assert reflect_rotvecs(p).dtype == dtype


def test_torch_mirroring_matches_numpy():
    import torch

    p = np.random.default_rng(1).normal(size=(4, 24, 3)).astype(np.float32)
    t = mirror_rotvecs(torch.tensor(p))
    assert t.dtype == torch.float32
    np.testing.assert_array_equal(t.numpy(), mirror_rotvecs(p))
    torch.testing.assert_close(mirror_rotvecs(t), torch.tensor(p), rtol=0, atol=0)


def test_mirror_matches_reflected_rotation_matrices():
    """M R M with M = diag(-1, 1, 1) is the rotation of the reflected rotvec."""
    from body.rotations import rotvec_to_rotmat

    r = np.random.default_rng(2).normal(size=(50, 3))
    M = np.diag([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(rotvec_to_rotmat(reflect_rotvecs(r)), M @ rotvec_to_rotmat(r) @ M, atol=1e-12)
