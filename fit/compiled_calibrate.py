"""Compiled (numba) kernels of stage 1 (`fit.calibrate`): the normal equations of one Gauss-Newton iteration and
the cost that prices its step, frame by frame in compiled code, and the shaped mesh's vertex normals.

What the numpy reference builds with many small array calls and 26 extra forward passes per iteration (the
central differences of the global Jacobian), `system` builds in one pass over frames and markers:
- the frame blocks H (F, n, n), g (F, n) (data term with the robust weights, pose prior and limits), the same
  analytic pose Jacobian as `body.kinematics.MarkerRig.jacobian_blocks`;
- the cross blocks Hug (F, n, G) and the global blocks (betas, and each marker's 3 placement coordinates) from
  the analytic global Jacobian. Within an anneal step the markers' rest positions are affine in (betas,
  placement) (normals, tangent bases and anchors are held) and the skinned markers are affine in the rest
  joints and rest positions, so the central differences of the reference are this Jacobian up to rounding:
    dx_m/dbetas     = A_m shapedirs[anchor_m] + sum_a W_ma (P_a - Rw_a) joints_dirs_a
    dx_m/dplacement = A_m [tangent_1, tangent_2, normal]_m
  with A_m = sum_k w_mk Rw_k (the marker's blended world rotation), P_a the world rotation of a's parent
  (identity for the root) and W_ma the marker's skinning weight on a and the bones below it.
`schur_step` eliminates the frame blocks with the tracker's sparse Cholesky (leaves first: a joint's row holds
its chain only), the Schur complement's product over frames stays one BLAS call (one thread). The system and
the eliminations run frames side by side on numba's threads (24 frames of ~60 us each: worth waking them;
on the calling thread alone the joint solve left the second core idle).
Kernels are cached on disk (`cache=True`; see `fit.compiled` for where numba writes).
"""
from __future__ import annotations

import time
import weakref

import numpy as np
from numba import njit, prange

# fit.compiled's per-frame kernels (forward pass, robust weights, prior); importing it also points numba's cache
# at a writable folder when the install is read-only
from fit.compiled import (_back_sub, _c, _chol_factor, _forward, _forward_sub, _lever, _packed, _prior,
                          _prior_arrays, _robust, toy_rig)

__all__ = ["system", "schur_step", "costs", "vertex_normals", "warm_up"]

_NB = dict(cache=True, fastmath=False, nogil=True)


