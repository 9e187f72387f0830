"""Batched numpy rotations, the one numpy home for every stage (the torch twin of `rotvec_to_rotmat` is `body.lbs`).

Conventions, stated once: radians; rotvec = axis * angle; rotation matrices act on column vectors; unit quaternions
are **XYZW** (scalar last, as scipy's `Rotation.as_quat()` and roma). Any leading shape; float64 out. Names follow
roma (`<from>_to_<to>`).
"""
from __future__ import annotations

import numpy as np

__all__ = ["rotvec_to_rotmat", "rotmat_to_rotvec", "rotmat_to_unitquat", "rotvec_to_unitquat", "unitquat_to_rotvec",
           "unitquat_angle", "rotvec_geodesic_angle", "canonicalize_rotvecs", "right_jacobian_inv",
           "interpolate_rotmats", "skew"]

TWO_PI = 2.0 * np.pi


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) float64 -> (..., 3, 3): the cross-product matrix [v]x (skew(v) @ u == cross(v, u))."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 0] = -z, y, z
    K[..., 1, 2], K[..., 2, 0], K[..., 2, 1] = -x, -y, x
    return K


def rotvec_to_rotmat(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 3, 3) rotation matrices (Rodrigues, Taylor-safe near 0)."""
    v = np.asarray(rotvec, dtype=np.float64)
    th2 = np.einsum("...i,...i->...", v, v)
    th = np.sqrt(th2)
    small = th < 1e-6
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = skew(v)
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
        out[near_pi] = _unitquat_to_rotvec_unchecked(rotmat_to_unitquat(R[near_pi]))
    return out


def rotmat_to_unitquat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions XYZW with w >= 0 (Shepperd, stable at every angle)."""
    R = np.asarray(R, dtype=np.float64)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    # Shepperd: pick the largest of w, x, y, z to divide by.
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
            q[sel] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                               (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s], axis=1)
        else:
            i = case - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, l, l], 1e-300))
            qq = np.empty((r.shape[0], 4))
            qq[:, 3] = (r[:, l, j] - r[:, j, l]) / s
            qq[:, i] = 0.25 * s
            qq[:, j] = (r[:, j, i] + r[:, i, j]) / s
            qq[:, l] = (r[:, l, i] + r[:, i, l]) / s
            q[sel] = qq
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)          # w >= 0: angle in [0, pi]
    return q.reshape(shape + (4,))


def _unitquat_to_rotvec_unchecked(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit XYZW quaternions with w >= 0 -> (..., 3) rotvecs (the fitter's near-pi path, no renormalising)."""
    n = np.linalg.norm(q[..., :3], axis=-1)
    ang = 2.0 * np.arctan2(n, q[..., 3])
    scale = np.where(n < 1e-12, 2.0, ang / np.where(n < 1e-12, 1.0, n))
    return q[..., :3] * scale[..., None]


def rotvec_to_unitquat(rotvecs: np.ndarray) -> np.ndarray:
    """(..., 3) rotvecs -> (..., 4) unit quaternions XYZW; w >= 0 for norms <= pi (Taylor-safe near 0)."""
    r = np.asarray(rotvecs, dtype=np.float64)
    theta = np.sqrt(np.einsum("...i,...i->...", r, r))[..., None]
    small = theta < 1e-6
    # sin(t/2)/t, with its Taylor series where t -> 0 (0/0)
    scale = np.where(small, 0.5 - theta * theta / 48.0, np.sin(theta / 2.0) / np.where(small, 1.0, theta))
    return np.concatenate([r * scale, np.cos(theta / 2.0)], axis=-1)


def unitquat_to_rotvec(quats: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions XYZW (normalised here, either sign) -> (..., 3) canonical rotvecs (norm <= pi)."""
    q = np.asarray(quats, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., 3:] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    theta = 2.0 * np.arctan2(s, q[..., 3:])
    with np.errstate(invalid="ignore", divide="ignore"):
        factor = np.where(s > 1e-12, theta / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * factor


def unitquat_angle(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """(..., 4), (..., 4) unit quaternions -> (...,) angle of qa^-1 qb, radians in [0, pi] (order-free).

    2 arccos|<qa, qb>|: in float64 it resolves angles down to ~3e-8 rad, ample for errors in degrees, and
    costs a quarter of the relative-quaternion form.
    """
    dot = np.abs(np.einsum("...i,...i->...", qa, qb))
    return 2.0 * np.arccos(np.minimum(dot, 1.0))


def rotvec_geodesic_angle(rotvecs_a: np.ndarray, rotvecs_b: np.ndarray) -> np.ndarray:
    """(..., 3), (..., 3) rotvecs -> (...,) angle of the relative rotation, radians in [0, pi]."""
    return unitquat_angle(rotvec_to_unitquat(rotvecs_a), rotvec_to_unitquat(rotvecs_b))


def canonicalize_rotvecs(rotvecs: np.ndarray) -> np.ndarray:
    """(..., 3) rotvecs of any norm -> the same rotations with norm in [0, pi] (float64)."""
    r = np.asarray(rotvecs, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    wrapped = np.mod(theta, TWO_PI)
    flip = wrapped > np.pi
    new_theta = np.where(flip, TWO_PI - wrapped, wrapped)
    sign = np.where(flip, -1.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(theta > 1e-12, r / np.where(theta > 1e-12, theta, 1.0) * new_theta * sign, r)
    return out


def right_jacobian_inv(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3): d log(R exp(d)) / d d at d = 0, i.e. how a local increment moves the rotvec."""
    v = np.asarray(rotvec, dtype=np.float64)
    th2 = np.einsum("...i,...i->...", v, v)
    th = np.sqrt(th2)
    small = th < 1e-4
    safe = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                 1.0 / (safe * safe) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(np.where(small, 1.0, safe))))
    K = skew(v)
    return np.eye(3) + 0.5 * K + c[..., None, None] * (K @ K)


def interpolate_rotmats(Ra: np.ndarray, Rb: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Geodesic interpolation Ra exp(t log(Ra^T Rb)); Ra, Rb (..., 3, 3), t broadcast to (...)."""
    rel = rotmat_to_rotvec(np.swapaxes(Ra, -1, -2) @ Rb)
    t = np.asarray(t, dtype=np.float64)
    return Ra @ rotvec_to_rotmat(rel * t[..., None])
