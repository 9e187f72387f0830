"""Linear blend skinning for SMPL-format body models, as pure batched torch functions.

Conventions, stated once: rotations are axis-angle `rotvec` (radians, axis * angle) in the parent joint's
frame; `(R - I)` pose features of joints 1..J-1 are flattened row-major per joint, as in SMPL; lengths are
metres; world frame is Y up, the body faces +Z at zero pose. Every function takes any float dtype and
device and returns tensors on the inputs' dtype/device; all are differentiable in every tensor input.

`lbs()` chains the numbered steps below; the steps are public so that the fitter can reuse them (for
example `forward_kinematics` alone gives the per-joint world rotations and positions).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

__all__ = [
    "LBSOutput",
    "blend_shapes",
    "forward_kinematics",
    "lbs",
    "pose_blend_shapes",
    "pose_features",
    "regress_joints",
    "rest_joints",
    "rotvec_to_rotmat",
    "skin_vertices",
    "world_transforms",
]

# Below this squared angle (rad^2) the Rodrigues coefficients use their Taylor series: sin(t)/t and
# (1 - cos t)/t^2 lose relative precision as t -> 0 and their autograd through sqrt(t^2) is NaN at 0.
_SMALL_ANGLE_SQ = 1e-4


@dataclass(frozen=True)
class LBSOutput:
    """Result of `lbs`. B batch, V vertices, J joints.

    vertices:   (B, V, 3) posed vertices, metres, world frame.
    joints:     (B, J, 3) posed joint positions, metres, world frame (trans included).
    transforms: (B, J, 4, 4) world transform of each joint: [world rotation | posed joint position].
    """

    vertices: Tensor
    joints: Tensor
    transforms: Tensor


def rotvec_to_rotmat(rotvec: Tensor) -> Tensor:
    """Rodrigues' formula. rotvec: (..., 3) axis * angle, radians -> rotation matrices (..., 3, 3).

    R = I + a K + b K^2 with K = [rotvec]_x, a = sin(t)/t, b = (1 - cos t)/t^2 = 2 sin^2(t/2)/t^2.
    Both coefficients are even in t, so they are computed from t^2 = |rotvec|^2 (smooth everywhere) with a
    Taylor branch near zero; the other branch sees a clamped angle so that no NaN leaks into gradients.
    """
    x, y, z = rotvec.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*rotvec.shape[:-1], 3, 3)
    t2 = (rotvec * rotvec).sum(-1)
    small = t2 < _SMALL_ANGLE_SQ
    t = torch.sqrt(torch.where(small, torch.full_like(t2, _SMALL_ANGLE_SQ), t2))
    a = torch.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, torch.sin(t) / t)
    half_sinc = torch.sin(0.5 * t) / t
    b = torch.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * half_sinc * half_sinc)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def blend_shapes(betas: Tensor, shapedirs: Tensor) -> Tensor:
    """Linear shape offsets. betas: (B, S'), S' <= S; shapedirs: (N, 3, S) metres per unit -> (B, N, 3) metres.

    Extra model directions beyond S' are treated as zero coefficients (SMPL files often carry more betas
    than a fit uses).
    """
    return torch.einsum("bs,nks->bnk", betas, shapedirs[..., : betas.shape[-1]])


def regress_joints(J_regressor: Tensor, vertices: Tensor) -> Tensor:
    """Joint positions from vertices. J_regressor: (J, V); vertices: (B, V, 3) -> (B, J, 3).

    Also maps shape directions: regress_joints(J_regressor, shapedirs.permute(2, 0, 1)) gives the joints'
    own shape directions (S, J, 3), which `rest_joints` uses so that the rest joints never touch all V.
    """
    return torch.einsum("jv,bvk->bjk", J_regressor, vertices)


def rest_joints(betas: Tensor, joint_template: Tensor, joint_shapedirs: Tensor) -> Tensor:
    """Rest (zero-pose) joints for shapes. joint_template: (J, 3) = J_regressor @ v_template;
    joint_shapedirs: (J, 3, S) = J_regressor @ shapedirs; betas: (B, S') -> (B, J, 3) metres.

    Identical to regressing the shaped vertices because the regressor is linear.
    """
    return joint_template + blend_shapes(betas, joint_shapedirs)


def pose_features(rotmats: Tensor) -> Tensor:
    """SMPL pose-corrective features. rotmats: (B, J, 3, 3) local rotations -> (B, 9 * (J - 1)).

    (R_j - I) for joints 1..J-1 (the root's global orientation does not deform the body), row-major.
    """
    eye = torch.eye(3, dtype=rotmats.dtype, device=rotmats.device)
    return (rotmats[:, 1:] - eye).flatten(1)


def pose_blend_shapes(rotmats: Tensor, posedirs: Tensor) -> Tensor:
    """Pose-corrective offsets. rotmats: (B, J, 3, 3); posedirs: (N, 3, 9 * (J - 1)) -> (B, N, 3) metres."""
    return torch.einsum("bp,nkp->bnk", pose_features(rotmats), posedirs)


def forward_kinematics(rotmats: Tensor, joints: Tensor, parents: Sequence[int]) -> tuple[Tensor, Tensor]:
    """Chain local rotations down the tree.

    rotmats: (B, J, 3, 3) local rotations (joint 0: global orientation); joints: (B, J, 3) rest joints,
    metres; parents: J ints, -1 for the root, parents before children.
    Returns (world_rotmats (B, J, 3, 3), world_joints (B, J, 3) metres, before any global translation):
    world_R[j] = world_R[p] R[j]; world_t[j] = world_R[p] (joint[j] - joint[p]) + world_t[p].
    """
    parents = [int(p) for p in parents]
    world_R = [rotmats[:, 0]]
    world_t = [joints[:, 0]]
    for j in range(1, len(parents)):
        p = parents[j]
        bone = joints[:, j] - joints[:, p]                                       # (B, 3) rest bone vector
        world_R.append(world_R[p] @ rotmats[:, j])
        world_t.append(world_t[p] + (world_R[p] @ bone[..., None])[..., 0])
    return torch.stack(world_R, dim=1), torch.stack(world_t, dim=1)


def world_transforms(world_rotmats: Tensor, world_joints: Tensor) -> Tensor:
    """Pack (B, J, 3, 3) rotations and (B, J, 3) positions into homogeneous transforms (B, J, 4, 4)."""
    B, J = world_joints.shape[:2]
    top = torch.cat([world_rotmats, world_joints[..., None]], dim=-1)
    bottom = torch.zeros(B, J, 1, 4, dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def skin_vertices(weights: Tensor, world_rotmats: Tensor, world_joints: Tensor, rest: Tensor,
                  vertices: Tensor) -> Tensor:
    """Blend the joints' rigid motions. weights: (N, J); world_rotmats (B, J, 3, 3); world_joints (B, J, 3);
    rest: (B, J, 3) rest joints; vertices: (B, N, 3) rest-pose (shaped + pose-corrected) -> (B, N, 3).

    Joint j moves a rest point x to world_R[j] (x - rest[j]) + world_t[j]; vertices blend these affinely.
    """
    offset = world_joints - (world_rotmats @ rest[..., None])[..., 0]           # (B, J, 3)
    # Columns of R first (R^T flattened), so that blended column k multiplies coordinate k below.
    A = torch.cat([world_rotmats.transpose(-1, -2).flatten(2), offset], dim=-1)  # (B, J, 12)
    T = torch.einsum("nj,bjc->bnc", weights, A)                                  # (B, N, 12)
    # R v + o as three fused multiply-adds on (B, N, 3): no (B, N, 3, 3) temporary.
    out = torch.addcmul(T[..., 9:], T[..., 0:3], vertices[..., 0:1])
    out = torch.addcmul(out, T[..., 3:6], vertices[..., 1:2])
    return torch.addcmul(out, T[..., 6:9], vertices[..., 2:3])


def lbs(poses: Tensor, betas: Tensor, trans: Tensor, v_template: Tensor, shapedirs: Tensor,
        posedirs: Tensor | None, joint_template: Tensor, joint_shapedirs: Tensor, weights: Tensor,
        parents: Sequence[int]) -> LBSOutput:
    """Evaluate an SMPL-format model (or a subset of its vertices: pass their rows only).

    poses: (B, J, 3) rotvec, radians; betas: (B, S') shape coefficients, S' <= S; trans: (B, 3) metres.
    v_template: (N, 3) metres; shapedirs: (N, 3, S); posedirs: (N, 3, 9 * (J - 1)) or None;
    joint_template: (J, 3) and joint_shapedirs: (J, 3, S), the regressor applied to v_template / shapedirs;
    weights: (N, J); parents: J ints.
    """
    # 1. Shape: add the linear shape offsets to the template.
    v_shaped = v_template + blend_shapes(betas, shapedirs)                       # (B, N, 3)
    # 2. Rest joints for this shape (J_regressor @ v_shaped, precomputed through linearity).
    joints = rest_joints(betas, joint_template, joint_shapedirs)                 # (B, J, 3)
    # 3. Local rotations.
    rotmats = rotvec_to_rotmat(poses)                                            # (B, J, 3, 3)
    # 4. Pose correctives, when the model has them.
    v_posed = v_shaped if posedirs is None else v_shaped + pose_blend_shapes(rotmats, posedirs)
    # 5. Forward kinematics.
    world_R, world_t = forward_kinematics(rotmats, joints, parents)             # (B,J,3,3), (B,J,3)
    # 6. Skinning.
    verts = skin_vertices(weights, world_R, world_t, joints, v_posed)           # (B, N, 3)
    # 7. Global translation.
    world_t = world_t + trans[:, None]
    return LBSOutput(vertices=verts + trans[:, None], joints=world_t,
                     transforms=world_transforms(world_R, world_t))
