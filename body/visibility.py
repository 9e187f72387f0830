"""Self-occlusion of keypoints seen from the camera, by ray casting against the posed mesh.

For each keypoint a ray goes from the camera centre to it (camera frame, so the centre is the origin);
the first triangle it crosses (Möller-Trumbore, vectorized over keypoints x faces) decides:

- joint keypoints lie inside the body, so the ray always meets the surface first: visible when that
  surface belongs to the keypoint's own segment (the face's dominant skinning joint is the joint itself,
  its parent or a child), occluded when another part of the body is in front;
- surface keypoints (nose, eyes, ears, toes, heels) are visible when nothing is hit more than `tol_m`
  before reaching them.

Visibility codes follow COCO/SMART: 0 not labeled, 1 labeled but not visible, 2 visible.
"""
from __future__ import annotations

import numpy as np


def first_hits(origins_to: np.ndarray, tris: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Rays from the origin toward points P (K, 3) against triangles (F, 3, 3).

    Returns (s (K,), face (K,)): the smallest ray parameter s > 1e-6 of a hit (the hit point is s * P,
    s = 1 at the keypoint), inf and -1 where the ray (extended past P) hits nothing.
    """
    d = np.asarray(origins_to, dtype=np.float64)                 # (K, 3)
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]   # (F, 3)
    p = np.cross(d[:, None, :], e2[None])                          # (K, F, 3)
    det = np.einsum("kfi,fi->kf", p, e1)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = -v0                                                     # origin - v0
    u = np.einsum("kfi,fi->kf", p, tvec) * inv
    q = np.cross(tvec, e1)                                         # (F, 3)
    v = np.einsum("ki,fi->kf", d, q) * inv
    s = np.einsum("fi,fi->f", e2, q)[None] * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (s > 1e-6)
    s = np.where(hit, s, np.inf)
    face = np.argmin(s, axis=1)
    best = s[np.arange(len(d)), face]
    return best, np.where(np.isfinite(best), face, -1)


def keypoint_visibility(keypoints_cam: np.ndarray, vertices_cam: np.ndarray, faces: np.ndarray,
                        face_joint: np.ndarray, owners: list[tuple[int, ...]], labeled: np.ndarray,
                        *, tol_m: float = 0.015) -> np.ndarray:
    """(K,) uint8 visibility of keypoints (K, 3) given the mesh (V, 3), faces (F, 3), camera frame metres.

    face_joint: (F,) dominant skinning joint of each face; owners: per keypoint the joints whose surface
    may be hit first (empty: surface keypoint, tested by depth); labeled: (K,) bool.
    """
    P = np.asarray(keypoints_cam, dtype=np.float64)
    tris = np.asarray(vertices_cam, dtype=np.float64)[np.asarray(faces)]
    s, face = first_hits(P, tris)
    dist = np.linalg.norm(P, axis=1)
    vis = np.zeros(len(P), dtype=np.uint8)
    for k in range(len(P)):
        if not labeled[k] or not np.all(np.isfinite(P[k])) or P[k, 2] <= 0:
            vis[k] = 0 if not labeled[k] else 1
            continue
        if owners[k]:
            visible = face[k] < 0 or int(face_joint[face[k]]) in owners[k]
        else:
            visible = not (s[k] * dist[k] < dist[k] - tol_m)
        vis[k] = 2 if visible else 1
    return vis


def face_owner_joints(faces: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(F,) the joint with the largest summed skinning weight over each face's three vertices."""
    return np.argmax(np.asarray(weights)[np.asarray(faces)].sum(axis=1), axis=1)


__all__ = ["face_owner_joints", "first_hits", "keypoint_visibility"]