@njit(**_NB)
def _system_one(Rl, t, obs, vis, order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, sd,
                cols, jd, nb, has_nb, sigma, inv_s2, mean, prec, lo, hi, sw, lw,
                H, g, r, w, Hug, Hbb, Hbt, Htt, gb, gt):
    J = Rl.shape[0]
    M, K = bones.shape
    S = sd.shape[2]
    n = 3 * J + 3
    Rw = np.empty((J, 3, 3))
    pw = np.empty((J, 3))
    y = np.empty((M, K, 3))
    x = np.empty((M, 3))
    _forward(Rl, t, order, parents, rest, points, bones, bone_w, posedirs, Rw, pw, y, x)
    res = np.empty(M)
    for m in range(M):
        s = 0.0
        for c in range(3):
            v = x[m, c] - obs[m, c] if vis[m] else 0.0
            r[m, c] = v
            s += v * v
        res[m] = np.sqrt(s)
    _robust(res, vis, sigma, nb, has_nb, w)
    H[:, :] = 0.0
    g[:] = 0.0
    Hug[:, :] = 0.0
    Hbb[:, :] = 0.0
    Hbt[:, :, :] = 0.0
    Htt[:, :, :] = 0.0
    gb[:] = 0.0
    gt[:, :] = 0.0
    # (P_a - Rw_a) joints_dirs_a: how the rest joints' shape dependence moves a point skinned below joint a
    Q = np.zeros((J, 3, S))
    for a in range(J):
        p = parents[a]
        for i in range(3):
            for k in range(3):
                P = (Rw[p, i, k] if p >= 0 else (1.0 if i == k else 0.0)) - Rw[a, i, k]
                if P != 0.0:
                    for s in range(S):
                        Q[a, i, s] += P * jd[a, k, s]
    A_max = act.shape[1]
    Ju = np.zeros((3, n))          # one marker's pose Jacobian (only its active columns are written / read)
    idx = np.empty(3 * A_max + 3, dtype=np.int64)
    Jg = np.empty((3, S + 3))      # one marker's global Jacobian: betas, then its own 3 placement coordinates
    Am = np.empty((3, 3))
    cvec = np.empty((1, 3))
    for m in range(M):
        wd = w[m] * inv_s2
        if not vis[m] or wd == 0.0:
            continue
        na = nact[m]
        for ai in range(na):
            a = act[m, ai]
            _lever(coef, y, W, pw, m, ai, a, K, cvec, 0)
            for i in range(3):  # column i of Rw_a crossed with c
                e0 = Rw[a, 0, i]
                e1 = Rw[a, 1, i]
                e2 = Rw[a, 2, i]
                Ju[0, 3 * a + i] = e1 * cvec[0, 2] - e2 * cvec[0, 1]
                Ju[1, 3 * a + i] = e2 * cvec[0, 0] - e0 * cvec[0, 2]
                Ju[2, 3 * a + i] = e0 * cvec[0, 1] - e1 * cvec[0, 0]
                idx[3 * ai + i] = 3 * a + i
        for i in range(3):
            for c in range(3):
                Ju[c, 3 * J + i] = 1.0 if c == i else 0.0
            idx[3 * na + i] = 3 * J + i
        nidx = 3 * na + 3
        # global Jacobian
        for i in range(3):
            for k in range(3):
                v = 0.0
                for kk in range(K):
                    v += bone_w[m, kk] * Rw[bones[m, kk], i, k]
                Am[i, k] = v
        for i in range(3):
            for s in range(S):
                v = Am[i, 0] * sd[m, 0, s] + Am[i, 1] * sd[m, 1, s] + Am[i, 2] * sd[m, 2, s]
                for ai in range(na):
                    v += W[m, ai] * Q[act[m, ai], i, s]
                Jg[i, s] = v
            for c in range(3):
                Jg[i, S + c] = Am[i, 0] * cols[m, 0, c] + Am[i, 1] * cols[m, 1, c] + Am[i, 2] * cols[m, 2, c]
        r0 = r[m, 0]
        r1 = r[m, 1]
        r2 = r[m, 2]
        for ii in range(nidx):
            u = idx[ii]
            j0 = Ju[0, u] * wd
            j1 = Ju[1, u] * wd
            j2 = Ju[2, u] * wd
            g[u] += j0 * r0 + j1 * r1 + j2 * r2
            for jj in range(nidx):
                v = idx[jj]
                H[u, v] += j0 * Ju[0, v] + j1 * Ju[1, v] + j2 * Ju[2, v]
            for s in range(S):
                Hug[u, s] += j0 * Jg[0, s] + j1 * Jg[1, s] + j2 * Jg[2, s]
            for c in range(3):
                Hug[u, S + 3 * m + c] += j0 * Jg[0, S + c] + j1 * Jg[1, S + c] + j2 * Jg[2, S + c]
        for s in range(S + 3):
            j0 = Jg[0, s] * wd
            j1 = Jg[1, s] * wd
            j2 = Jg[2, s] * wd
            gv = j0 * r0 + j1 * r1 + j2 * r2
            if s < S:
                gb[s] += gv
                for s2 in range(S):
                    Hbb[s, s2] += j0 * Jg[0, s2] + j1 * Jg[1, s2] + j2 * Jg[2, s2]
                for c in range(3):
                    Hbt[s, m, c] += j0 * Jg[0, S + c] + j1 * Jg[1, S + c] + j2 * Jg[2, S + c]
            else:
                gt[m, s - S] += gv
                for c in range(3):
                    Htt[m, s - S, c] += j0 * Jg[0, S + c] + j1 * Jg[1, S + c] + j2 * Jg[2, S + c]
    _prior(Rl, mean, prec, lo, hi, sw, lw, H, g, True)


