"""Mirroring across the body's sagittal plane (x -> -x; SMPL: +X is the body's left), the one home for every stage.

A name's twin swaps its side: `left_*` <-> `right_*` (SMPL joints) and `L<Upper>` <-> `R<Upper>` (BODY_25
keypoints, marker labels). A rotation R mirrors to M R M with M = diag(-1, 1, 1), whose rotvec is
(x, -y, -z). Everything here is exact (index moves and sign flips) and keeps the input's dtype; numpy arrays
and torch tensors alike.
"""
from __future__ import annotations

import numpy as np

from body.arrays import SMPL_JOINT_NAMES

__all__ = ["SMPL_MIRROR", "mirror_joint_name", "mirror_permutation", "mirror_rotvecs", "reflect_rotvecs"]


def mirror_joint_name(name: str) -> str:
    """The other side's name (`left_hip` -> `right_hip`, `LShoulder` -> `RShoulder`); central names unchanged."""
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    if len(name) > 1 and name[0] in "LR" and name[1].isupper():
        return ("R" if name[0] == "L" else "L") + name[1:]
    return name


def mirror_permutation(names: tuple[str, ...] = SMPL_JOINT_NAMES) -> np.ndarray:
    """(J,) int64: entry j of the mirrored data comes from entry perm[j]; a name whose twin is absent stays put."""
    index = {n: i for i, n in enumerate(names)}
    return np.asarray([index.get(mirror_joint_name(n), i) for i, n in enumerate(names)], dtype=np.int64)


SMPL_MIRROR = mirror_permutation(SMPL_JOINT_NAMES)


def _signs(x):
    if hasattr(x, "new_tensor"):
        return x.new_tensor([1.0, -1.0, -1.0])
    return np.array([1, -1, -1], dtype=np.asarray(x).dtype)


def reflect_rotvecs(rotvecs):
    """(..., 3) rotvecs -> their mirror images (x, -y, -z), same joint order, same dtype."""
    return rotvecs * _signs(rotvecs)


def mirror_rotvecs(poses, names: tuple[str, ...] = SMPL_JOINT_NAMES):
    """Mirror (..., J, 3) rotvec poses: sides swap (by `names`) and each rotvec is reflected. Applying it twice is
    the identity; the result is a new array (input untouched), same dtype (numpy or torch)."""
    perm = SMPL_MIRROR if names is SMPL_JOINT_NAMES else mirror_permutation(names)
    if hasattr(poses, "new_tensor"):
        import torch

        perm = torch.as_tensor(perm, device=poses.device)
    else:
        poses = np.asarray(poses)
    return reflect_rotvecs(poses[..., perm, :])
