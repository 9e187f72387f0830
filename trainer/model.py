"""The Motion Embedding Module (SportsCap Sec. 4.1): ResNet encoder, two FC layers and the heads.

Heads: sub-motion logits (M), pose coefficients alpha for every class (M, K; rows padded to K and masked
to K_m), root orientation (6-D rotation representation, camera frame), betas (S) and a weak-perspective
camera (s, tx, ty). theta = alpha @ B^m + a^m for the class m (ground truth while training, the argmax or
the user's choice at inference), 3D joints from the body model, and 2D joints J = s Pi(J3D) + t with
Pi(x, y, z) = (x, -y) (orthographic; image y points down). 2D joints are in normalized crop coordinates:
pixel u of a size-S crop is 2 u / S - 1 (pixel centres at i + 0.5), so the crop spans [-1, 1].

`direct_pose=True` is the paper's "w/o L_prior" ablation (after HMR): the network regresses the 69/72 pose
parameters themselves (as offsets from the class mean) instead of coefficients in the embedding space.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from trainer.prior import PriorTables
from trainer.resnet import make_resnet

__all__ = ["MotionEmbeddingNet", "Prediction", "normalize_images", "rot6d_to_rotmat"]

_MEAN, _STD = 0.5, 0.25
_HEAD_INIT_STD = 0.03  # ~ nn.Linear's default for 256-1024 inputs (1 / sqrt(3 fan_in))


def normalize_images(images: Tensor) -> Tensor:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float32 network input."""
    return (images.permute(0, 3, 1, 2).float() / 255.0 - _MEAN) / _STD


def rot6d_to_rotmat(x: Tensor) -> Tensor:
    """(..., 6) two 3-vectors -> (..., 3, 3) rotation by Gram-Schmidt (Zhou et al. 2019); columns = basis."""
    a1, a2 = x[..., :3], x[..., 3:]
    b1 = nn.functional.normalize(a1, dim=-1)
    b2 = nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


@dataclass(frozen=True)
class Prediction:
    """Network outputs for a batch of B crops. Angles radians, lengths metres, 2D in normalized crop units.

    logits (B, M); submotion (B,) the class used for decoding; alpha (B, K) (zeros beyond K_m; None for
    direct_pose); theta (B, D) decoded pose features; poses (B, 24, 3) full SMPL pose (root in the camera
    frame); betas (B, S); cam (B, 3) = (s, tx, ty); joints3d (B, 24, 3) pelvis-centred, camera frame;
    joints2d (B, 25, 2) BODY_25 projections.
    """

    logits: Tensor
    submotion: Tensor
    alpha: Tensor | None
    theta: Tensor
    poses: Tensor
    betas: Tensor
    cam: Tensor
    joints3d: Tensor
    joints2d: Tensor


