"""Stage 1: subject calibration. Shape (betas) and latent marker placement from frames of all the subject's trials.

Unknowns: betas (S), each marker's slide on the skin (2 tangent coordinates at its anchor vertex) and its
height above the skin (pulled to the layout's distance with `skin_sigma_m`: wands and wrist bars sit
higher) and pose + trans of F selected frames. The frames are chosen after a quick track with the template
body: the static trial's first (when there is one), then farthest-point sampling in pose space among
well-covered frames of every trial (complete coverage is not required: missing markers are masked). Solve:
Gauss-Newton with the frame blocks eliminated (Schur complement onto the S + 3M globals); the global
Jacobian comes from central differences (a marker's placement moves only that marker, so the placement
columns of all markers cost six evaluations). Prior weights are annealed (cfg.anneal, MoSh++'s
x[1, .5, .25, .125]); between solves every marker is re-anchored to the vertex nearest its slid position,
so it can travel a few cm over a curved surface with the right skinning weights. Last, `placement_refits`
times, the trials are tracked as stage 2 tracks them and each marker's point re-solved with those poses
fixed (`fit.placement`): the placement stage 2 will use, fitted under stage 2's priors, from stage 2's key
frames of the trials (up to `refit_frames` frames) instead of 24 loosely posed ones.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial.distance import cdist

from core.threads import one_blas_thread
from fit import compiled_calibrate as cc
from fit.config import FitConfig
from fit.prior import PosePrior
from body.kinematics import BodyShape, build_marker_rig, vertex_normals
from body.rotations import rotmat_to_rotvec, rotvec_to_rotmat
from fit.placement import refit_placement
from fit.solver import _sub, assemble, robust_weights
from fit.track import markers, track_frames

__all__ = ["CalibrationInput", "SubjectCalibration", "calibrate_subject", "calibration_steps"]


@dataclass(frozen=True, eq=False)
class CalibrationInput:
    """One trial's markers in layout order: obs (T, M, 3) m NaN where missing, vis (T, M), times (T,) s."""

    obs: np.ndarray
    vis: np.ndarray
    times: np.ndarray
    is_static: bool = False


@dataclass(frozen=True, eq=False)
class SubjectCalibration:
    """A subject's body and marker placement, shared by all its trials.

    betas (S,); labels (M,); anchors (M,) vertex each marker is skinned like; points (M, 3) m rest-pose marker
    positions (shaped body); layout_vertex_ids (M,); skin_m (M,); drift_m (M,) how far the marker slid from its
    layout vertex (m) (skin_m is the fitted height above the skin); frames: (trial index, frame) pairs of the
    joint solve; residual_mm: median marker residual of the frames the placement was last solved on (the
    tracked frames of the re-solve, `fit.placement`; without one, the joint solve's frames); seconds: wall time.
    """

    betas: np.ndarray
    labels: tuple[str, ...]
    anchors: np.ndarray
    points: np.ndarray
    layout_vertex_ids: np.ndarray
    skin_m: np.ndarray
    drift_m: np.ndarray
    frames: tuple[tuple[int, int], ...]
    residual_mm: float
    seconds: float


def calibration_steps(num_trials: int, cfg: FitConfig) -> int:
    """The steps `calibrate_subject` reports: one quick track per trial, every Gauss-Newton iteration, then
    each placement re-solve."""
    return num_trials + len(cfg.anneal) * cfg.calib_iters + cfg.placement_refits


