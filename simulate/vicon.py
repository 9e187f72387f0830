"""The virtual Vicon: markers on the posed body at skin distance, seen (or not) by a ring of cameras.

A marker is the centre of a ball on the skin: `vertex + offset * normal` (offset = skin distance, 9.5 mm
for a 14 mm ball on tape). Physical occlusion, when enabled: a marker counts as reconstructed when at least
two cameras see it, where a camera sees it if the marker faces it (the local surface does not hide it) and
the line of sight misses every body capsule (the body approximated by one capsule per bone, fitted to the
shaped mesh); markers pressed into a folded joint (within 1 cm of another bone's capsule) and markers below
the water surface (diving) are never seen. Everything is evaluated only at the vertices the markers,
their normals (`BodyModel.subset(..., with_normals=True)`) and the floor contact and folds need, batched
over frames.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["AthleteRig", "build_athlete_rig", "pose_rig", "camera_ring", "camera_visibility", "seg_seg_distance"]

_CONTACT_JOINTS = ("left_ankle", "right_ankle", "left_foot", "right_foot", "left_wrist", "right_wrist",
                   "left_hand", "right_hand")
_LEAVES = {15: "head", 10: "left_foot", 11: "right_foot", 22: "left_hand", 23: "right_hand"}


@dataclass(frozen=True, eq=False)
class AthleteRig:
    """One athlete's markers and the body pieces needed to pose them. K markers, U extra vertices.

    labels, vertex_ids (K,), offsets_m (K,): the markers as actually placed on this athlete (vertex ids may
    differ from the layout's by the placement jitter); `subset` evaluates them with their normals.
    extra_ids (U,): other vertices evaluated per frame (by `extra`): contact_rows index the hand and foot
    vertices among them, surface_rows (S,) a sparse sample of the whole skin; far (K, S) bool: which of
    those are more than 12 cm from each marker at rest (skin that can fold onto it).
    bones (B, 2) joint index pairs (child -1 for a leaf end, whose end point is `leaf_offsets`), radii (B,).
    home_joint (K,): the joint each marker is mostly skinned to.
    """

    labels: tuple[str, ...]
    vertex_ids: np.ndarray
    offsets_m: np.ndarray
    extra_ids: np.ndarray
    contact_rows: np.ndarray
    surface_rows: np.ndarray
    far: np.ndarray
    bones: np.ndarray
    leaf_offsets: np.ndarray
    radii: np.ndarray
    home_joint: np.ndarray
    subset: torch.nn.Module
    extra: torch.nn.Module


def _bone_capsules(verts: np.ndarray, joints: np.ndarray, weights: np.ndarray, parents: np.ndarray):
    """Capsules per bone (parent -> child) and per leaf end, radii from the shaped rest mesh (the 10th
    percentile of the skin's distance to the bone, so a capsule stays inside the skin and a marker's own
    limb does not block a ray leaving it)."""
    dom = weights.argmax(axis=1)
    bones, leaf_off, radii = [], [], []
    for c in range(1, len(parents)):
        bones.append((int(parents[c]), c))
        leaf_off.append(np.zeros(3))
    for j in _LEAVES:
        own = verts[dom == j]
        off = 1.6 * (own.mean(axis=0) - joints[j]) if len(own) else np.array([0.0, 0.05, 0.0])
        bones.append((j, -1))
        leaf_off.append(off)
    bones = np.array(bones)
    leaf_off = np.array(leaf_off)
    a = joints[bones[:, 0]]
    b = np.where(bones[:, 1:2] >= 0, joints[np.maximum(bones[:, 1], 0)], a + leaf_off)
    # Each vertex skinned to joint p belongs to the nearest of p's bones (spine3 has three: neck, collars),
    # and only vertices alongside a bone (not past its ends) measure its thickness.
    dist = _point_segment_distance(verts, a, b)                               # (V, B)
    ab = b - a
    t = np.einsum("vbx,bx->vb", verts[:, None] - a[None], ab) / np.maximum((ab * ab).sum(-1), 1e-12)
    for i, (p, _) in enumerate(bones):
        mine = np.nonzero(bones[:, 0] == p)[0]
        cand = (dom == p) & (dist[:, mine].argmin(axis=1) == np.nonzero(mine == i)[0][0]) & (t[:, i] > 0.05) & (t[:, i] < 0.95)
        d = dist[cand, i]
        r = float(np.clip(np.percentile(d, 10), 0.012, 0.15)) if d.size >= 5 else 0.02
        radii.append(min(r, 0.5 * float(np.linalg.norm(ab[i]))))   # short bones (collars) are no blobs
    return bones, leaf_off, np.array(radii)


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (..., P, N) from points (..., P, 3) to segments a -> b (..., N, 3)."""
    ab = b - a
    ap = points[..., :, None, :] - a[..., None, :, :]
    t = np.clip((ap * ab[..., None, :, :]).sum(-1) / np.maximum((ab * ab).sum(-1)[..., None, :], 1e-12), 0, 1)
    return np.linalg.norm(ap - t[..., None] * ab[..., None, :, :], axis=-1)


def seg_seg_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Shortest distance between segments p1-q1 and p2-q2 (broadcastable (..., 3) arrays), metres.

    Ericson, Real-Time Collision Detection 5.1.9, vectorized: the unclamped closest parameters, clamped to
    [0, 1] on the second segment and re-solved on the first. Both segments must have non-zero length.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(-1)
    e = (d2 * d2).sum(-1)
    b = (d1 * d2).sum(-1)
    c = (d1 * r).sum(-1)
    f = (d2 * r).sum(-1)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.where(denom > 1e-12, denom, 1.0), 0, 1), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    return np.linalg.norm(p1 + d1 * s[..., None] - (p2 + d2 * t[..., None]), axis=-1)