@njit(parallel=True, **_NB)
def _system_all(R, trans, obs, vis, order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, sd,
                cols, jd, nb, has_nb, sigma, inv_s2, mean, prec, lo, hi, sw, lw,
                H, g, r, w, Hug, Hbb, Hbt, Htt, gb, gt):
    for f in prange(R.shape[0]):  # frames side by side: each writes its own blocks, summed afterwards in order
        _system_one(R[f], trans[f], obs[f], vis[f], order, parents, rest, points, bones, bone_w, posedirs, act,
                    nact, coef, W, sd, cols, jd, nb, has_nb, sigma, inv_s2, mean, prec, lo, hi, sw, lw,
                    H[f], g[f], r[f], w[f], Hug[f], Hbb[f], Hbt[f], Htt[f], gb[f], gt[f])


@njit(**_NB)
def _eliminate_one(H, elim, U, pp, Hug, g, Zu, zg):
    """One frame block of `schur_step`: P H P^T = U^T U (`fit.compiled._chol_factor`, leaves first), then
    U^T [Zu | zg] = P [Hug | g]: a row of U holds its joint's chain only, so each step updates a few rows.
    False: H not positive definite."""
    if not _chol_factor(H, elim, U, pp):
        return False
    perm, pc, pn = elim[0], elim[1], elim[2]
    n, G = Hug.shape
    for i in range(n):
        pi = perm[i]
        for c in range(G):
            Zu[i, c] = Hug[pi, c]
        zg[i] = g[pi]
    for k in range(n):
        d = U[k, k]
        cnt = pn[k]
        zk = Zu[k]
        for c in range(G):
            zk[c] /= d
        for a in range(cnt):  # whole rows: contiguous, vectorized (skipping zeros column by column was slower)
            i = pc[k, a]
            u = U[k, i]
            zi = Zu[i]
            for c in range(G):
                zi[c] -= u * zk[c]
    _forward_sub(U, pc, pn, zg)
    return True


@njit(parallel=True, **_NB)
def _eliminate_all(H, elim, U, pp, Hug, g, Zu, zg, ok):
    for f in prange(H.shape[0]):
        ok[f] = _eliminate_one(H[f], elim, U[f], pp[f], Hug[f], g[f], Zu[f], zg[f])


@njit(**_NB)
def _back_all(U, elim, v, du):
    """du[f] = -P^T U^-1 v[f] per frame (v overwritten); on the calling thread (microseconds of work)."""
    perm, pc, pn = elim[0], elim[1], elim[2]
    F, n = v.shape
    for f in range(F):
        _back_sub(U[f], pc, pn, v[f])
        for i in range(n):
            du[f, perm[i]] = -v[f, i]


@njit(**_NB)
def _costs_all(R, trans, obs, vis, w, order, parents, rest, points, bones, bone_w, posedirs, inv_s2,
               mean, prec, lo, hi, sw, out):
    """(F,) data cost with fixed weights + the pose prior (no limits), as fit.calibrate's `total` per frame."""
    for f in range(R.shape[0]):
        J = R.shape[1]
        M, K = bones.shape
        Rw = np.empty((J, 3, 3))
        pw = np.empty((J, 3))
        y = np.empty((M, K, 3))
        x = np.empty((M, 3))
        _forward(R[f], trans[f], order, parents, rest, points, bones, bone_w, posedirs, Rw, pw, y, x)
        c = 0.0
        for m in range(M):
            if vis[f, m]:
                d0 = x[m, 0] - obs[f, m, 0]
                d1 = x[m, 1] - obs[f, m, 1]
                d2 = x[m, 2] - obs[f, m, 2]
                c += w[f, m] * inv_s2 * (d0 * d0 + d1 * d1 + d2 * d2)
        Hd = np.empty((1, 1))
        gd = np.empty(1)
        out[f] = c + _prior(R[f], mean, prec, lo, hi, sw, 0.0, Hd, gd, False)