class MotionEmbeddingNet(nn.Module):
    """tables: the prior; joint_model: a body model or its vertex subset (poses, betas -> joints, vertices);
    body25: (25, 24) joint weights of the BODY_25 keypoints; body25_vertex: (25,) row of `joint_model`'s
    vertices for surface keypoints, -1 for joint keypoints (see `trainer.training.build_model`)."""

    def __init__(self, tables: PriorTables, joint_model: nn.Module, body25, body25_vertex,
                 backbone: str = "resnet18", width: int = 64, hidden: int = 512, num_betas: int = 10,
                 direct_pose: bool = False):
        super().__init__()
        self.tables_identity = tables.identity
        self.direct_pose = bool(direct_pose)
        M, K, D = len(tables.classes), tables.max_components, tables.dim
        self.M, self.K, self.D = M, K, D
        self.num_betas = int(min(num_betas, joint_model.num_betas))
        self.register_buffer("means", torch.as_tensor(tables.means))
        self.register_buffer("components", torch.as_tensor(tables.components))
        self.register_buffer("mask", torch.as_tensor(tables.mask))
        self.register_buffer("body25", torch.as_tensor(body25, dtype=torch.float32))
        self.register_buffer("body25_vertex", torch.as_tensor(body25_vertex, dtype=torch.long))
        self.encoder = make_resnet(backbone, width)
        self.fc = nn.Sequential(nn.Linear(self.encoder.out_channels, hidden), nn.ReLU(inplace=True),
                                nn.Linear(hidden, hidden), nn.ReLU(inplace=True))
        self.cls_head = nn.Linear(hidden, M)
        self.pose_head = nn.Linear(hidden, D if direct_pose else M * K)
        self.root_head = nn.Linear(hidden, 6)
        self.betas_head = nn.Linear(hidden, self.num_betas)
        self.cam_head = nn.Linear(hidden, 3)
        for head in (self.pose_head, self.root_head, self.betas_head, self.cam_head):
            # Biases give the mean pose, identity root, unit scale. The weights' scale matters: at std 1e-3
            # (30x below the classifier's default init) the encoder got almost no gradient from these heads
            # and every run sat on a plateau at the untrained level for a seed-dependent 150-600 steps (README,
            # trainer "Measured"); at this scale the untrained net's MPJPE moves by ~1 mm.
            nn.init.normal_(head.weight, std=_HEAD_INIT_STD)
            nn.init.zeros_(head.bias)
        with torch.no_grad():
            self.root_head.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        self.joint_model = joint_model
        self.amp = False  # bfloat16 autocast of the encoder on CUDA (the trainer turns it on there)

    def decode(self, alpha: Tensor, m: Tensor) -> Tensor:
        """theta (B, D) = alpha (B, K) @ B^m + a^m, alpha masked to the class's K_m (Eq. 2)."""
        alpha = alpha * self.mask[m]
        return torch.einsum("bk,bkd->bd", alpha, self.components[m]) + self.means[m]

    def features(self, x: Tensor) -> Tensor:
        return self.fc(self.encoder(x))

    def forward(self, x: Tensor, submotion: Tensor | None = None) -> Prediction:
        """x: (B, 3, H, W) from `normalize_images`; submotion: (B,) long class per crop, -1 or None = predicted."""
        amp = self.amp and x.device.type == "cuda"
        with torch.autocast(device_type=x.device.type, dtype=torch.bfloat16, enabled=amp):
            h = self.features(x)
            logits = self.cls_head(h)
        m = logits.argmax(-1)
        if submotion is not None:
            m = torch.where(submotion >= 0, submotion, m)
        return self.heads(h.float(), logits.float(), m)

    def heads(self, h: Tensor, logits: Tensor, m: Tensor) -> Prediction:
        """Everything after the features, in float32 (the body model and the losses need it)."""
        import roma

        B = h.shape[0]
        raw = self.pose_head(h)
        if self.direct_pose:
            alpha, theta = None, raw + self.means[m]
        else:
            alpha = raw.view(B, self.M, self.K)[torch.arange(B, device=h.device), m] * self.mask[m]
            theta = self.decode(alpha, m)
        root_R = rot6d_to_rotmat(self.root_head(h))
        if self.D == 72:  # the space models the root too: the head rotates it into the camera frame
            root_R = root_R @ roma.rotvec_to_rotmat(theta[:, :3])
            body = theta[:, 3:]
        else:
            body = theta
        poses = torch.cat([roma.rotmat_to_rotvec(root_R), body], dim=1).view(B, 24, 3)
        betas = self.betas_head(h)
        cam = self.cam_head(h)
        cam = torch.cat([torch.exp(cam[:, :1]), cam[:, 1:]], dim=1)
        body = self.joint_model(poses, betas)
        pelvis = body.joints[:, :1]
        joints = body.joints - pelvis
        j25 = torch.einsum("ij,bjk->bik", self.body25, joints)
        on_surface = (self.body25_vertex >= 0)[None, :, None]
        j25 = torch.where(on_surface, (body.vertices - pelvis)[:, self.body25_vertex.clamp_min(0)], j25)
        joints2d = cam[:, None, :1] * torch.stack([j25[..., 0], -j25[..., 1]], -1) + cam[:, None, 1:]
        return Prediction(logits=logits, submotion=m, alpha=alpha, theta=theta, poses=poses, betas=betas, cam=cam,
                          joints3d=joints, joints2d=joints2d)