def _rays_hit(start: np.ndarray, cams: np.ndarray, a: np.ndarray, b: np.ndarray, radii: np.ndarray,
              ignore: np.ndarray | None = None) -> np.ndarray:
    """(t, K, C) bool: does the sight line start[t, k] -> cams[c] pass within radii[b] of a capsule a -> b
    (capsules with ignore[k, b] True do not count)?

    `seg_seg_distance` expanded into dot products of the (t, K, C) rays with the (t, B) bones, so every
    intermediate is a scalar per (ray, bone) instead of a 3-vector (4x less memory traffic).
    """
    f32 = np.float32
    start, cams, a, b = start.astype(f32), cams.astype(f32), a.astype(f32), b.astype(f32)
    d1 = cams[None, None] - start[:, :, None]                      # (t, K, C, 3)
    d2 = b - a                                                     # (t, B, 3)
    A = np.einsum("tkcx,tkcx->tkc", d1, d1)[..., None]             # (t, K, C, 1)
    E = np.einsum("tbx,tbx->tb", d2, d2)[:, None, None]            # (t, 1, 1, B)
    Bd = np.einsum("tkcx,tbx->tkcb", d1, d2)                       # d1 . d2
    d1s = np.einsum("tkcx,tkx->tkc", d1, start)
    Cd = d1s[..., None] - np.einsum("tkcx,tbx->tkcb", d1, a)       # d1 . r, r = start - a
    Fd = (np.einsum("tbx,tkx->tkb", d2, start) - np.einsum("tbx,tbx->tb", d2, a)[:, None])[:, :, None]  # d2 . r
    rr = (np.einsum("tkx,tkx->tk", start, start)[..., None] - 2 * np.einsum("tkx,tbx->tkb", start, a)
          + np.einsum("tbx,tbx->tb", a, a)[:, None])[:, :, None]   # |r|^2, (t, K, 1, B)
    denom = A * E - Bd * Bd
    ok = denom > 1e-9
    s = np.where(ok, np.clip((Bd * Fd - Cd * E) / np.where(ok, denom, 1), 0, 1), 0)
    t = (Bd * s + Fd) / E
    s = np.where(t < 0, np.clip(-Cd / A, 0, 1), np.where(t > 1, np.clip((Bd - Cd) / A, 0, 1), s))
    t = np.clip(t, 0, 1)
    d2sq = rr + A * s * s + E * t * t + 2 * s * Cd - 2 * t * Fd - 2 * s * t * Bd
    hit = d2sq < (radii.astype(f32) ** 2)[None, None, None]
    if ignore is not None:
        hit &= ~ignore[None, :, None, :]
    return hit.any(-1)


