"""Build body/data/anny_smpl24.npz: the built-in default body model, an SMPL-format model derived from Anny.

Dev-only: needs `anny==0.6.2` (heavy: warp-lang) in its own venv; run it with `make default-body-model`.
Nothing at run time imports anny: the runtime loads the committed npz.

What it does (Anny frame: metres, Z up, -Y forward, +X = body's left):
 1. Sample N adult phenotypes with Anny's own WHO-calibrated shape distribution (morphological age 20-65).
 2. For each, re-pose Anny's A-pose rest to SMPL's T-pose with Anny's own skinning: arms straight and
    horizontal, elbow hinge vertical, palms down; legs adducted to 2 degrees with the soles kept flat.
 3. Map to SMPL's frame, (x, y, z) -> (x, z, -y): Y up, +Z forward; drop eyes and tongue (separate
    mesh components); put each body's pelvis joint at the origin.
 4. PCA of the vertex offsets -> v_template (the mean body) and shapedirs scaled so beta ~ N(0, 1).
 5. 24 SMPL joints from Anny bone heads (the correspondence below); a sparse non-negative J_regressor
    (rows sum to 1) fitted by least squares over the samples on the vertices near each joint.
 6. Skinning weights: Anny's 104 bones merged into the 24 SMPL joints.
"""
from __future__ import annotations

import argparse
import io
import json
import logging
import os
import sys
import zipfile
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import nnls
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from core.atomic import atomic_write_bytes  # noqa: E402  (stdlib only: fine in the Anny venv)
from core.timestamps import utc_now  # noqa: E402  (stdlib only too)

OUT_DEFAULT = REPO / "body" / "data" / "anny_smpl24.npz"
log = logging.getLogger("make_default_body_model")

SMPL_JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)
SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

# Which SMPL joint each Anny bone's skin goes to. Side-specific bones use {s} = L/R.
_TOES = [f"toe{i}-{k}.{{s}}" for i in range(1, 6) for k in range(1, 4) if not (i == 1 and k == 3)]
_HAND = ([f"finger{i}-{k}.{{s}}" for i in range(1, 6) for k in range(1, 4)]
         + [f"metacarpal{i}.{{s}}" for i in range(1, 5)])
BONE_GROUPS_CENTRAL = {
    "pelvis": ["root", "pelvis.L", "pelvis.R", "spine05"],
    "spine1": ["spine04"],
    "spine2": ["spine03", "spine02"],
    "spine3": ["spine01"],
    "neck": ["neck01", "neck02", "neck03"],
    "head": ["head", "eye.L", "eye.R"],
}
BONE_GROUPS_SIDED = {
    "hip": ["upperleg01.{s}", "upperleg02.{s}"],
    "knee": ["lowerleg01.{s}", "lowerleg02.{s}"],
    "ankle": ["foot.{s}"],
    "foot": _TOES,
    "collar": ["clavicle.{s}", "shoulder01.{s}"],
    "shoulder": ["upperarm01.{s}", "upperarm02.{s}"],
    "elbow": ["lowerarm01.{s}", "lowerarm02.{s}"],
    "wrist": ["wrist.{s}"],
    "hand": _HAND,
}
# Where each SMPL joint sits: the head of the first bone of its group, except the foot (ball of the foot:
# mean of the toe bases) and the hand (mid-palm: halfway between the metacarpal bases and the knuckles).
JOINT_HEADS_CENTRAL = {"pelvis": "root", "spine1": "spine04", "spine2": "spine03", "spine3": "spine01",
                       "neck": "neck01", "head": "head"}
JOINT_HEADS_SIDED = {"hip": "upperleg01.{s}", "knee": "lowerleg01.{s}", "ankle": "foot.{s}",
                     "collar": "clavicle.{s}", "shoulder": "upperarm01.{s}", "elbow": "lowerarm01.{s}",
                     "wrist": "wrist.{s}"}

LEG_SPREAD_DEG = 2.0  # hip->ankle angle from vertical in the frontal plane at zero pose (SMPL's is ~2-3 deg)


def _joint_index(name: str) -> int:
    return SMPL_JOINT_NAMES.index(name)


