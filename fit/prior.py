"""Pose prior without licensed data: soft joint limits plus a per-joint Gaussian on axis-angle.

The default is hand-set (zero mean, per-joint spreads, hinge limits for knees and elbows in SMPL's axes:
knee flexion is +x, left elbow flexion -y, right elbow +y). `fit_pose_prior` replaces the Gaussian by one
estimated from the project's own fits (any (N, J, 3) poses); the priors/ embedding spaces can replace it later.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import UserInputError

__all__ = ["PosePrior", "default_pose_prior", "fit_pose_prior"]

# Per-joint spread (radians) of the default Gaussian, SMPL order (root unused: global orientation is free).
_DEFAULT_SIGMA = np.array([
    np.inf, 0.8, 0.8, 0.35, 1.0, 1.0, 0.3, 0.5, 0.5, 0.3, 0.3, 0.3,
    0.4, 0.3, 0.3, 0.5, 0.8, 0.8, 1.0, 1.0, 0.6, 0.6, 0.3, 0.3,
])


@dataclass(frozen=True, eq=False)
class PosePrior:
    """mean: (J, 3) rad; precision: (J, 3, 3) 1/rad^2 (zero for the root); lo/hi: (J, 3) rad soft limits (+-inf = none)."""

    mean: np.ndarray
    precision: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    name: str = "default"

    @property
    def num_joints(self) -> int:
        return int(self.mean.shape[0])

    def limit_violation(self, theta: np.ndarray) -> np.ndarray:
        """(..., J, 3) rad, signed: how far each rotation-vector component of `theta` (..., J, 3) lies above
        `hi` (+) or below `lo` (-); 0 inside the limits."""
        return np.maximum(theta - self.hi, 0.0) + np.minimum(theta - self.lo, 0.0)


def _default_limits(J: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.full((J, 3), -np.inf)
    hi = np.full((J, 3), np.inf)
    if J >= 22:
        for knee in (4, 5):
            lo[knee, 0], hi[knee, 0] = -0.3, 2.8
        lo[18, 1], hi[18, 1] = -2.9, 0.4     # left elbow
        lo[19, 1], hi[19, 1] = -0.4, 2.9     # right elbow
    return lo, hi


def default_pose_prior(num_joints: int = 24) -> PosePrior:
    """The built-in prior for a J-joint model (SMPL spreads for the first 24 joints, 0.5 rad beyond)."""
    sigma = np.full(num_joints, 0.5)
    n = min(num_joints, 24)
    sigma[:n] = _DEFAULT_SIGMA[:n]
    prec = np.eye(3)[None] / (sigma[:, None, None] ** 2)
    prec[0] = 0.0
    lo, hi = _default_limits(num_joints)
    return PosePrior(np.zeros((num_joints, 3)), prec, lo, hi, "default")


def fit_pose_prior(poses: np.ndarray, *, min_sigma: float = 0.05, name: str = "fitted") -> PosePrior:
    """A per-joint Gaussian from poses (N, J, 3) rad (NaN rows ignored), keeping the default limits."""
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 3 or P.shape[2] != 3:
        raise UserInputError(f"poses must have shape (N, J, 3), got {P.shape}")
    P = P[np.all(np.isfinite(P), axis=(1, 2))]
    if len(P) < 10:
        raise UserInputError(f"need at least 10 finite poses to fit a pose prior, got {len(P)}")
    J = P.shape[1]
    mean = P.mean(axis=0)
    d = P - mean
    cov = np.einsum("nji,njk->jik", d, d) / (len(P) - 1) + (min_sigma ** 2) * np.eye(3)
    prec = np.linalg.inv(cov)
    prec[0] = 0.0
    mean[0] = 0.0
    lo, hi = _default_limits(J)
    return PosePrior(mean, prec, lo, hi, name)
