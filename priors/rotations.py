"""Axis-angle helpers for the priors: quaternion means, the continuity fix before PCA, mirroring, errors.

Conventions, stated once: rotvecs are axis * angle in radians, shape (..., J, 3), SMPL joint order; quaternions
are (w, x, y, z) here (internal only). All functions are vectorized over any leading shape.

Why a continuity fix: a rotation by angle t about axis u has a second rotvec with the same rotation,
u * (t - 2*pi) (norm 2*pi - t, opposite direction). Canonical rotvecs (norm <= pi) jump from u*pi to -u*pi
when a joint's angle crosses pi (a somersault's root, a wide shoulder), which a linear PCA sees as a huge
jump. Before PCA every rotvec is replaced by whichever of its two representatives is closer (Euclidean) to
the bin's reference rotation (the joint's quaternion mean, Markley's method), so rotations near the
reference stay continuous. With a reference of norm <= pi and canonical inputs, no other representative
(u * (t + 2*pi k)) can be closer, so two candidates suffice.
"""
from __future__ import annotations

import numpy as np

from body.arrays import SMPL_JOINT_NAMES

TWO_PI = 2.0 * np.pi


def canonicalize_rotvecs(rotvecs: np.ndarray) -> np.ndarray:
    """(..., 3) rotvecs -> the same rotations with norm in [0, pi] (float64)."""
    r = np.asarray(rotvecs, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    wrapped = np.mod(theta, TWO_PI)
    flip = wrapped > np.pi
    new_theta = np.where(flip, TWO_PI - wrapped, wrapped)
    sign = np.where(flip, -1.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(theta > 1e-12, r / np.where(theta > 1e-12, theta, 1.0) * new_theta * sign, r)
    return out


def rotvec_to_quat(rotvecs: np.ndarray) -> np.ndarray:
    """(..., 3) rotvecs (radians) -> (..., 4) unit quaternions (w, x, y, z), w >= 0 for norms <= pi."""
    r = np.asarray(rotvecs, dtype=np.float64)
    theta = np.sqrt(np.einsum("...i,...i->...", r, r))[..., None]
    small = theta < 1e-6
    # sin(t/2)/t, with its Taylor series where t -> 0 (0/0)
    scale = np.where(small, 0.5 - theta * theta / 48.0, np.sin(theta / 2.0) / np.where(small, 1.0, theta))
    return np.concatenate([np.cos(theta / 2.0), r * scale], axis=-1)


def quat_to_rotvec(quats: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z) -> (..., 3) canonical rotvecs (norm <= pi)."""
    q = np.asarray(quats, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    theta = 2.0 * np.arctan2(s, q[..., :1])
    with np.errstate(invalid="ignore", divide="ignore"):
        factor = np.where(s > 1e-12, theta / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * factor


def accumulate_quat_scatter(rotvecs: np.ndarray) -> np.ndarray:
    """(N, J, 3) rotvecs -> (J, 4, 4) sum of q q^T over N (Markley's mean-rotation statistic; sign-free)."""
    q = rotvec_to_quat(rotvecs)
    return np.einsum("nji,njk->jik", q, q)


def mean_rotvec_from_scatter(scatter: np.ndarray) -> np.ndarray:
    """(J, 4, 4) summed q q^T -> (J, 3) canonical rotvec of each joint's mean rotation (top eigenvector)."""
    _, vecs = np.linalg.eigh(scatter)
    return quat_to_rotvec(vecs[..., :, -1])


class ContinuityCandidates:
    """Both representatives of every rotation of a batch, computed once and reused for several references.

    rotvecs: (..., J, 3) any norms. `choose(reference)` returns what `make_continuous(rotvecs, reference)` does.
    """

    def __init__(self, rotvecs: np.ndarray):
        r = canonicalize_rotvecs(rotvecs)
        theta = np.sqrt(np.einsum("...i,...i->...", r, r))[..., None]
        self.r = r
        self.alt = r - TWO_PI * r / np.where(theta > 1e-9, theta, 1.0)
        self.movable = theta[..., 0] > 1e-9
        # |alt - ref|^2 - |r - ref|^2 = (|alt|^2 - |r|^2) - 2 (alt - r) . ref
        self._dnorm = np.einsum("...i,...i->...", self.alt, self.alt) - theta[..., 0] ** 2

    def choose(self, reference: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Continuous rotvecs for `reference`; `rows` (bool or index over the first axis) selects a subset."""
        ref = np.asarray(reference, dtype=np.float64)
        r, alt, mov, dn = self.r, self.alt, self.movable, self._dnorm
        if rows is not None:
            r, alt, mov, dn = r[rows], alt[rows], mov[rows], dn[rows]
        use_alt = mov & (dn - 2.0 * np.einsum("...ji,ji->...j", alt - r, ref) < 0)
        return np.where(use_alt[..., None], alt, r)


def make_continuous(rotvecs: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Choose per joint the representative of each rotation closest to `reference`.

    rotvecs: (..., J, 3) radians, any norms; reference: (J, 3) radians, norm <= pi. Returns float64 (..., J, 3)
    describing the same rotations (see the module docstring).
    """
    return ContinuityCandidates(rotvecs).choose(reference)


def make_continuous_torch(rotvecs, reference):
    """Torch version of `make_continuous` (keeps autograd; any device/dtype). rotvecs (..., J, 3)."""
    import torch

    ref = torch.as_tensor(reference, dtype=rotvecs.dtype, device=rotvecs.device)
    theta = torch.linalg.norm(rotvecs, dim=-1, keepdim=True)
    safe = torch.clamp(theta, min=1e-9)
    unit = rotvecs / safe
    wrapped = torch.remainder(theta, TWO_PI)
    flip = wrapped > np.pi
    canon = torch.where(flip, -unit * (TWO_PI - wrapped), unit * wrapped)
    canon = torch.where(theta > 1e-9, canon, rotvecs)
    alt = canon - TWO_PI * unit * torch.where(flip, -1.0, 1.0).to(rotvecs.dtype)
    closer = ((alt - ref) ** 2).sum(-1, keepdim=True) < ((canon - ref) ** 2).sum(-1, keepdim=True)
    return torch.where(closer & (theta > 1e-9), alt, canon)


def geodesic_angle(rotvecs_a: np.ndarray, rotvecs_b: np.ndarray) -> np.ndarray:
    """(..., 3), (..., 3) rotvecs -> (...,) angle of the relative rotation, radians in [0, pi]."""
    return quat_angle(rotvec_to_quat(rotvecs_a), rotvec_to_quat(rotvecs_b))


def quat_angle(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """(..., 4), (..., 4) unit quaternions (w, x, y, z) -> (...,) angle of qa^-1 qb, radians in [0, pi].

    2 arccos|<qa, qb>|: in float64 it resolves angles down to ~3e-8 rad, ample for errors in degrees, and
    costs a quarter of the relative-quaternion form.
    """
    dot = np.abs(np.einsum("...i,...i->...", qa, qb))
    return 2.0 * np.arccos(np.minimum(dot, 1.0))


def mirror_permutation(joint_names: tuple[str, ...] = SMPL_JOINT_NAMES) -> np.ndarray:
    """(J,) int index: joint j of the mirrored pose comes from joint perm[j] (left_* <-> right_*)."""
    index = {n: i for i, n in enumerate(joint_names)}
    perm = []
    for name in joint_names:
        if name.startswith("left_"):
            other = "right_" + name[5:]
        elif name.startswith("right_"):
            other = "left_" + name[6:]
        else:
            other = name
        perm.append(index.get(other, index[name]))
    return np.asarray(perm, dtype=np.int64)


def mirror_poses(poses: np.ndarray, joint_names: tuple[str, ...] = SMPL_JOINT_NAMES) -> np.ndarray:
    """Mirror (..., J, 3) rotvec poses across the body's sagittal (YZ) plane, x -> -x.

    Left and right joints swap, and each rotvec (x, y, z) becomes (x, -y, -z): the reflection M = diag(-1, 1, 1)
    maps a rotation R to M R M, whose axis is det(M) * M u = (u_x, -u_y, -u_z). Applying it twice is the identity.
    """
    p = np.asarray(poses)
    out = p[..., mirror_permutation(joint_names), :].copy()
    out[..., 1:] *= -1.0
    return out


__all__ = [
    "canonicalize_rotvecs",
    "rotvec_to_quat",
    "quat_to_rotvec",
    "accumulate_quat_scatter",
    "mean_rotvec_from_scatter",
    "ContinuityCandidates",
    "make_continuous",
    "make_continuous_torch",
    "geodesic_angle",
    "quat_angle",
    "mirror_permutation",
    "mirror_poses",
]