def bone_to_joint(bone_labels: list[str]) -> np.ndarray:
    """(104,) int: the SMPL joint each Anny bone's skin is merged into."""
    table: dict[str, int] = {}
    for joint, bones in BONE_GROUPS_CENTRAL.items():
        for b in bones:
            table[b] = _joint_index(joint)
    for side, prefix in (("L", "left_"), ("R", "right_")):
        for joint, bones in BONE_GROUPS_SIDED.items():
            for b in bones:
                table[b.format(s=side)] = _joint_index(prefix + joint)
    missing = [b for b in bone_labels if b not in table]
    if missing:
        raise SystemExit(f"Anny bones without an SMPL joint: {missing}")
    return np.array([table[b] for b in bone_labels], dtype=np.int64)


def smpl_joints_from_heads(heads: torch.Tensor, labels: list[str]) -> torch.Tensor:
    """heads: (B, 104, 3) Anny bone heads -> (B, 24, 3) SMPL joints (same frame)."""
    idx = {b: i for i, b in enumerate(labels)}
    out = [None] * 24
    for joint, bone in JOINT_HEADS_CENTRAL.items():
        out[_joint_index(joint)] = heads[:, idx[bone]]
    for side, prefix in (("L", "left_"), ("R", "right_")):
        for joint, bone in JOINT_HEADS_SIDED.items():
            out[_joint_index(prefix + joint)] = heads[:, idx[bone.format(s=side)]]
        toes = [idx[f"toe{i}-1.{side}"] for i in range(1, 6)]
        out[_joint_index(prefix + "foot")] = heads[:, toes].mean(dim=1)
        meta = heads[:, [idx[f"metacarpal{i}.{side}"] for i in range(2, 5)]].mean(dim=1)
        knuckles = heads[:, [idx[f"finger{i}-1.{side}"] for i in range(2, 6)]].mean(dim=1)
        out[_joint_index(prefix + "hand")] = 0.5 * (meta + knuckles)
    return torch.stack(out, dim=1)


# ---------------------------------------------------------------- rotations (batched, torch float64)
def _normalize(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True)