def build_athlete_rig(model, betas: np.ndarray, labels: tuple[str, ...], vertex_ids: np.ndarray, offsets_m: np.ndarray,
                      rng: np.random.Generator | None = None, slide_m: float = 0.0) -> AthleteRig:
    """Place a layout on one athlete. With `slide_m` > 0 each marker moves to a random vertex within that
    distance of its layout vertex on the shaped body (real placement is never exact) and its skin distance
    varies by 0.5 mm (tape, skin, ball size)."""
    arrays = model.arrays
    betas_t = torch.as_tensor(np.asarray(betas)[None], dtype=model.dtype)
    with torch.no_grad():
        rest = model.shaped_vertices(betas_t)[0].double().numpy()
        joints = model.rest_joints(betas_t)[0].double().numpy()
    vids = np.asarray(vertex_ids, dtype=np.int64).copy()
    offs = np.asarray(offsets_m, dtype=np.float64).copy()
    if slide_m > 0 and rng is not None:
        for k, v in enumerate(vids):                       # a loop over markers (~40), once per athlete
            near = np.nonzero(np.linalg.norm(rest - rest[v], axis=1) < slide_m)[0]
            vids[k] = int(rng.choice(near))
        offs = offs + rng.normal(0.0, 0.0005, size=offs.shape)
    weights = np.asarray(arrays.weights)
    dom = weights.argmax(axis=1)
    names = list(arrays.joint_names)
    contact = np.nonzero(np.isin(dom, [names.index(n) for n in _CONTACT_JOINTS if n in names]))[0]
    if len(contact) > 800:  # a sample of the hands and feet (~1 cm apart) finds the lowest point
        contact = contact[:: int(np.ceil(len(contact) / 800))]
    surface = np.arange(0, len(rest), max(1, len(rest) // 700))      # ~5 cm apart: enough to find folds
    extra_ids = np.unique(np.concatenate([contact, surface]))
    row = {int(v): i for i, v in enumerate(extra_ids)}
    bones, leaf_off, radii = _bone_capsules(rest, joints, weights, np.asarray(arrays.parents))
    return AthleteRig(
        labels=tuple(labels), vertex_ids=vids, offsets_m=offs, extra_ids=extra_ids,
        contact_rows=np.array([row[int(v)] for v in contact], dtype=np.int64),
        surface_rows=np.array([row[int(v)] for v in surface], dtype=np.int64),
        far=np.linalg.norm(rest[vids][:, None] - rest[surface][None], axis=-1) > 0.12,
        bones=bones, leaf_offsets=leaf_off, radii=radii, home_joint=dom[vids],
        subset=model.subset(vids, with_normals=True), extra=model.subset(extra_ids))


@dataclass(frozen=True, eq=False)
class PosedRig:
    """Per-frame results of posing a rig. T frames, K markers, B capsules.

    markers (T, K, 3) and normals (T, K, 3): true marker centres and unit skin normals, metres, world Y up.
    joints (T, J, 3); contact_low (T,): lowest y of the hand/foot vertices; capsules (T, B, 2, 3);
    surface (T, S, 3): the sparse skin sample.
    """

    markers: np.ndarray
    normals: np.ndarray
    joints: np.ndarray
    contact_low: np.ndarray
    capsules: np.ndarray
    surface: np.ndarray


def pose_rig(rig: AthleteRig, poses: np.ndarray, betas: np.ndarray, trans: np.ndarray,
             chunk: int = 2048) -> PosedRig:
    """Evaluate the rig for poses (T, J, 3) rotvec, betas (S,), trans (T, 3) metres (frames batched)."""
    T = poses.shape[0]
    out_m, out_n, out_x, out_j, out_R = [], [], [], [], []
    with torch.no_grad():
        for a in range(0, T, chunk):
            dt = rig.subset.dtype
            p = torch.as_tensor(poses[a:a + chunk], dtype=dt)
            b = torch.as_tensor(np.broadcast_to(betas, (p.shape[0], betas.shape[0])).copy(), dtype=dt)
            tr = torch.as_tensor(trans[a:a + chunk], dtype=dt)
            o = rig.subset(p, b, tr)
            out_m.append(o.vertices.double().numpy())
            out_n.append(o.normals.double().numpy())
            out_x.append(rig.extra(p, b, tr).vertices.double().numpy())
            out_j.append(o.joints.double().numpy())
            out_R.append(o.transforms[..., :3, :3].double().numpy())
    skin, n, extra = np.concatenate(out_m), np.concatenate(out_n), np.concatenate(out_x)
    joints, R = np.concatenate(out_j), np.concatenate(out_R)
    markers = skin + rig.offsets_m[None, :, None] * n
    a_end = joints[:, rig.bones[:, 0]]
    leaf = np.einsum("tbij,bj->tbi", R[:, rig.bones[:, 0]], rig.leaf_offsets)
    b_end = np.where((rig.bones[:, 1] >= 0)[None, :, None], joints[:, np.maximum(rig.bones[:, 1], 0)], a_end + leaf)
    low = extra[:, rig.contact_rows, 1].min(axis=1) if len(rig.contact_rows) else joints[:, :, 1].min(axis=1)
    return PosedRig(markers, n, joints, low, np.stack([a_end, b_end], axis=2), extra[:, rig.surface_rows])


def camera_ring(centre: np.ndarray, radius: float, y_low: float, y_high: float, count: int = 12) -> np.ndarray:
    """(C, 3) camera positions on a ring around `centre` (x, z used), alternating between two heights."""
    ang = 2 * np.pi * (np.arange(count) + 0.25) / count
    y = np.where(np.arange(count) % 2 == 0, y_low, y_high)
    return np.stack([centre[0] + radius * np.cos(ang), y, centre[2] + radius * np.sin(ang)], axis=1)


def camera_visibility(rig: AthleteRig, posed: PosedRig, cameras: np.ndarray, water_y: float | None = None,
                      step: int = 4, min_cameras: int = 2, chunk: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Which markers the cameras reconstruct: (seen (T, K) bool, cameras_seeing (T, K) int).

    Evaluated every `step` frames and held in between (occlusion changes slowly at 120 Hz).
    """
    T, K = posed.markers.shape[:2]
    frames = np.arange(0, T, step)
    counts = np.zeros((len(frames), K), dtype=np.int64)
    covered = np.zeros((len(frames), K), bool)
    # A marker's rays ignore the capsules of its own body region (bones touching its home joint, the
    # parent or a child of it): the facing test already covers the local surface, and torso capsules
    # (spine, collars) would swallow back markers.
    bones = rig.bones
    own = np.zeros((K, len(bones)), bool)
    for k, j in enumerate(rig.home_joint):
        near = np.concatenate([[j], bones[bones[:, 1] == j, 0], bones[(bones[:, 0] == j) & (bones[:, 1] >= 0), 1]])
        own[k] = np.isin(bones[:, 0], near) | np.isin(bones[:, 1], near)
    r = rig.radii
    for a in range(0, len(frames), chunk):
        idx = frames[a:a + chunk]
        m = posed.markers[idx]                                   # (t, K, 3)
        nrm = posed.normals[idx]
        cap = posed.capsules[idx]                                # (t, B, 2, 3)
        start = m + 0.01 * nrm
        to_cam = cameras[None, None] - start[:, :, None]         # (t, K, C, 3)
        dist = np.linalg.norm(to_cam, axis=-1)
        facing = (nrm[:, :, None] * to_cam).sum(-1) / dist > 0.17   # within ~80 degrees of the normal
        clear = ~_rays_hit(start, cameras, cap[:, :, 0], cap[:, :, 1], r, own)
        counts[a:a + chunk] = (facing & clear).sum(-1)
        skin = posed.surface[idx].astype(np.float32)                              # (t, S, 3)
        m32 = m.astype(np.float32)
        d2 = ((m32 * m32).sum(-1)[..., None] + (skin * skin).sum(-1)[:, None]
              - 2 * np.einsum("tkx,tsx->tks", m32, skin))                          # (t, K, S) squared distance
        covered[a:a + chunk] = ((d2 < 0.02 ** 2) & rig.far[None]).any(-1)
    counts = np.repeat(counts, step, axis=0)[:T]
    covered = np.repeat(covered, step, axis=0)[:T]
    seen = (counts >= min_cameras) & ~covered
    if water_y is not None:
        seen &= posed.markers[..., 1] > water_y
    return seen, np.where(covered, 0, counts)
