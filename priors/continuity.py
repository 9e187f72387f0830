"""The priors' continuity fix before PCA and the quaternion mean it is made against.

Rotvecs are (..., J, 3) in SMPL joint order; the conventions (radians, XYZW quaternions) and the generic helpers
are `body.rotations`'. All functions are vectorized over any leading shape.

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

from body.rotations import TWO_PI, canonicalize_rotvecs, rotvec_to_unitquat, unitquat_to_rotvec


def accumulate_quat_scatter(rotvecs: np.ndarray) -> np.ndarray:
    """(N, J, 3) rotvecs -> (J, 4, 4) sum of q q^T over N, q XYZW (Markley's mean-rotation statistic; sign-free)."""
    q = rotvec_to_unitquat(rotvecs).transpose(1, 0, 2)  # (J, N, 4)
    return q.transpose(0, 2, 1) @ q


def mean_rotvec_from_scatter(scatter: np.ndarray) -> np.ndarray:
    """(J, 4, 4) summed q q^T (XYZW) -> (J, 3) canonical rotvec of each joint's mean rotation (top eigenvector)."""
    _, vecs = np.linalg.eigh(scatter)
    return unitquat_to_rotvec(vecs[..., :, -1])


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


__all__ = ["accumulate_quat_scatter", "mean_rotvec_from_scatter", "ContinuityCandidates", "make_continuous",
           "make_continuous_torch"]