@njit(**_NB)
def _normals(v, faces, out):
    """Area-weighted vertex normals (body.kinematics.vertex_normals): the face normals added corner by corner
    in the same order as its np.add.at, then normalised."""
    V = v.shape[0]
    F = faces.shape[0]
    fn = np.empty((F, 3))
    for f in range(F):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        u0, u1, u2 = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        w0, w1, w2 = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        fn[f, 0] = u1 * w2 - u2 * w1
        fn[f, 1] = u2 * w0 - u0 * w2
        fn[f, 2] = u0 * w1 - u1 * w0
    out[:, :] = 0.0
    for k in range(3):
        for f in range(F):
            i = faces[f, k]
            out[i, 0] += fn[f, 0]
            out[i, 1] += fn[f, 1]
            out[i, 2] += fn[f, 2]
    for i in range(V):
        nrm = np.sqrt(out[i, 0] * out[i, 0] + out[i, 1] * out[i, 1] + out[i, 2] * out[i, 2])
        if nrm > 0:
            out[i, 0] /= nrm
            out[i, 1] /= nrm
            out[i, 2] /= nrm


# ------------------------------------------------------------------------------------------ python side
class _Layout:
    """The parts of a rig that depend on its anchors only (bones, weights, active joints, neighbours), packed
    for the kernels; stage 1 builds one per anchor set and swaps rest joints and points per iteration. The
    arrays are fit.compiled's packing of the same rig (`_Packed`, its Jacobian layout included)."""

    def __init__(self, rig):
        pk = _packed(rig)
        self.order, self.parents, self.bones, self.bone_w, self.posedirs = (pk.order, pk.parents, pk.bones,
                                                                             pk.bone_w, pk.posedirs)
        jac = pk.jac()
        self.act, self.nact, self.coef, self.W, _pairs, self.nb, self.has_nb = jac[:7]
        self.elim = jac[7:]                                # the frame blocks' Cholesky pattern

    def kin(self, rig):
        return (self.order, self.parents, _c(rig.rest_joints), _c(rig.points), self.bones, self.bone_w,
                self.posedirs)


_LAYOUTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def layout(rig) -> _Layout:
    """The packed anchor-dependent arrays of `rig` (cached while the rig lives)."""
    lay = _LAYOUTS.get(rig)
    if lay is None:
        lay = _LAYOUTS[rig] = _Layout(rig)
    return lay


def system(lay: _Layout, rig, R, trans, obs0, vis, sd, cols, joints_dirs, prior, cfg, a):
    """One Gauss-Newton system of stage 1 at (R, trans) with the rig's betas and points.

    lay: `layout(rig0)` of a rig with the same anchors; sd (M, 3, S) shapedirs at the anchors; cols (M, 3, 3)
    the placement directions (tangent 1, tangent 2, normal); joints_dirs (J, 3, S); a: the anneal factor.
    Returns H (F, n, n), g (F, n), r (F, M, 3), w (F, M) robust weights, Hug (F, n, G), Hgg (G, G), gg (G,)
    with G = S + 3M: the data term (weights w / data_sigma^2), pose prior (x a) and limits, no global priors.
    """
    F, J = R.shape[:2]
    M = vis.shape[1]
    S = sd.shape[2]
    n, G = 3 * J + 3, S + 3 * M
    H = np.empty((F, n, n))
    g = np.empty((F, n))
    r = np.empty((F, M, 3))
    w = np.empty((F, M))
    Hug = np.empty((F, n, G))
    Hbb = np.empty((F, S, S))
    Hbt = np.empty((F, S, M, 3))
    Htt = np.empty((F, M, 3, 3))
    gb = np.empty((F, S))
    gt = np.empty((F, M, 3))
    _system_all(_c(R), _c(trans), _c(obs0), _c(vis, np.bool_), *lay.kin(rig), lay.act, lay.nact, lay.coef, lay.W, _c(sd),
                _c(cols), _c(joints_dirs), lay.nb, lay.has_nb, float(cfg.robust_sigma_m),
                1.0 / cfg.data_sigma_m ** 2, *_prior_arrays(prior), float(a * cfg.pose_prior_weight),
                float(cfg.limit_weight), H, g, r, w, Hug, Hbb, Hbt, Htt, gb, gt)
    Hgg = np.zeros((G, G))
    gg = np.zeros(G)
    Hgg[:S, :S] = Hbb.sum(axis=0)
    Hbt_s = Hbt.sum(axis=0).reshape(S, 3 * M)
    Hgg[:S, S:] = Hbt_s
    Hgg[S:, :S] = Hbt_s.T
    tt = Htt.sum(axis=0)                                           # (M, 3, 3): a marker's own placement block
    i = S + 3 * np.arange(M)[:, None, None] + np.arange(3)[None, :, None]
    j = S + 3 * np.arange(M)[:, None, None] + np.arange(3)[None, None, :]
    Hgg[i, j] = tt
    gg[:S] = gb.sum(axis=0)
    gg[S:] = gt.sum(axis=0).reshape(-1)
    return H, g, r, w, Hug, Hgg, gg


