"""Batched numpy rotation helpers (float64), used by the fitter. Radians; rotvec = axis * angle; any leading shape."""
from __future__ import annotations

import numpy as np

__all__ = ["rotvec_to_rotmat", "rotmat_to_rotvec", "right_jacobian_inv", "interpolate_rotmats"]


def rotvec_to_rotmat(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 3, 3) rotation matrices (Rodrigues, Taylor-safe near 0)."""
    v = np.asarray(rotvec, dtype=np.float64)
    th2 = np.einsum("...i,...i->...", v, v)
    th = np.sqrt(th2)
    small = th < 1e-6
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 0] = -z, y, z
    K[..., 1, 2], K[..., 2, 0], K[..., 2, 1] = -x, -y, x
    K2 = K @ K
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * K2


def rotmat_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle with angle in [0, pi].

    Fast path from the trace and the skew part; angles within 0.1 rad of pi (where the skew part vanishes)
    go through the quaternion (Shepperd) path.
    """
    R = np.asarray(R, dtype=np.float64)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    c = np.clip((tr - 1.0) * 0.5, -1.0, 1.0)
    ang = np.arccos(c)
    v = 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    sn = np.sin(ang)
    small = ang < 1e-4
    scale = np.where(small, 1.0 + ang * ang / 6.0, ang / np.where(small, 1.0, sn))
    out = v * scale[..., None]
    near_pi = ang > np.pi - 0.1
    if np.any(near_pi):
        out[near_pi] = _rotmat_to_rotvec_quat(R[near_pi])
    return out


def _rotmat_to_rotvec_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) via a unit quaternion (stable at every angle)."""
    R = np.asarray(R, dtype=np.float64)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    # Shepperd: pick the largest of w, x, y, z to divide by (stable at every angle).
    diag = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = np.argmax(diag, axis=1)
    q = np.empty((R.shape[0], 4))
    for case in range(4):
        sel = k == case
        if not np.any(sel):
            continue
        r = R[sel]
        if case == 0:
            s = 2.0 * np.sqrt(np.maximum(1.0 + tr[sel], 1e-300))
            q[sel] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                               (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
        else:
            i = case - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, l, l], 1e-300))
            qq = np.empty((r.shape[0], 4))
            qq[:, 0] = (r[:, l, j] - r[:, j, l]) / s
            qq[:, 1 + i] = 0.25 * s
            qq[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / s
            qq[:, 1 + l] = (r[:, l, i] + r[:, i, l]) / s
            q[sel] = qq
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)          # w >= 0: angle in [0, pi]
    n = np.linalg.norm(q[:, 1:], axis=1)
    ang = 2.0 * np.arctan2(n, q[:, 0])
    scale = np.where(n < 1e-12, 2.0, ang / np.where(n < 1e-12, 1.0, n))
    return (q[:, 1:] * scale[:, None]).reshape(shape + (3,))


def right_jacobian_inv(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3): d log(R exp(d)) / d d at d = 0, i.e. how a local increment moves the rotvec."""
    v = np.asarray(rotvec, dtype=np.float64)
    th2 = np.einsum("...i,...i->...", v, v)
    th = np.sqrt(th2)
    small = th < 1e-4
    safe = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                 1.0 / (safe * safe) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(np.where(small, 1.0, safe))))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 0] = -z, y, z
    K[..., 1, 2], K[..., 2, 0], K[..., 2, 1] = -x, -y, x
    return np.eye(3) + 0.5 * K + c[..., None, None] * (K @ K)


def interpolate_rotmats(Ra: np.ndarray, Rb: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Geodesic interpolation Ra exp(t log(Ra^T Rb)); Ra, Rb (..., 3, 3), t broadcast to (...)."""
    rel = rotmat_to_rotvec(np.swapaxes(Ra, -1, -2) @ Rb)
    t = np.asarray(t, dtype=np.float64)
    return Ra @ rotvec_to_rotmat(rel * t[..., None])