def _tangent_basis(n: np.ndarray) -> np.ndarray:
    """(M, 3, 2) orthonormal tangent vectors for unit normals n (M, 3)."""
    helper = np.where(np.abs(n[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2], axis=2)


def _select_frames(inputs, tracks, cfg: FitConfig) -> list[tuple[int, int]]:
    cands, feats = [], []
    first = []
    for i, (inp, tr) in enumerate(zip(inputs, tracks)):
        ok = np.flatnonzero(tr.valid)
        if len(ok) == 0:
            continue
        cover = inp.vis[ok].sum(axis=1)
        good = ok[cover >= 0.9 * cover.max()]
        theta = rotmat_to_rotvec(tr.R[good])[:, 1:].reshape(len(good), -1)
        if inp.is_static and not first:
            first.append(len(cands))
        cands.extend((i, int(f)) for f in good)
        feats.append(theta)
    if not cands:
        return []
    X = np.concatenate(feats)
    pick = first or [0]
    d = np.linalg.norm(X - X[pick[0]], axis=1)
    while len(pick) < min(cfg.calib_frames, len(cands)):
        k = int(np.argmax(d))
        if d[k] <= 0:
            break
        pick.append(k)
        d = np.minimum(d, np.linalg.norm(X - X[k], axis=1))
    return [cands[k] for k in pick]


def calibrate_subject(
    shape: BodyShape,
    inputs: list[CalibrationInput],
    labels: tuple[str, ...],
    layout_vertex_ids: np.ndarray,
    skin_m: np.ndarray,
    prior: PosePrior,
    cfg: FitConfig,
    progress: Callable[[int, int], None] | None = None,
) -> SubjectCalibration:
    """Fit betas, marker placement and F frames' poses; see the module docstring.
    progress(done, total): after each trial's quick track and each Gauss-Newton iteration (`calibration_steps`)."""
    # One BLAS thread: the products and solves here are small (24 frames x 75 x 133); threaded OpenBLAS made
    # them 10-40x slower on the shared 2-core machine (its threads spin against the fitter's own).
    with one_blas_thread():
        return _calibrate(shape, inputs, labels, layout_vertex_ids, skin_m, prior, cfg, progress)


def _calibrate(shape, inputs, labels, layout_vertex_ids, skin_m, prior, cfg, progress):
    t_start = time.perf_counter()
    total_steps = calibration_steps(len(inputs), cfg)
    done = 0

    def advance() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total_steps)
    S = shape.num_betas
    M = len(labels)
    lay = np.asarray(layout_vertex_ids, dtype=np.int64)
    skin = np.asarray(skin_m, dtype=np.float64)
    betas = np.zeros(S)
    anchors = lay.copy()
    tang = np.zeros((M, 3))  # tangent slide (2) and change of the skin distance (1), metres

    def geometry_at(anchors, normals):
        """(geometry, tangent bases (M, 3, 2), normals (M, 3), shape rows (M, 3, S)) for markers skinned like
        `anchors` on a mesh with these vertex normals: geometry(b, t) -> rest marker points, their surface
        points (M, 3) and the bases, for betas b and placement t (M, 3); the bases and rows gathered once."""
        nrm = normals[anchors]
        basis = _tangent_basis(nrm)
        vt, sd = shape.model.v_template[anchors], np.asarray(shape.model.shapedirs)[anchors, :, :S]

        def geometry(b, t):
            surf = vt + sd @ b + np.einsum("mct,mt->mc", basis, t[:, :2])  # = shape.rest_vertices(b, anchors) + slide
            return surf + (skin + t[:, 2])[:, None] * nrm, surf, basis

        return geometry, basis, nrm, sd

    use_compiled = cfg.solver == "compiled"
    vt_lay, sd_lay = shape.model.v_template[lay], np.asarray(shape.model.shapedirs)[lay, :, :S]

    def at_layout(b):
        """shape.rest_vertices(b, lay) (M, 3), its gathers done once (the same sums)."""
        return vt_lay + sd_lay @ b
    _normals_memo: list = []

    def normals_of(b):
        """Vertex normals of the mesh shaped by b; the last is kept (an anneal step starts where the last ended)."""
        if not (_normals_memo and np.array_equal(_normals_memo[0], b)):
            v = shape.rest_vertices(b)
            nv = (cc.vertex_normals(v, shape.model.faces) if use_compiled
                  else vertex_normals(v, shape.model.faces))
            _normals_memo[:] = [b.copy(), nv]
        return _normals_memo[1]

    # Quick track of every trial with the template body (subsampled to <= ~300 frames each).
    normals = normals_of(betas)
    pts, _, _ = geometry_at(anchors, normals)[0](betas, tang)
    rig = build_marker_rig(shape, betas, anchors, pts)
    tracks, subs = [], []
    # the quick track only picks and seeds calibration frames on the template body: no restarts there
    quick = dataclasses.replace(cfg, key_stride=8, refine_iters=0, restart_out_of_range=False)
    for inp in inputs:
        step = max(1, int(np.ceil(len(inp.times) / 300)))
        idx = np.arange(0, len(inp.times), step)
        # keys 8 subsampled frames apart (0.3-1.2 s) on the template body: most are lost and solved cold, so
        # their cold starts are solved up front, side by side (the same track)
        tr = track_frames(rig, inp.obs[idx], inp.vis[idx], inp.times[idx], prior, quick, cold_ahead=True)
        tracks.append(tr)
        subs.append(idx)
        advance()
    picks = _select_frames(inputs, tracks, cfg)
    if not picks:
        raise ValueError("no frame has enough markers for calibration")
    frames = tuple((i, int(subs[i][k])) for i, k in picks)
    R = np.stack([tracks[i].R[k] for i, k in picks])
    tr = np.stack([tracks[i].trans[k] for i, k in picks])
    obs = np.stack([inputs[i].obs[f] for i, f in frames])
    vis = np.stack([inputs[i].vis[f] for i, f in frames])
    obs0 = np.where(vis[..., None], obs, 0.0)
    F, J = R.shape[:2]
    n = 3 * J + 3
    G = S + 3 * M
    inv_s2 = 1.0 / cfg.data_sigma_m ** 2
    sub = _sub(prior)
    diag = np.arange(n)

    def total(rig, R, tr, w, betas, tang, surf, lay_pts, a):
        if use_compiled:
            c = float(np.sum(cc.costs(lay_a, rig, R, tr, obs0, vis, w, prior, cfg, a)))
        else:
            x = markers(rig, R, tr, cfg)
            r = np.where(vis[..., None], x - obs0, 0.0)
            c = np.einsum("fm,fmc,fmc->", w * inv_s2, r, r)
            theta = rotmat_to_rotvec(R)[:, 1:]
            d = theta - sub.mean
            c += a * cfg.pose_prior_weight * np.einsum("fji,jik,fjk->", d, sub.precision, d)
        c += a * cfg.betas_weight * betas @ betas
        c += a * np.sum((surf - lay_pts) ** 2) / cfg.drift_sigma_m ** 2
        return c + np.sum(tang[:, 2] ** 2) / cfg.skin_sigma_m ** 2

    def reference_system(betas, anchors, tang, geometry, pts, R, tr, a):
        """The numpy reference: frame blocks from fit.solver.assemble, the global Jacobian by central
        differences."""
        rig = build_marker_rig(shape, betas, anchors, pts)
        x = markers(rig, R, tr, cfg)
        res = np.linalg.norm(np.where(vis[..., None], x - obs0, 0.0), axis=-1)
        w = robust_weights(res, vis, cfg.robust_sigma_m, rig.neighbors)
        wd = w * inv_s2
        H, g, _, r = assemble(rig, R, tr, obs0, vis, wd, sub, cfg, np.full(F, a), None)
        # Dense frame Jacobian (F, 3M, n) for the cross terms with the globals.
        Ju = np.zeros((F, M, 3, n))
        _, bones = rig.forward(R, tr, with_bones=True)
        for mids, ids, jac in rig.jacobian_blocks(bones):
            Ju[:, mids[:, None, None], np.arange(3)[None, :, None], ids[None, None, :]] = jac
        # Global Jacobian (F, M, 3, G) by central differences.
        Jg = np.zeros((F, M, 3, G))
        eps_b, eps_t = 1e-3, 1e-4
        for s in range(S):
            e = np.zeros(S)
            e[s] = eps_b
            xs = []
            for sign in (1.0, -1.0):
                p2, _, _ = geometry(betas + sign * e, tang)
                rg = dataclasses.replace(rig, rest_joints=shape.rest_joints(betas + sign * e), points=p2)
                xs.append(markers(rg, R, tr, cfg))
            Jg[..., s] = (xs[0] - xs[1]) / (2 * eps_b)
        for c in range(3):
            e = np.zeros((M, 3))
            e[:, c] = eps_t
            rp = dataclasses.replace(rig, points=geometry(betas, tang + e)[0])
            rm = dataclasses.replace(rig, points=geometry(betas, tang - e)[0])
            xp, xm = markers(rp, R, tr, cfg), markers(rm, R, tr, cfg)
            dx = (xp - xm) / (2 * eps_t)                       # (F, M, 3): marker m w.r.t. its own t_c
            Jg[:, np.arange(M), :, S + 3 * np.arange(M) + c] = np.swapaxes(dx, 0, 1)
        Ju = Ju.reshape(F, 3 * M, n)
        Jg = Jg.reshape(F, 3 * M, G)
        wr = np.repeat(wd, 3, axis=1)
        # matmul (BLAS), not three-operand einsum: the same sums, ~20x faster at these sizes
        Jgw = Jg * wr[..., None]
        Hug = np.matmul(np.swapaxes(Ju, 1, 2), Jgw)
        Hgg = Jgw.reshape(-1, G).T @ Jg.reshape(-1, G)
        gg = Jgw.reshape(-1, G).T @ r.reshape(-1)
        return rig, H, g, r, w, Hug, Hgg, gg

    for a in cfg.anneal:
        normals = normals_of(betas)
        lam = 1e-3
        # held for the anneal step: anchors, normals, tangent bases (so the rig's skinning and the placement
        # directions), and the shape directions at the anchors
        geometry, basis_a, nrm_a, sd = geometry_at(anchors, normals)
        if use_compiled:
            cols = np.concatenate([basis_a, nrm_a[:, :, None]], axis=2)
            rig_a = build_marker_rig(shape, betas, anchors, geometry(betas, tang)[0])
            lay_a = cc.layout(rig_a)
        for _ in range(cfg.calib_iters):
            pts, surf, basis = geometry(betas, tang)
            lay_pts = at_layout(betas)
            if use_compiled:
                rig = dataclasses.replace(rig_a, rest_joints=shape.rest_joints(betas), points=pts)
                H, g, r, w, Hug, Hgg, gg = cc.system(lay_a, rig, R, tr, obs0, vis, sd, cols, shape.joints_dirs,
                                                      prior, cfg, a)
            else:
                rig, H, g, r, w, Hug, Hgg, gg = reference_system(betas, anchors, tang, geometry, pts, R, tr, a)
            # priors on the globals
            Hgg[np.arange(S), np.arange(S)] += a * cfg.betas_weight
            gg[:S] += a * cfg.betas_weight * betas
            drift = surf - lay_pts                                 # (M, 3)
            ds = a / cfg.drift_sigma_m ** 2
            for c in range(2):
                col = S + 3 * np.arange(M) + c
                gg[col] += ds * np.einsum("mk,mk->m", basis[:, :, c], drift)
            bb = np.einsum("mkc,mkd->mcd", basis, basis)
            for c in range(2):
                for d2 in range(2):
                    Hgg[S + 3 * np.arange(M) + c, S + 3 * np.arange(M) + d2] += ds * bb[:, c, d2]
            # skin distance: pulled to the layout's value (markers on wands / wrist bars sit higher)
            ks = 1.0 / cfg.skin_sigma_m ** 2
            col = S + 3 * np.arange(M) + 2
            gg[col] += ks * tang[:, 2]
            Hgg[col, col] += ks
            cost0 = total(rig, R, tr, w, betas, tang, surf, lay_pts, a)
            for _attempt in range(4):
                Hf = H.copy()
                Hf[:, diag, diag] *= 1.0 + lam
                Hf[:, diag, diag] += 1e-9
                A = Hgg * 1.0
                A[np.arange(G), np.arange(G)] *= 1.0 + lam
                A[np.arange(G), np.arange(G)] += 1e-9
                step = cc.schur_step(Hf, g, Hug, A, gg, lay_a.elim) if use_compiled else None
                if step is not None:
                    dg, du = step
                else:
                    Hinv_ug = np.linalg.solve(Hf, np.concatenate([Hug, g[..., None]], axis=2))
                    A -= Hug.reshape(-1, G).T @ Hinv_ug[..., :G].reshape(-1, G)
                    bg = gg - np.einsum("fik,fi->k", Hug, Hinv_ug[..., G])
                    dg = -np.linalg.solve(A, bg)
                    du = -(Hinv_ug[..., G] + np.einsum("fik,k->fi", Hinv_ug[..., :G], dg))
                b2, t2 = betas + dg[:S], tang + dg[S:].reshape(M, 3)
                t2[:, 2] = np.maximum(t2[:, 2], -skin)
                R2 = R @ rotvec_to_rotmat(du[:, : 3 * J].reshape(F, J, 3))
                tr2 = tr + du[:, 3 * J:]
                p2, s2, _ = geometry(b2, t2)
                rig2 = dataclasses.replace(rig, rest_joints=shape.rest_joints(b2), points=p2)
                cost1 = total(rig2, R2, tr2, w, b2, t2, s2, at_layout(b2), a)
                if cost1 <= cost0:
                    betas, tang, R, tr = b2, t2, R2, tr2
                    lam = max(lam / 3.0, 1e-7)
                    break
                lam = min(lam * 5.0, 1e4)
            advance()
        # Re-anchor each marker to the vertex nearest its slid surface point.
        _, surf, _ = geometry(betas, tang)
        verts = shape.rest_vertices(betas)
        new = np.argmin(cdist(surf, verts, "sqeuclidean"), axis=1)  # no (M, V, 3) temporary: 12 ms -> 1
        normals = normals_of(betas)
        basis = _tangent_basis(normals[new])
        tang = np.concatenate([np.einsum("mct,mc->mt", basis, surf - verts[new]), tang[:, 2:]], axis=1)
        anchors = new

    geometry, _, nrm, _ = geometry_at(anchors, normals_of(betas))
    pts, surf, _ = geometry(betas, tang)
    rig = build_marker_rig(shape, betas, anchors, pts)
    residual = float(np.median(np.linalg.norm(rig.forward(R, tr) - obs0, axis=-1)[vis]) * 1000)
    # the placement re-solved from the trials tracked as stage 2 tracks them (fit.placement); the stage-1
    # point counts as much as the calibration frames that saw the marker
    seen = np.maximum(vis.sum(axis=0), 1).astype(np.float64)
    for _ in range(cfg.placement_refits):
        new, residual = refit_placement(rig, [i.obs for i in inputs], [i.vis for i in inputs],
                                        [i.times for i in inputs], prior, cfg, seen)
        rig = dataclasses.replace(rig, points=new)
        advance()
    # what the re-solve moved, split along the anchor's normal (height above the skin) and across it (slide)
    moved = rig.points - pts
    up = np.einsum("mc,mc->m", moved, nrm)
    surf = surf + moved - up[:, None] * nrm
    drift = np.linalg.norm(surf - at_layout(betas), axis=1)
    return SubjectCalibration(
        betas=betas, labels=tuple(labels), anchors=anchors, points=rig.points, layout_vertex_ids=lay,
        skin_m=skin + tang[:, 2] + up, drift_m=drift, frames=frames, residual_mm=residual,
        seconds=time.perf_counter() - t_start,
    )
