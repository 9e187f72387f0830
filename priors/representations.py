"""Feature vectors an embedding space is built on, from (N, 24, 3) SMPL poses.

- `smpl_body` (69-D): axis-angle of joints 1..23, radians, root excluded (SportsCap's and SMES's vector).
- `smpl_full` (72-D): axis-angle of joints 0..23, radians (joint 0 = global orientation).
- `joints3d` (72-D): 24 joint positions in metres, relative to the pelvis and in the pelvis's frame (the
  global orientation is removed, so a somersault's rotation does not dominate the space), posed on the
  body model's rest shape (betas = 0) so the space models pose, not body size.
- `joints2d` (48-D): orthographic projections (x, y) of the `joints3d` pose seen from `views` virtual
  cameras (yaw angles about +Y, degrees), each centred on its 2D centroid and divided by its RMS radius,
  so translation and scale (unknown camera distance) are removed. Every view is one sample.
Rotation features are made continuous against a reference (see `priors.continuity`) before PCA.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from body.arrays import SMPL_JOINT_NAMES, SMPLArrays
from body.kinematics import BodyShape, chain_transforms
from body.rotations import rotvec_geodesic_angle, rotvec_to_rotmat
from core.errors import UserInputError
from priors.continuity import make_continuous
from priors.errors import PriorError

DEFAULT_VIEWS = (0.0, 90.0, 180.0, 270.0)


@dataclass(frozen=True)
class Representation:
    name: str
    dim: int
    units: str
    joint_names: tuple[str, ...]  # joints whose values make up the vector, in order
    is_rotation: bool

    @property
    def joint_slice(self) -> slice:
        """Which of the 24 SMPL joints the vector holds (rotation representations)."""
        return slice(1, 24) if self.name == "smpl_body" else slice(0, 24)


REPRESENTATIONS: dict[str, Representation] = {
    "smpl_body": Representation("smpl_body", 69, "rad", SMPL_JOINT_NAMES[1:], True),
    "smpl_full": Representation("smpl_full", 72, "rad", SMPL_JOINT_NAMES, True),
    "joints3d": Representation("joints3d", 72, "m", SMPL_JOINT_NAMES, False),
    "joints2d": Representation("joints2d", 48, "normalized", SMPL_JOINT_NAMES, False),
}


def get_representation(name: str) -> Representation:
    try:
        return REPRESENTATIONS[name]
    except KeyError:
        raise UserInputError(f"unknown representation '{name}' (choose from {', '.join(REPRESENTATIONS)})")


class JointModel:
    """The 24 body joints of a model, posed without vertices: a thin view of `body.kinematics`.

    rest: (24, 3) metres, the shaped rest joints (betas padded or cut to the model's); parents: (24,) ints.
    """

    def __init__(self, arrays: SMPLArrays, betas: np.ndarray | None = None):
        shape = BodyShape.from_model(arrays)
        b = np.zeros(shape.num_betas)
        if betas is not None and np.size(betas):
            n = min(shape.num_betas, np.size(betas))
            b[:n] = np.asarray(betas, dtype=np.float64).reshape(-1)[:n]
        self.rest = np.asarray(shape.rest_joints(b), dtype=np.float64)[:24]
        self.parents = np.asarray(arrays.parents[:24], dtype=np.int64)
        self.model_id = arrays.model_id
        self.digest = arrays.digest

    def joints(self, poses: np.ndarray) -> np.ndarray:
        """(N, 24, 3) rotvec poses -> (N, 24, 3) joints, metres, pelvis exactly at 0, global orientation removed."""
        R = rotvec_to_rotmat(poses)
        R[:, 0] = np.eye(3)
        return chain_transforms(R, self.parents, self.rest - self.rest[0])[1]


def project_views(joints: np.ndarray, views: tuple[float, ...] = DEFAULT_VIEWS) -> np.ndarray:
    """(N, J, 3) joints -> (N * V, J * 2) normalized orthographic 2D poses (see the module docstring)."""
    out = []
    for yaw in views:
        a = np.deg2rad(yaw)
        c, s = np.cos(a), np.sin(a)
        x = c * joints[..., 0] + s * joints[..., 2]   # rotate the camera about +Y, drop depth
        xy = np.stack([x, joints[..., 1]], axis=-1)
        xy = xy - xy.mean(axis=1, keepdims=True)
        rms = np.sqrt(np.mean(np.sum(xy ** 2, axis=-1), axis=1))
        out.append(xy / np.maximum(rms, 1e-9)[:, None, None])
    res = np.stack(out, axis=1)  # (N, V, J, 2)
    return res.reshape(-1, joints.shape[1] * 2)


def poses_to_features(poses: np.ndarray, rep: Representation, *, reference: np.ndarray | None = None,
                      joint_model: JointModel | None = None,
                      views: tuple[float, ...] = DEFAULT_VIEWS) -> np.ndarray:
    """(N, 24, 3) radians -> (N, D) features (N * V rows for joints2d). reference: (J_rep, 3) continuity anchor."""
    p = np.asarray(poses, dtype=np.float64)
    if rep.is_rotation:
        r = p[:, rep.joint_slice]
        if reference is not None:
            r = make_continuous(r, reference)
        return r.reshape(p.shape[0], -1)
    if joint_model is None:
        raise PriorError(f"representation {rep.name} needs a body model to pose joints",
                         hint="pass --body-model (default: the built-in model)")
    j = joint_model.joints(p)
    if rep.name == "joints3d":
        return j.reshape(p.shape[0], -1)
    return project_views(j, views)


def features_to_rotvecs(features: np.ndarray, rep: Representation) -> np.ndarray:
    """(N, D) rotation features -> (N, 24, 3) poses (root zero for smpl_body)."""
    N = features.shape[0]
    out = np.zeros((N, 24, 3))
    out[:, rep.joint_slice] = features.reshape(N, -1, 3)
    return out


def reconstruction_error(original: np.ndarray, recon: np.ndarray, rep: Representation) -> float:
    """Mean per-joint error between (N, D) feature rows: degrees (geodesic angle) for rotations, mm for
    joints3d, normalized units for joints2d."""
    N = original.shape[0]
    if rep.is_rotation:
        ang = rotvec_geodesic_angle(original.reshape(N, -1, 3), recon.reshape(N, -1, 3))
        return float(np.degrees(ang).mean())
    c = 3 if rep.name == "joints3d" else 2
    d = np.linalg.norm(original.reshape(N, -1, c) - recon.reshape(N, -1, c), axis=-1)
    return float(d.mean() * (1000.0 if rep.name == "joints3d" else 1.0))


__all__ = [
    "DEFAULT_VIEWS",
    "Representation",
    "REPRESENTATIONS",
    "get_representation",
    "JointModel",
    "project_views",
    "poses_to_features",
    "features_to_rotvecs",
    "reconstruction_error",
]