def _frame(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Orthonormal frame (B, 3, 3) with columns a, b' (b made orthogonal to a), a x b'."""
    a = _normalize(a)
    b = _normalize(b - (b * a).sum(-1, keepdim=True) * a)
    return torch.stack([a, b, torch.cross(a, b, dim=-1)], dim=-1)


def _align(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """Smallest rotation (B, 3, 3) taking direction src to direction dst (Rodrigues)."""
    s, d = _normalize(src), _normalize(dst)
    axis = torch.cross(s, d, dim=-1)
    sin = axis.norm(dim=-1, keepdim=True)
    cos = (s * d).sum(-1, keepdim=True)
    k = axis / sin.clamp_min(1e-12)
    K = torch.zeros(s.shape[:-1] + (3, 3), dtype=s.dtype)
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - K.transpose(-1, -2)
    eye = torch.eye(3, dtype=s.dtype).expand_as(K)
    ang = torch.atan2(sin, cos)[..., None]
    return eye + torch.sin(ang) * K + (1 - torch.cos(ang)) * K @ K


def _about_axis(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    k = _normalize(axis)
    K = torch.zeros(k.shape[:-1] + (3, 3), dtype=k.dtype)
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - K.transpose(-1, -2)
    eye = torch.eye(3, dtype=k.dtype).expand_as(K)
    a = angle[..., None, None]
    return eye + torch.sin(a) * K + (1 - torch.cos(a)) * K @ K


def tpose_deltas(heads: torch.Tensor, labels: list[str]) -> torch.Tensor:
    """Anny "local-ref" pose (B, 104, 4, 4) taking the A-pose rest to SMPL's T-pose convention.

    local-ref chains like SMPL: the world rotation of a bone is its parent's world rotation times its own
    delta, so a wanted world rotation W of a bone whose parent ends at world rotation P needs delta P^T W.
    """
    B = heads.shape[0]
    idx = {b: i for i, b in enumerate(labels)}
    h = lambda name: heads[:, idx[name]]  # noqa: E731
    R = torch.eye(3, dtype=heads.dtype).repeat(B, len(labels), 1, 1)
    ex = torch.tensor([1.0, 0.0, 0.0], dtype=heads.dtype).expand(B, 3)
    ez = torch.tensor([0.0, 0.0, 1.0], dtype=heads.dtype).expand(B, 3)
    for side, sign in (("L", 1.0), ("R", -1.0)):
        s = lambda name: h(name.format(s=side))  # noqa: E731
        t = sign * ex                                   # arm axis in the T-pose: out to the side
        ua = s("lowerarm01.{s}") - s("upperarm01.{s}")
        fa = s("wrist.{s}") - s("lowerarm01.{s}")
        hd = torch.stack([s(f"finger{i}-1.{{s}}") for i in range(2, 6)], 1).mean(1) - s("wrist.{s}")
        across = s("finger5-1.{s}") - s("finger2-1.{s}")   # index -> little finger knuckles
        # 1. upper arm: along t, elbow hinge (upper x fore) vertical so the elbow flexes forward (-Y).
        hinge = torch.cross(ua, fa, dim=-1)
        q1 = _frame(t, -sign * ez) @ _frame(ua, hinge).transpose(-1, -2)
        # 2. elbow straight.
        q2 = _align(torch.einsum("bij,bj->bi", q1, fa), t)
        w12 = q2 @ q1
        # 3. forearm twist (pronation) so the back of the hand faces up: d x across is the back-of-hand
        #    normal of the left hand and the palm normal of the right one.
        n = torch.cross(hd, across, dim=-1)
        n = torch.einsum("bij,bj->bi", w12, n)
        n = n - (n * t).sum(-1, keepdim=True) * t
        want = sign * ez
        ang = torch.atan2((torch.cross(n, want, dim=-1) * t).sum(-1), (n * want).sum(-1))
        q3 = _about_axis(t, ang)
        w123 = q3 @ w12
        # 4. wrist straight.
        q4 = _align(torch.einsum("bij,bj->bi", w123, hd), t)
        w1234 = q4 @ w123
        R[:, idx[f"upperarm01.{side}"]] = q1
        R[:, idx[f"lowerarm01.{side}"]] = q1.transpose(-1, -2) @ w12
        R[:, idx[f"lowerarm02.{side}"]] = w12.transpose(-1, -2) @ w123
        R[:, idx[f"wrist.{side}"]] = w123.transpose(-1, -2) @ w1234
        # 5. legs: hip->ankle at LEG_SPREAD_DEG from vertical in the frontal plane, soles kept flat.
        leg = s("foot.{s}") - s("upperleg01.{s}")
        ang_now = torch.atan2(leg[:, 0], -leg[:, 2])      # + = ankle outward for the left leg
        want_leg = sign * np.radians(LEG_SPREAD_DEG)
        ey = torch.tensor([0.0, 1.0, 0.0], dtype=heads.dtype).expand(B, 3)
        # rotation about +Y by +a takes -Z towards -X; we want to move the ankle by (want - now) in +X
        ql = _about_axis(ey, -(want_leg - ang_now))
        R[:, idx[f"upperleg01.{side}"]] = ql
        R[:, idx[f"foot.{side}"]] = ql.transpose(-1, -2)
    D = torch.eye(4, dtype=heads.dtype).repeat(B, len(labels), 1, 1)
    D[..., :3, :3] = R
    return D


def anny_to_smpl_frame(x: np.ndarray) -> np.ndarray:
    """Anny (Z up, -Y forward) -> SMPL (Y up, +Z forward): (x, y, z) -> (x, z, -y)."""
    return np.stack([x[..., 0], x[..., 2], -x[..., 1]], axis=-1)


def sample_phenotypes(model, n: int, seed: int) -> dict[str, torch.Tensor]:
    from anny.shape_distribution import SimpleShapeDistribution

    torch.manual_seed(seed)
    dist = SimpleShapeDistribution(
        model,
        morphological_age_distribution=torch.distributions.Uniform(
            torch.tensor(20.0, dtype=model.dtype), torch.tensor(65.0, dtype=model.dtype)),
    )
    _, kwargs = dist.sample(n)
    return {k: v.clamp(0.0, 1.0) if k != "age" else v for k, v in kwargs.items()}


def run_anny(model, phen: dict[str, torch.Tensor], batch: int) -> tuple[np.ndarray, np.ndarray]:
    """T-posed vertices (N, V, 3) and SMPL joints (N, 24, 3), Anny frame."""
    n = next(iter(phen.values())).shape[0]
    verts, joints = [], []
    for i in range(0, n, batch):
        kw = {k: v[i:i + batch] for k, v in phen.items()}
        coeffs = model._get_phenotype_blendshape_coefficients(
            *model.get_tensor_inputs(None, kw, None, None)[1:])
        rest = model.get_rest_model(coeffs)
        deltas = tpose_deltas(rest["rest_bone_heads"], model.bone_labels)
        with torch.no_grad():
            out = model(pose_parameters=deltas, phenotype_kwargs=kw)
        heads = out["bone_poses"][..., :3, 3]
        verts.append(out["vertices"].numpy())
        joints.append(smpl_joints_from_heads(heads, model.bone_labels).numpy())
        log.info("anny: %d/%d bodies", min(i + batch, n), n)
    return np.concatenate(verts), np.concatenate(joints)


def fit_joint_regressor(X: np.ndarray, J: np.ndarray, weights: np.ndarray, slab: float = 0.03,
                        max_candidates: int = 160, ridge: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Sparse non-negative J_regressor (24, V), rows summing to 1, fitted over the samples.

    X: (N, V, 3) vertices, J: (N, 24, 3) joints, weights: (V, 24) merged skinning weights.
    Candidates for joint j: the skin around it, i.e. vertices skinned (>= 0.05) to j or its parent that lie
    in a slab of half-width `slab` through the mean joint, perpendicular to the parent->joint bone (the
    cross-section of the limb or trunk at the joint, so the joint can be reached as an interior blend).
    Returns (regressor, per-joint (rms, max) error over the samples in metres).
    """
    N, V, _ = X.shape
    mean_v, mean_j = X.mean(0), J.mean(0)
    reg = np.zeros((24, V))
    err = np.zeros((24, 2))
    rng = np.random.default_rng(0)
    for j in range(24):
        parent = SMPL_PARENTS[j]
        near = [j] + ([parent] if parent >= 0 else [])
        pool = np.flatnonzero(weights[:, near].max(axis=1) >= 0.05)
        axis = mean_j[j] - mean_j[parent] if parent >= 0 else np.array([0.0, 1.0, 0.0])
        axis = axis / np.linalg.norm(axis)
        rel = mean_v[pool] - mean_j[j]
        cand = np.array([], dtype=np.int64)
        for width in (slab, 2 * slab, 4 * slab):
            cand = pool[(np.abs(rel @ axis) < width) & (np.linalg.norm(rel, axis=1) < 0.3)]
            if cand.size >= 12:
                break
        if cand.size > max_candidates:
            cand = np.sort(rng.choice(cand, max_candidates, replace=False))
        A = X[:, cand, :].transpose(0, 2, 1).reshape(3 * N, -1)     # (3N, K)
        b = J[:, j, :].reshape(3 * N)
        big = 1e3                                                     # sum-to-one row, heavily weighted
        scale = np.sqrt(ridge * 3 * N)
        w_mean = np.sqrt(N)                                           # the mean body counts as N samples
        A_aug = np.vstack([A, w_mean * mean_v[cand].T, big * np.ones((1, A.shape[1])),
                           scale * np.eye(A.shape[1])])
        b_aug = np.concatenate([b, w_mean * mean_j[j], [big], np.zeros(A.shape[1])])
        w, _ = nnls(A_aug, b_aug, maxiter=50 * A.shape[1])
        w[w < 1e-5] = 0.0
        w /= w.sum()
        reg[j, cand] = w
        e = np.linalg.norm((A @ w).reshape(N, 3) - J[:, j, :], axis=1)
        err[j] = np.sqrt((e ** 2).mean()), e.max()
        log.debug("joint %-15s %3d candidates, %2d used, rms %.1f mm, max %.1f mm, at the mean %.1f mm",
                  SMPL_JOINT_NAMES[j], cand.size, int((w > 0).sum()), 1000 * np.sqrt((e ** 2).mean()),
                  1000 * e.max(), 1000 * np.linalg.norm(mean_v[cand].T @ w - mean_j[j]))
    return reg, err


def _ranges(ids: np.ndarray) -> list[list[int]]:
    """Sorted ids as [start, stop) runs: which Anny vertices the skin keeps, compactly."""
    breaks = np.flatnonzero(np.diff(ids) != 1)
    starts = np.concatenate([[ids[0]], ids[breaks + 1]])
    stops = np.concatenate([ids[breaks] + 1, [ids[-1] + 1]])
    return [[int(a), int(b)] for a, b in zip(starts, stops)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT_DEFAULT)
    ap.add_argument("--samples", type=int, default=600)
    ap.add_argument("--betas", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--slab", type=float, default=0.06, help="J_regressor candidate slab half-width (m)")
    ap.add_argument("--candidates", type=int, default=400, help="J_regressor candidates per joint (max)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(message)s")
    torch.set_num_threads(max(1, min(4, os.cpu_count() or 1)))

    import anny

    model = anny.Anny()  # float64, local-ref, default phenotypes
    labels = list(model.bone_labels)
    faces_all = model.faces.numpy().astype(np.int64)
    V_all = model.template_vertices.shape[0]

    # Skin = the largest connected component (eyes and tongue are separate components).
    adj = coo_matrix((np.ones(faces_all.size), (faces_all.ravel(), np.roll(faces_all, 1, 1).ravel())),
                     shape=(V_all, V_all))
    _, comp = connected_components(adj, directed=False)
    skin_comp = np.bincount(comp).argmax()
    keep = np.flatnonzero(comp == skin_comp)
    remap = -np.ones(V_all, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    faces = remap[faces_all[np.all(comp[faces_all] == skin_comp, axis=1)]]
    log.info("mesh: %d of %d vertices kept (skin), %d faces", keep.size, V_all, faces.shape[0])

    phen = sample_phenotypes(model, args.samples, args.seed)
    verts, joints = run_anny(model, phen, args.batch)
    verts = anny_to_smpl_frame(verts[:, keep])
    joints = anny_to_smpl_frame(joints)
    heights = verts[:, :, 1].max(1) - verts[:, :, 1].min(1)
    root = joints[:, :1, :].copy()
    verts -= root
    joints -= root

    # Merged skinning weights.
    b2j = bone_to_joint(labels)
    W = np.zeros((V_all, 24))
    bw = model.vertex_bone_weights.numpy()
    bi = model.vertex_bone_indices.numpy()
    np.add.at(W, (np.repeat(np.arange(V_all), bw.shape[1]), b2j[bi].ravel()), bw.ravel())
    W = W[keep]
    W /= W.sum(axis=1, keepdims=True)

    # PCA of the shapes.
    N, V = verts.shape[:2]
    Xf = verts.reshape(N, -1)
    mean = Xf.mean(0)
    U, s, Vt = np.linalg.svd(Xf - mean, full_matrices=False)
    eig = s ** 2 / (N - 1)
    S = args.betas
    shapedirs = (Vt[:S] * np.sqrt(eig[:S])[:, None]).T.reshape(V, 3, S)
    # Deterministic signs: beta_0 > 0 is taller; the others make their largest displacement positive.
    coords = (Xf - mean) @ Vt[:S].T                                      # (N, S) sample coordinates
    for k in range(S):
        flip = (np.corrcoef(coords[:, k], heights)[0, 1] < 0) if k == 0 else \
            (shapedirs[:, :, k].ravel()[np.abs(shapedirs[:, :, k]).argmax()] < 0)
        if flip:
            shapedirs[:, :, k] *= -1
    kept = np.cumsum(eig) / eig.sum()
    v_template = mean.reshape(V, 3)
    log.info("PCA: %d betas keep %.5f of the shape variance (per beta: %s)", S, kept[S - 1],
             np.round(kept[:S], 5).tolist())

    reg, jerr = fit_joint_regressor(verts, joints, W, slab=args.slab, max_candidates=args.candidates)
    log.info("J_regressor: rms/max error over the samples per joint (mm): %s",
             {n: np.round(e * 1000, 1).tolist() for n, e in zip(SMPL_JOINT_NAMES, jerr)})
    j0 = reg @ v_template
    height0 = float(v_template[:, 1].max() - v_template[:, 1].min())
    log.info("beta=0 height %.4f m; sample heights mean %.4f sd %.4f", height0, heights.mean(), heights.std())

    import anny as _anny
    meta = {
        "format": "sportscap-smpl-npz",
        "description": "SMPL-format body model derived from Anny (NAVER LABS): neutral adult shape space, "
                       "24 SMPL joints, T-pose at zero pose, Y up, +Z forward, metres.",
        "anny_version": _anny.__version__,
        "generator": "scripts/make_default_body_model.py",
        "created_utc": utc_now(),
        "phenotype_sampling": {
            "n": N, "seed": args.seed,
            "distribution": "anny.shape_distribution.SimpleShapeDistribution (WHO-calibrated height/"
                            "weight/muscle/proportions given age), morphological age U(20, 65) years, "
                            "gender U(0, 1)",
            "height_m": {"mean": float(heights.mean()), "sd": float(heights.std()),
                         "min": float(heights.min()), "max": float(heights.max())},
            "phenotypes": {k: {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
                           for k, v in phen.items()},
        },
        "num_betas": S,
        "variance_kept_cumulative": [float(x) for x in kept[:S]],
        "variance_ratio_per_beta": [float(x) for x in (eig / eig.sum())[:S]],
        "betas_scale": "shapedirs[..., k] = sqrt(eigenvalue_k) * component_k: beta ~ N(0, 1) over the samples",
        "height_beta0_m": height0,
        "vertices_dropped": {"eyes_and_tongue": int(V_all - keep.size)},
        "anny_vertex_ids": _ranges(keep),
        "joint_regressor_error_mm": {n: {"rms": round(float(e[0] * 1000), 2), "max": round(float(e[1] * 1000), 2)}
                                     for n, e in zip(SMPL_JOINT_NAMES, jerr)},
        "joint_regressor": "non-negative, rows sum to 1, local: the skin cross-section at each joint "
                           "(vertices skinned to the joint or its parent within a slab across the bone); "
                           "fitted by least squares to Anny's bone-head joints over the sampled bodies",
        "tpose": "arms straight and horizontal, elbow hinge vertical, palms down; legs at "
                 f"{LEG_SPREAD_DEG} deg from vertical, soles flat; posed with Anny's own skinning",
        "bone_groups": {"central": BONE_GROUPS_CENTRAL, "sided": BONE_GROUPS_SIDED},
        "licence": LICENCE_TEXT,
    }
    arrays = {
        "v_template": v_template.astype(np.float32),
        "shapedirs": shapedirs.astype(np.float32),
        "J_regressor": reg.astype(np.float32),
        "weights": (W / W.sum(1, keepdims=True)).astype(np.float32),
        "kintree_table": np.stack([np.array(SMPL_PARENTS), np.arange(24)]).astype(np.int64),
        "f": faces.astype(np.int64),
        "joint_names": np.array(SMPL_JOINT_NAMES),
        "model_id": np.array("default-anny-smpl24"),
        "meta_json": np.array(json.dumps(meta, indent=1, sort_keys=True)),
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, buf.getvalue())
    log.info("wrote %s (%.2f MB); rest joints at beta=0:\n%s", args.out, len(buf.getvalue()) / 1e6,
             "\n".join(f"  {n:15s} {np.round(p, 3)}" for n, p in zip(SMPL_JOINT_NAMES, j0)))
    with zipfile.ZipFile(args.out) as z:
        for info in z.infolist():
            log.info("  %-22s %8.1f kB", info.filename, info.compress_size / 1e3)
    return 0


LICENCE_TEXT = (
    "Derived from Anny (https://github.com/naver/anny), Copyright (C) 2025 NAVER Corp., code licensed "
    "under the Apache License, Version 2.0 (http://www.apache.org/licenses/LICENSE-2.0). Anny's body "
    "assets come from MakeHuman / MPFB2, released under CC0 1.0 (public domain dedication); credit: "
    "the MakeHuman team. This file was generated from Anny with scripts/make_default_body_model.py and is "
    "distributed under the Apache License, Version 2.0; see body/data/NOTICE.md."
)

if __name__ == "__main__":
    sys.exit(main())
