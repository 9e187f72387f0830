"""Training-time augmentation as in SportsCap: rotation +-45 deg, scale 0.7-1.3, horizontal flip (L/R swap).

Applied to a whole batch at once on its device: one affine warp of the images (`grid_sample`) and the same
map on the normalized 2D joints; the 3D ground truth follows (flip mirrors the SMPL pose and swaps sides;
an in-plane image rotation by r is a camera-frame rotation about Z by -r of the root and the 3D joints).
Random numbers come from the `generator` passed in, so a step's augmentation is reproducible.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from body.keypoints import BODY25_MIRROR
from body.mirror import SMPL_MIRROR, mirror_rotvecs

__all__ = ["AugmentConfig", "augment_batch"]


@dataclass(frozen=True)
class AugmentConfig:
    rotation_deg: float = 45.0
    scale: tuple[float, float] = (0.7, 1.3)
    flip: float = 0.5  # probability

    @classmethod
    def off(cls) -> "AugmentConfig":
        return cls(rotation_deg=0.0, scale=(1.0, 1.0), flip=0.0)


def _rotz(angle: Tensor) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(c), torch.zeros_like(c)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).view(-1, 3, 3)


def augment_batch(batch: dict, cfg: AugmentConfig, generator: torch.Generator) -> dict:
    """batch: images (B, 3, H, W) float; joints2d (B, 25, 2) normalized; visibility (B, 25); optional
    poses (B, 24, 3) rotvec camera-frame root, joints3d (B, 24, 3). Returns a new dict (inputs untouched)."""
    import roma

    imgs = batch["images"]
    B, dev = imgs.shape[0], imgs.device

    def uniform(lo, hi):
        return (torch.rand(B, generator=generator) * (hi - lo) + lo).to(dev)

    r = torch.deg2rad(uniform(-cfg.rotation_deg, cfg.rotation_deg))
    s = uniform(*cfg.scale)
    flip = (torch.rand(B, generator=generator) < cfg.flip).to(dev)
    fx = torch.where(flip, -1.0, 1.0)
    c, sn = torch.cos(r), torch.sin(r)
    # forward map on normalized image coords (x right, y down): p' = s Rot(r) F p
    A = torch.stack([torch.stack([s * c * fx, -s * sn], -1), torch.stack([s * sn * fx, s * c], -1)], -2)  # (B,2,2)
    Ainv = torch.linalg.inv(A)
    theta = torch.cat([Ainv, torch.zeros(B, 2, 1, device=dev, dtype=A.dtype)], -1)
    grid = torch.nn.functional.affine_grid(theta.to(imgs.dtype), list(imgs.shape), align_corners=False)
    out = dict(batch)
    out["images"] = torch.nn.functional.grid_sample(imgs, grid, mode="bilinear", padding_mode="border",
                                                    align_corners=False)
    j2d, vis = batch["joints2d"], batch["visibility"]
    f25 = torch.as_tensor(BODY25_MIRROR, device=dev)
    j2d = torch.where(flip[:, None, None], j2d[:, f25], j2d)
    out["visibility"] = torch.where(flip[:, None], vis[:, f25], vis)
    out["joints2d"] = torch.einsum("bij,bkj->bki", A, j2d)  # A holds the flip; j2d already has sides swapped
    if "poses" in batch:
        Rz = _rotz(-r)
        f24 = torch.as_tensor(SMPL_MIRROR, device=dev)
        poses = torch.where(flip[:, None, None], mirror_rotvecs(batch["poses"]), batch["poses"])
        root = Rz @ roma.rotvec_to_rotmat(poses[:, 0])
        out["poses"] = torch.cat([roma.rotmat_to_rotvec(root)[:, None], poses[:, 1:]], 1)
        if "joints3d" in batch:
            j3 = batch["joints3d"]
            j3 = torch.where(flip[:, None, None], j3[:, f24] * j3.new_tensor([-1.0, 1.0, 1.0]), j3)
            out["joints3d"] = torch.einsum("bij,bkj->bki", Rz, j3)
    return out
