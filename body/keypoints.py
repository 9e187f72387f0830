"""OpenPose BODY_25 keypoints from an SMPL-format body: 14 from joints, 11 from surface vertices.

The order and names are OpenPose's BODY_25 (as SMART annotates). Joint-based keypoints (SMPL joint
indices; MidHip is the mean of the hips):

    Neck 12, RShoulder 17, RElbow 19, RWrist 21, LShoulder 16, LElbow 18, LWrist 20, MidHip (1+2)/2,
    RHip 2, RKnee 5, RAnkle 8, LHip 1, LKnee 4, LAnkle 7

Surface keypoints are single mesh vertices: Nose, REye, LEye, REar, LEar, LBigToe, LSmallToe, LHeel,
RBigToe, RSmallToe, RHeel. For SMPL topology (6890 vertices) they are the ids SMPLify-X/SPIN use
(nose 332, reye 6260, leye 2800, rear 4071, lear 583, LBigToe 3216, LSmallToe 3226, LHeel 3387,
RBigToe 6617, RSmallToe 6624, RHeel 6787). For any other topology (the built-in default model, the toy
model) they are found once on the rest mesh: the vertex nearest to a target point built from the head's
or foot's own vertices (those skinned mostly to head / ankle+foot): nose = the most forward head vertex
near the midline; eyes 3.2 cm to each side, 3.5 cm above and 2.5 cm behind the nose; ears at the head's
widest x at eye height and the head's mid-depth; big toe = front of the foot, 2.5 cm medial; small toe =
3.5 cm lateral, 3 cm back; heel = back of the foot at its centre line. Left/right are the person's own
(SMPL: +X is the body's left; the rest mesh faces +Z, Y up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from body.mirror import mirror_permutation

BODY25_NAMES = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
    "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
    "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
JOINT_SOURCES: dict[int, tuple[int, ...]] = {
    1: (12,), 2: (17,), 3: (19,), 4: (21,), 5: (16,), 6: (18,), 7: (20,), 8: (1, 2),
    9: (2,), 10: (5,), 11: (8,), 12: (1,), 13: (4,), 14: (7,),
}
VERTEX_KEYPOINTS = (0, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24)
SMPL_VERTEX_IDS = {0: 332, 15: 6260, 16: 2800, 17: 4071, 18: 583, 19: 3216, 20: 3226, 21: 3387,
                   22: 6617, 23: 6624, 24: 6787}
# SMPL joints whose surface may legitimately be the first thing a ray to a joint keypoint meets.
HEAD, L_ANKLE, R_ANKLE, L_FOOT, R_FOOT = 15, 7, 8, 10, 11


@dataclass(frozen=True)
class Body25Map:
    """How to make BODY_25 from a body: `joint_matrix` (25, J) (rows of vertex keypoints are zero) and
    `vertex_ids` (25,) int64 (-1 for joint keypoints)."""

    joint_matrix: np.ndarray
    vertex_ids: np.ndarray
    derived: bool  # True: vertex ids found geometrically (not SMPL topology)

    def keypoints(self, joints: np.ndarray, vertices: np.ndarray) -> np.ndarray:
        """joints (..., J, 3), vertices (..., V, 3) -> (..., 25, 3), same frame and units."""
        out = np.einsum("bj,...jk->...bk", self.joint_matrix, joints)
        vk = self.vertex_ids >= 0
        out[..., vk, :] = vertices[..., self.vertex_ids[vk], :]
        return out


def _nearest(verts: np.ndarray, pool: np.ndarray, target: np.ndarray) -> int:
    return int(pool[np.argmin(np.linalg.norm(verts[pool] - target, axis=1))])


def derive_vertex_ids(v_template: np.ndarray, weights: np.ndarray) -> dict[int, int]:
    """Surface keypoint vertex ids for any topology, from the rest mesh (V, 3) and skinning weights (V, J)."""
    v = np.asarray(v_template, dtype=np.float64)
    owner = np.argmax(weights, axis=1)
    head = np.flatnonzero(owner == HEAD)
    if head.size < 4:
        raise ValueError("body model has no vertices skinned mainly to the head joint")
    hv = v[head]
    mid = head[np.abs(hv[:, 0] - np.median(hv[:, 0])) < max(0.02, 0.1 * np.ptp(hv[:, 0]))]
    nose = int(mid[np.argmax(v[mid, 2])]) if mid.size else int(head[np.argmax(hv[:, 2])])
    n = v[nose]
    ids = {0: nose}
    for k, side in ((15, -1.0), (16, 1.0)):  # REye at -x (the body's right), LEye at +x
        ids[k] = _nearest(v, head, n + np.array([side * 0.032, 0.035, -0.025]))
    eye_y = n[1] + 0.035
    zc = 0.5 * (hv[:, 2].max() + hv[:, 2].min())
    for k, side in ((17, -1.0), (18, 1.0)):
        x = hv[:, 0].min() if side < 0 else hv[:, 0].max()
        ids[k] = _nearest(v, head, np.array([x, eye_y - 0.01, zc]))
    for (big, small, heel), joints, side in (((19, 20, 21), (L_ANKLE, L_FOOT), 1.0),
                                             ((22, 23, 24), (R_ANKLE, R_FOOT), -1.0)):
        foot = np.flatnonzero(np.isin(owner, joints))
        if foot.size < 4:
            raise ValueError("body model has no vertices skinned mainly to an ankle/foot joint")
        fv = v[foot]
        xc, ymin, zmax, zmin = np.median(fv[:, 0]), fv[:, 1].min(), fv[:, 2].max(), fv[:, 2].min()
        ids[big] = _nearest(v, foot, np.array([xc - side * 0.025, ymin + 0.015, zmax]))
        ids[small] = _nearest(v, foot, np.array([xc + side * 0.035, ymin + 0.015, zmax - 0.03]))
        ids[heel] = _nearest(v, foot, np.array([xc, ymin + 0.02, zmin]))
    return ids


def body25_map(v_template: np.ndarray, weights: np.ndarray, num_joints: int = 24) -> Body25Map:
    """The BODY_25 map for a body model's rest mesh (V, 3) and weights (V, J)."""
    M = np.zeros((25, num_joints))
    for b, src in JOINT_SOURCES.items():
        M[b, list(src)] = 1.0 / len(src)
    V = v_template.shape[0]
    derived = V != 6890
    ids = derive_vertex_ids(v_template, weights) if derived else SMPL_VERTEX_IDS
    vid = np.full(25, -1, dtype=np.int64)
    for k, i in ids.items():
        vid[k] = i
    return Body25Map(M, vid, derived)


def joint_owner_sets(parents: np.ndarray) -> list[tuple[int, ...]]:
    """Per BODY_25 keypoint, the SMPL joints whose surface may be the first hit on the way to it (itself, its
    parent and children); empty for surface keypoints (they are tested by depth instead)."""
    parents = np.asarray(parents)
    out: list[tuple[int, ...]] = []
    for b in range(25):
        src = JOINT_SOURCES.get(b)
        if src is None:
            out.append(())
            continue
        s: set[int] = set()
        for j in src:
            s.add(j)
            if parents[j] >= 0:
                s.add(int(parents[j]))
            s.update(int(c) for c in np.flatnonzero(parents == j))
        if b == 8:
            s.add(0)
        out.append(tuple(sorted(s)))
    return out


BODY25_MIRROR = mirror_permutation(BODY25_NAMES)  # mirrored[j] = original[BODY25_MIRROR[j]]

__all__ = ["BODY25_MIRROR", "BODY25_NAMES", "Body25Map", "JOINT_SOURCES", "SMPL_VERTEX_IDS", "VERTEX_KEYPOINTS", "body25_map",
           "derive_vertex_ids", "joint_owner_sets"]
