"""Augmentation keeps images, 2D joints and 3D truth consistent; losses behave at their optimum."""
from __future__ import annotations

import numpy as np
import torch

from trainer.augment import AugmentConfig, augment_batch
from trainer.losses import data_loss, prior_loss, smpl_loss
from body.mirror import mirror_rotvecs


def _dot_batch(B=6, S=64):
    """Images with one bright dot at joint 0 (normalized coords), random 3D joints and poses."""
    g = torch.Generator().manual_seed(0)
    j2d = (torch.rand(B, 25, 2, generator=g) - 0.5)
    imgs = torch.zeros(B, 3, S, S)
    px = ((j2d[:, 0] + 1) * S / 2).long()
    for b in range(B):
        imgs[b, :, px[b, 1] - 1:px[b, 1] + 2, px[b, 0] - 1:px[b, 0] + 2] = 1.0
    return {"images": imgs, "joints2d": j2d, "visibility": torch.full((B, 25), 2),
            "poses": torch.randn(B, 24, 3, generator=g) * 0.3, "joints3d": torch.randn(B, 24, 3, generator=g)}


def test_image_and_joints_move_together():
    b = _dot_batch()
    a = augment_batch(b, AugmentConfig(rotation_deg=45, scale=(0.8, 1.2), flip=0.0), torch.Generator().manual_seed(1))
    S = b["images"].shape[-1]
    for i in range(len(b["images"])):
        img = a["images"][i, 0]
        ys, xs = torch.nonzero(img > 0.3, as_tuple=True)
        centre = torch.stack([xs.float().mean() + 0.5, ys.float().mean() + 0.5]) * 2 / S - 1
        assert torch.linalg.norm(centre - a["joints2d"][i, 0]) < 3.0 / S


def test_rotation_and_flip_of_3d_truth_match_the_2d_map():
    """Orthographic projections of the augmented 3D joints = the 2D map applied to the original ones."""
    b = _dot_batch()
    b["joints2d"] = torch.stack([b["joints3d"][..., 0], -b["joints3d"][..., 1]], -1)[:, :25 - 1]
    b["joints2d"] = torch.cat([b["joints2d"], b["joints2d"][:, :1]], 1)  # 25 rows; only identity matters
    a = augment_batch(b, AugmentConfig(rotation_deg=45, scale=(1.0, 1.0), flip=0.0), torch.Generator().manual_seed(2))
    proj = torch.stack([a["joints3d"][..., 0], -a["joints3d"][..., 1]], -1)
    torch.testing.assert_close(proj[:, :24], a["joints2d"][:, :24], atol=1e-5, rtol=0)


def test_flip_twice_is_identity_and_mirror_is_an_involution():
    p = torch.randn(4, 24, 3)
    torch.testing.assert_close(mirror_rotvecs(mirror_rotvecs(p)), p)
    b = _dot_batch()
    cfg = AugmentConfig(rotation_deg=0, scale=(1.0, 1.0), flip=1.0)
    a = augment_batch(augment_batch(b, cfg, torch.Generator().manual_seed(0)), cfg, torch.Generator().manual_seed(0))
    torch.testing.assert_close(a["joints2d"], b["joints2d"], atol=1e-6, rtol=0)
    torch.testing.assert_close(a["joints3d"], b["joints3d"], atol=1e-6, rtol=0)
    torch.testing.assert_close(a["images"], b["images"], atol=1e-5, rtol=0)


def test_losses_vanish_at_the_target_and_ignore_unlabeled_joints():
    a = torch.randn(3, 4)
    assert float(prior_loss(a, a, torch.ones(3, 4))) < 1e-3
    # W = 0 on masked components: their error does not count
    w = torch.tensor([[1.0, 1.0, 0.0, 0.0]]).repeat(3, 1)
    assert float(prior_loss(a, a + torch.tensor([0, 0, 5.0, 5.0]), w)) < 1e-3
    j = torch.randn(3, 25, 2)
    far = j.clone()
    far[:, 5] += 10.0
    weight = torch.ones(3, 25)
    weight[:, 5] = 0
    assert float(data_loss(far, j, weight)) < 1e-3
    assert float(data_loss(far, j, torch.ones(3, 25))) > 0.3
    t = torch.randn(3, 69)
    assert float(smpl_loss(t, t, torch.zeros(3, 4), torch.zeros(3, 10), torch.ones(3, dtype=torch.bool))) < 1e-3
    assert float(smpl_loss(t, t + 1, torch.zeros(3, 4), torch.zeros(3, 4), torch.zeros(3, dtype=torch.bool))) == 0.0


def test_procrustes_removes_a_similarity_exactly():
    from scipy.spatial.transform import Rotation

    from trainer.metrics import procrustes_align

    rng = np.random.default_rng(0)
    gt = rng.normal(size=(5, 24, 3))
    R = Rotation.random(5, random_state=1).as_matrix()
    pred = 0.7 * np.einsum("nij,nkj->nki", R, gt) + rng.normal(size=(5, 1, 3))
    np.testing.assert_allclose(procrustes_align(pred, gt), gt, atol=1e-9)
    noisy = gt + rng.normal(scale=0.1, size=gt.shape)
    assert np.abs(procrustes_align(noisy, gt) - gt).mean() < np.abs(noisy - gt).mean()
