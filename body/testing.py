"""A small, deterministic, human-proportioned SMPL-format model for fast tests (not a real body model).

`make_toy_smpl_arrays()` builds, in a few milliseconds, a 24-joint model in SMPL joint order with the
project's conventions (metres, Y up, facing +Z, +X = body's left, zero pose = T-pose, feet at y = 0,
about 1.75 m tall). The surface is a set of open tubes (3 rings of 8 vertices) around each bone plus
end pieces for the head, hands and feet: 672 vertices, 896 triangles. Properties tests can rely on:

- `J_regressor @ v_template` reproduces `TOY_JOINTS` exactly: each joint regresses from one ring of 8
  vertices centred on it, so the regressor also follows every shape blend shape consistently.
- skinning weights are smooth (a softmax over the distance to each joint's bones), sparse (weights under
  1e-3 are cut) and sum to 1; many vertices have exactly zero weight on any given subtree.
- the toy pose blend shapes of joint j only touch vertices skinned to joint j, so rotating a joint never
  moves a vertex that has no weight on that joint's subtree.
- shapedirs: beta 0 scales the body about the floor (about +5 % height per unit), beta 1 changes girth,
  beta 2 arm length, the rest are smooth random fields of about 1 cm per unit.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from body.arrays import SMPL_JOINT_NAMES, SMPL_PARENTS, SMPLArrays
from core.atomic import atomic_write

__all__ = ["TOY_JOINTS", "make_toy_smpl_arrays", "write_smplx_npz"]

# Rest joint positions (24, 3), metres, Y up, facing +Z, +X = body's left, feet on y = 0.
TOY_JOINTS = np.array([
    [0.00, 0.95, 0.00],    # pelvis
    [0.09, 0.86, 0.00],    # left_hip
    [-0.09, 0.86, 0.00],   # right_hip
    [0.00, 1.06, -0.01],   # spine1
    [0.10, 0.48, 0.01],    # left_knee
    [-0.10, 0.48, 0.01],   # right_knee
    [0.00, 1.20, 0.00],    # spine2
    [0.10, 0.08, -0.02],   # left_ankle
    [-0.10, 0.08, -0.02],  # right_ankle
    [0.00, 1.26, 0.01],    # spine3
    [0.11, 0.02, 0.10],    # left_foot
    [-0.11, 0.02, 0.10],   # right_foot
    [0.00, 1.48, -0.01],   # neck
    [0.07, 1.40, 0.00],    # left_collar
    [-0.07, 1.40, 0.00],   # right_collar
    [0.00, 1.58, 0.02],    # head
    [0.18, 1.42, -0.01],   # left_shoulder
    [-0.18, 1.42, -0.01],  # right_shoulder
    [0.44, 1.42, -0.02],   # left_elbow
    [-0.44, 1.42, -0.02],  # right_elbow
    [0.69, 1.42, -0.01],   # left_wrist
    [-0.69, 1.42, -0.01],  # right_wrist
    [0.78, 1.42, -0.01],   # left_hand
    [-0.78, 1.42, -0.01],  # right_hand
])
# Tube radius (m) of the bone that ends at joint c (index c), i.e. of the segment parent(c) -> c.
_RADIUS = np.array([0.0, 0.08, 0.08, 0.14, 0.07, 0.07, 0.13, 0.05, 0.05, 0.14, 0.04, 0.04,
                    0.06, 0.06, 0.06, 0.05, 0.06, 0.06, 0.045, 0.045, 0.035, 0.035, 0.03, 0.03])
# Leaf end pieces: (owner joint, offset from the joint in m, radius in m).
_LEAVES = ((15, (0.0, 0.17, 0.0), 0.09), (22, (0.08, 0.0, 0.0), 0.03), (23, (-0.08, 0.0, 0.0), 0.03),
           (10, (0.0, 0.0, 0.08), 0.035), (11, (0.0, 0.0, 0.08), 0.035))


def _segments() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bone segments: start (N,3), end (N,3), radius (N,), owner joint (N,) whose rotation moves it."""
    starts, ends, radii, owners = [], [], [], []
    for c in range(1, 24):
        p = SMPL_PARENTS[c]
        starts.append(TOY_JOINTS[p]), ends.append(TOY_JOINTS[c]), radii.append(_RADIUS[c]), owners.append(p)
    for j, off, r in _LEAVES:
        starts.append(TOY_JOINTS[j]), ends.append(TOY_JOINTS[j] + np.array(off)), radii.append(r), owners.append(j)
    return np.array(starts), np.array(ends), np.array(radii), np.array(owners)


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (P, N) from points (P,3) to segments a->b (N,3)."""
    ab = b - a
    t = np.einsum("pnk,nk->pn", points[:, None] - a[None], ab) / np.einsum("nk,nk->n", ab, ab)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=-1)


def make_toy_smpl_arrays(num_betas: int = 4, with_posedirs: bool = True, seed: int = 0, *, rings: int = 3,
                         around: int = 8) -> SMPLArrays:
    """Build the toy model (validated). Deterministic for given arguments.

    rings (>= 2) / around (>= 3): vertices along / around each bone tube; the defaults give 672 vertices,
    rings=11, around=22 gives 6,776 (about SMPL's 6,890) for benchmarks.
    """
    if rings < 2 or around < 3:
        raise ValueError(f"rings must be >= 2 and around >= 3, got {rings}, {around}")
    rng = np.random.default_rng(seed)
    a, b, radius, owner = _segments()
    n_seg, n_ring = len(a), rings
    axis = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    helper = np.where(np.abs(axis[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(axis, u)                                      # u x w = axis: faces wind outward
    theta = 2 * np.pi * np.arange(around) / around
    radial = np.cos(theta)[None, :, None] * u[:, None] + np.sin(theta)[None, :, None] * w[:, None]  # (N,A,3)
    t = np.linspace(0.0, 1.0, rings)                                                             # ring positions
    centres = a[:, None] + t[None, :, None] * (b - a)[:, None]                                   # (N,R,3)
    verts = centres[:, :, None] + radius[:, None, None, None] * radial[:, None]                  # (N,R,A,3)
    v_template = verts.reshape(-1, 3)
    radial_v = np.broadcast_to(radius[:, None, None, None] * radial[:, None], verts.shape).reshape(-1, 3)
    V = v_template.shape[0]

    # Faces: quads between consecutive rings, two triangles each, counter-clockwise seen from outside.
    idx = np.arange(V).reshape(n_seg, n_ring, around)
    i0, i1 = idx[:, :-1], idx[:, 1:]
    k0, k1 = i0, np.roll(i0, -1, axis=2)
    l0, l1 = i1, np.roll(i1, -1, axis=2)
    faces = np.concatenate([np.stack([k0, k1, l1], -1).reshape(-1, 3),
                            np.stack([k0, l1, l0], -1).reshape(-1, 3)]).astype(np.int64)

    # Skinning weights: softmax over each joint's distance to its nearest owned bone, small weights cut.
    dist = _point_segment_distance(v_template, a, b)                       # (V, N)
    joint_dist = np.full((V, 24), np.inf)
    for j in range(24):
        joint_dist[:, j] = dist[:, owner == j].min(axis=1)
    logits = -(joint_dist - joint_dist.min(axis=1, keepdims=True)) / 0.015
    weights = np.exp(logits)
    weights /= weights.sum(axis=1, keepdims=True)
    weights[weights < 1e-3] = 0.0
    weights /= weights.sum(axis=1, keepdims=True)

    # Joint regressor: the mean of the ring centred on each joint (t = 1 of its own bone; t = 0 for the root).
    J_regressor = np.zeros((24, V))
    J_regressor[0, idx[2, 0]] = 1.0 / around      # segment 2 is pelvis -> spine1 (child index 3)
    for c in range(1, 24):
        J_regressor[c, idx[c - 1, n_ring - 1]] = 1.0 / around

    # Shape blend shapes (V, 3, S): height, girth, arm length, then smooth random fields.
    shapedirs = np.zeros((V, 3, num_betas))
    basis = [0.05 * v_template * np.array([0.4, 1.0, 0.4]),
             0.15 * radial_v,
             0.04 * np.sign(v_template[:, :1]) * np.clip(np.abs(v_template[:, :1]) - 0.18, 0.0, None) / 0.6
             * np.array([[1.0, 0.0, 0.0]])]
    for s in range(num_betas):
        if s < len(basis):
            shapedirs[:, :, s] = basis[s]
        else:
            freq = rng.normal(0.0, 3.0, size=(3, 3))
            phase = rng.uniform(0, 2 * np.pi, size=3)
            shapedirs[:, :, s] = 0.01 * np.sin(v_template @ freq + phase)

    posedirs = None
    if with_posedirs:
        # Local pose correctives: features of joint j touch only vertices skinned to joint j.
        posedirs = rng.normal(0.0, 0.004, size=(V, 3, 23, 9))
        posedirs *= weights[:, None, 1:, None]
        posedirs = posedirs.reshape(V, 3, 207)

    return SMPLArrays(
        v_template=v_template, shapedirs=shapedirs, posedirs=posedirs, J_regressor=J_regressor,
        weights=weights, parents=np.array(SMPL_PARENTS, dtype=np.int64), faces=faces,
        joint_names=SMPL_JOINT_NAMES, model_id="toy-smpl24",
        meta={"source": "body.testing.make_toy_smpl_arrays", "licence": "synthetic test model (no restrictions)",
              "seed": seed},
    ).validate("<toy model>")


def write_smplx_npz(arrays: SMPLArrays, path: str | Path, *, with_names: bool = True) -> Path:
    """Save `arrays` as an smplx-style .npz (the keys `body.loaders` reads), atomically; returns the path.

    with_names: also store joint_names, model_id and meta_json as the built-in default does.
    """
    entries = {
        "v_template": arrays.v_template, "shapedirs": arrays.shapedirs, "J_regressor": arrays.J_regressor,
        "weights": arrays.weights, "f": arrays.faces.astype(np.uint32),
        "kintree_table": np.stack([np.where(arrays.parents < 0, 2**32 - 1, arrays.parents),
                                   np.arange(arrays.num_joints)]).astype(np.uint32),
    }
    if arrays.posedirs is not None:
        entries["posedirs"] = arrays.posedirs
    if with_names:
        entries.update(joint_names=np.array(arrays.joint_names), model_id=np.array(arrays.model_id),
                       meta_json=np.array(json.dumps(arrays.meta)))
    with atomic_write(path, "wb") as fh:
        np.savez(fh, **entries)
    return Path(path)