def schur_step(Hf, g, Hug, A, gg, elim):
    """The damped Gauss-Newton step (dg (G,), du (F, n)) of the frame-blocked system [Hf Hug; Hug^T A], or None
    when a frame block is not positive definite (then the caller's LU path solves it).

    Per frame, side by side: P Hf P^T = U^T U (the tracker's sparse Cholesky; elim: `layout(rig).elim`, or
    `fit.compiled.elimination` of the frame blocks' pattern) and Z = U^-T P [Hug | g]; the Schur complement
    A - sum Z_u^T Z_u is one symmetric product over all frames, and du = -P^T U^-1 (z_g + Z_u dg)."""
    F, n = g.shape
    G = gg.shape[0]
    U = np.empty((F, n, n))
    pp = np.empty((F, 3, n))
    Zu = np.empty((F, n, G))
    zg = np.empty((F, n))
    ok = np.empty(F, dtype=np.bool_)
    _eliminate_all(_c(Hf), elim, U, pp, _c(Hug), _c(g), Zu, zg, ok)
    if not ok.all():
        return None
    Zf = Zu.reshape(-1, G)
    S = A - Zf.T @ Zf
    dg = -np.linalg.solve(S, gg - Zf.T @ zg.reshape(-1))
    v = zg + (Zf @ dg).reshape(F, n)
    du = np.empty((F, n))
    _back_all(U, elim, v, du)
    return dg, du


def costs(lay: _Layout, rig, R, trans, obs0, vis, w, prior, cfg, a) -> np.ndarray:
    """(F,) per-frame data cost (fixed weights w (F, M)) + a x pose prior, as `fit.calibrate`'s cost."""
    out = np.empty(R.shape[0])
    _costs_all(_c(R), _c(trans), _c(obs0), _c(vis, np.bool_), _c(w), *lay.kin(rig), 1.0 / cfg.data_sigma_m ** 2,
               *_prior_arrays(prior), float(a * cfg.pose_prior_weight), out)
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """`body.kinematics.vertex_normals`, compiled: (V, 3) unit area-weighted normals."""
    out = np.empty((len(vertices), 3))
    _normals(_c(vertices), _c(faces, np.int64), out)
    return out


def kernels() -> tuple:
    """The compiled functions of this module (see `fit.compiled.kernels`)."""
    return (_system_all, _costs_all, _normals, _eliminate_all, _back_all)


def warm_up() -> float:
    """Compile (or load from numba's disk cache) the stage-1 kernels on a tiny toy body; returns the seconds."""
    from fit.config import FitConfig
    from fit.prior import default_pose_prior

    t0 = time.perf_counter()
    toy, shape, ids, rig = toy_rig()
    S = shape.num_betas
    J, M = rig.num_joints, len(ids)
    prior, cfg = default_pose_prior(J), FitConfig()
    R = np.broadcast_to(np.eye(3), (2, J, 3, 3)).copy()
    tr = np.zeros((2, 3))
    obs = rig.forward(R, tr)
    vis = np.ones((2, M), dtype=bool)
    lay = layout(rig)
    sd = np.asarray(toy.shapedirs)[ids]
    cols = np.zeros((M, 3, 3))
    H, g, _, w, Hug, Hgg, gg = system(lay, rig, R, tr, obs, vis, sd, cols, shape.joints_dirs, prior, cfg, 1.0)
    G = len(gg)
    schur_step(H + np.eye(H.shape[1]), g, Hug, Hgg + np.eye(G), gg, lay.elim)
    costs(lay, rig, R, tr, obs, vis, w, prior, cfg, 1.0)
    vertex_normals(shape.rest_vertices(np.zeros(S)), np.asarray(toy.faces))
    return time.perf_counter() - t0
