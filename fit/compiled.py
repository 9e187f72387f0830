"""Compiled (numba) twin of `fit.solver.solve_frames`: the same Levenberg-Marquardt, frame by frame.

The numpy solver spends its time on numpy call overhead over small batched arrays (a 41-marker frame is a
(75, 75) system); here each frame runs its whole LM loop in compiled code: forward kinematics at the markers,
the analytic Jacobian marker by marker (only the joints that move it), robust weights (the same median and
neighbour rules), prior + limits, temporal term, and a Cholesky solve of the damped normal equations on the
pattern the rig fixes (`elimination`: a joint couples only to the joints on its chains, so the factor stays
sparse when the leaves are eliminated first). Frames are independent: `prange` spreads them over the threads and every
frame's arithmetic is the same whichever thread runs it, so results do not depend on the thread count.

The numpy solver stays the reference (`FitConfig.solver = "numpy"`); `tests/fit/test_compiled_solver.py`
checks the two agree (poses 1e-6 rad, costs 1e-9 relative). Compiled functions are cached on disk
(`cache=True`): numba writes next to this file when it can, else under NUMBA_CACHE_DIR or the user's cache
folder, so only the first process on a machine compiles (see `fit.warmup`).
"""
from __future__ import annotations

import os
import tempfile
import time
import weakref
from pathlib import Path

import numpy as np
import numba
from numba import njit, prange
from numba.misc.appdirs import AppDirs


def _writable(d: Path) -> bool:
    while not d.exists():
        d = d.parent
    return os.access(d, os.W_OK)


def fallback_cache_dir(configured: str, here: Path, user_cache: Path, writable=_writable) -> str | None:
    """Where numba should cache when it cannot itself, else None. Numba caches beside this file when the
    install is writable, else in NUMBA_CACHE_DIR or the user's cache folder; when none of these is writable
    (a read-only install run by a user without a home) it would refuse to decorate the kernels at import, so
    they go to a per-user folder under the temp folder instead."""
    if configured or writable(here / "__pycache__") or writable(user_cache):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return str(Path(tempfile.gettempdir()) / f"sportscap-numba-{uid}")


_fallback = fallback_cache_dir(numba.config.CACHE_DIR, Path(__file__).parent,
                               Path(AppDirs(appname="numba", appauthor=False).user_cache_dir))
if _fallback:
    numba.config.CACHE_DIR = _fallback

__all__ = ["solve_frames", "frame_costs", "marker_forward", "track_keys", "fill_level", "warm_up", "set_threads",
           "kernels"]

_NB = dict(cache=True, fastmath=False, nogil=True)


def set_threads(n: int) -> int:
    """Threads for the frame loops (capped at numba's pool, the core count); returns the number set."""
    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    if numba.get_num_threads() != n:
        numba.set_num_threads(n)
    return n


# ----------------------------------------------------------------------------------------------- rotations
@njit(**_NB)
def _exp(v0, v1, v2, out):
    """Rodrigues, as body.rotations.rotvec_to_rotmat (Taylor below 1e-6 rad)."""
    th2 = v0 * v0 + v1 * v1 + v2 * v2
    th = np.sqrt(th2)
    if th < 1e-6:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / (th * th)
    K = np.empty((3, 3))
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -v2, v1
    K[1, 0], K[1, 1], K[1, 2] = v2, 0.0, -v0
    K[2, 0], K[2, 1], K[2, 2] = -v1, v0, 0.0
    for i in range(3):
        for j in range(3):
            k2 = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            out[i, j] = (1.0 if i == j else 0.0) + a * K[i, j] + b * k2


@njit(**_NB)
def _log(R, out):
    """Rotation matrix -> rotvec, as body.rotations.rotmat_to_rotvec (Shepperd quaternion near pi)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    c = min(max((tr - 1.0) * 0.5, -1.0), 1.0)
    ang = np.arccos(c)
    if ang > np.pi - 0.1:
        q = np.empty(4)
        k = 0
        best = tr
        for i in range(3):
            if R[i, i] > best:
                best = R[i, i]
                k = i + 1
        if k == 0:
            s = 2.0 * np.sqrt(max(1.0 + tr, 1e-300))
            q[0] = (R[2, 1] - R[1, 2]) / s
            q[1] = (R[0, 2] - R[2, 0]) / s
            q[2] = (R[1, 0] - R[0, 1]) / s
            q[3] = 0.25 * s
        else:
            i = k - 1
            j = (i + 1) % 3
            l = (i + 2) % 3
            s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[l, l], 1e-300))
            q[3] = (R[l, j] - R[j, l]) / s
            q[i] = 0.25 * s
            q[j] = (R[j, i] + R[i, j]) / s
            q[l] = (R[l, i] + R[i, l]) / s
        if q[3] < 0:
            for i in range(4):
                q[i] = -q[i]
        n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
        a2 = 2.0 * np.arctan2(n, q[3])
        sc = 2.0 if n < 1e-12 else a2 / n
        out[0], out[1], out[2] = q[0] * sc, q[1] * sc, q[2] * sc
        return
    sn = np.sin(ang)
    sc = 1.0 + ang * ang / 6.0 if ang < 1e-4 else ang / sn
    out[0] = 0.5 * (R[2, 1] - R[1, 2]) * sc
    out[1] = 0.5 * (R[0, 2] - R[2, 0]) * sc
    out[2] = 0.5 * (R[1, 0] - R[0, 1]) * sc


@njit(**_NB)
def _jr_inv(v, out):
    """body.rotations.right_jacobian_inv for one rotvec."""
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    th = np.sqrt(th2)
    if th < 1e-4:
        c = 1.0 / 12.0 + th2 / 720.0
    else:
        c = 1.0 / (th * th) - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th))
    K = np.empty((3, 3))
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -v[2], v[1]
    K[1, 0], K[1, 1], K[1, 2] = v[2], 0.0, -v[0]
    K[2, 0], K[2, 1], K[2, 2] = -v[1], v[0], 0.0
    for i in range(3):
        for j in range(3):
            k2 = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            out[i, j] = (1.0 if i == j else 0.0) + 0.5 * K[i, j] + c * k2


# ---------------------------------------------------------------------------------------------- kinematics
@njit(**_NB)
def _forward(Rl, t, order, parents, rest, points, bones, bone_w, posedirs, Rw, pw, y, x):
    """One frame: world rotations Rw (J,3,3), joint positions pw (J,3), skinned bone points y (M,K,3) and
    markers x (M,3) for local rotations Rl (J,3,3) and trans t (3,) (MarkerRig.forward)."""
    J = Rl.shape[0]
    for jj in range(J):
        j = order[jj]
        p = parents[j]
        if p < 0:
            for a in range(3):
                pw[j, a] = rest[j, a]
                for b in range(3):
                    Rw[j, a, b] = Rl[j, a, b]
        else:
            d0 = rest[j, 0] - rest[p, 0]
            d1 = rest[j, 1] - rest[p, 1]
            d2 = rest[j, 2] - rest[p, 2]
            for a in range(3):
                pw[j, a] = Rw[p, a, 0] * d0 + Rw[p, a, 1] * d1 + Rw[p, a, 2] * d2 + pw[p, a]
                for b in range(3):
                    Rw[j, a, b] = Rw[p, a, 0] * Rl[j, 0, b] + Rw[p, a, 1] * Rl[j, 1, b] + Rw[p, a, 2] * Rl[j, 2, b]
    M, K = bones.shape
    P = posedirs.shape[2]
    pt = np.empty(3)
    feat = np.empty(P)
    for q in range(P):  # pose blend-shape features (R_j - I), j >= 1, flattened as in MarkerRig.forward
        r = (q % 9) // 3
        cc = q % 3
        feat[q] = Rl[q // 9 + 1, r, cc] - (1.0 if r == cc else 0.0)
    for m in range(M):
        for c in range(3):
            v = points[m, c]
            if P > 0:
                s = 0.0
                for q in range(P):
                    s += posedirs[m, c, q] * feat[q]
                v += s
            pt[c] = v
        for c in range(3):
            x[m, c] = 0.0
        for k in range(K):
            bk = bones[m, k]
            l0 = pt[0] - rest[bk, 0]
            l1 = pt[1] - rest[bk, 1]
            l2 = pt[2] - rest[bk, 2]
            for c in range(3):
                v = Rw[bk, c, 0] * l0 + Rw[bk, c, 1] * l1 + Rw[bk, c, 2] * l2 + pw[bk, c]
                y[m, k, c] = v
                x[m, c] += bone_w[m, k] * v
        for c in range(3):
            x[m, c] += t[c]


@njit(**_NB)
def _residuals(x, obs, vis, res):
    M = x.shape[0]
    for m in range(M):
        if vis[m]:
            d0 = x[m, 0] - obs[m, 0]
            d1 = x[m, 1] - obs[m, 1]
            d2 = x[m, 2] - obs[m, 2]
            res[m] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        else:
            res[m] = 0.0


@njit(**_NB)
def _robust(res, vis, sigma, nb, has_nb, w):
    """fit.solver.robust_weights for one frame."""
    M = res.shape[0]
    cnt = 0
    for m in range(M):
        if vis[m]:
            cnt += 1
    if cnt > 0:
        buf = np.empty(cnt)
        i = 0
        for m in range(M):
            if vis[m]:
                buf[i] = res[m]
                i += 1
        buf.sort()
        med = buf[(cnt - 1) // 2]
    else:
        med = sigma
    s = max(sigma, 2.0 * med)
    s2 = s * s
    for m in range(M):
        r = res[m] if vis[m] else 0.0
        u = s2 / (s2 + r * r)
        w[m] = u * u
    if has_nb:
        bad = np.zeros(M)
        for m in range(M):
            r = res[m] if vis[m] else 0.0
            if vis[m] and r > s:
                bad[m] = 1.0
        for m in range(M):
            nvis = 0.0
            nbad = 0.0
            for k in range(M):
                if vis[k]:
                    nvis += nb[k, m]
                nbad += bad[k] * nb[k, m]
            frac = nbad / max(nvis, 1.0)
            if frac >= 0.5 and nvis >= 2:
                w[m] = 1.0
    for m in range(M):
        if not vis[m]:
            w[m] = 0.0


# ------------------------------------------------------------------------------------------------ the cost
@njit(**_NB)
def _prior(Rl, mean, prec, lo, hi, sw, lw, H, g, want_grad):
    """Prior + limit cost over joints 1..J-1; adds gradient and Hessian blocks into g, H when want_grad."""
    J = Rl.shape[0]
    th = np.empty(3)
    Jr = np.empty((3, 3))
    Pd = np.empty(3)
    ov = np.empty(3)
    JP = np.empty((3, 3))
    cost = 0.0
    lcost = 0.0
    for j in range(1, J):
        _log(Rl[j], th)
        for a in range(3):
            v = 0.0
            for b in range(3):
                v += prec[j, a, b] * (th[b] - mean[j, b])
            Pd[a] = v * sw
        for a in range(3):
            cost += (th[a] - mean[j, a]) * Pd[a]
            ov[a] = max(th[a] - hi[j, a], 0.0) + min(th[a] - lo[j, a], 0.0)
            lcost += ov[a] * ov[a]
        if want_grad:
            _jr_inv(th, Jr)
            o = 3 * j
            for a in range(3):
                ga = 0.0
                for b in range(3):
                    ga += Jr[b, a] * Pd[b]
                    v = 0.0
                    for c in range(3):
                        v += Jr[c, a] * prec[j, c, b]
                    JP[a, b] = v
                g[o + a] += ga
            for a in range(3):
                for b in range(3):
                    v = 0.0
                    for c in range(3):
                        v += JP[a, c] * Jr[c, b]
                    H[o + a, o + b] += v * sw
            if ov[0] != 0.0 or ov[1] != 0.0 or ov[2] != 0.0:
                for a in range(3):
                    ga = 0.0
                    for b in range(3):
                        ga += Jr[b, a] * ov[b]
                    g[o + a] += lw * ga
                for a in range(3):
                    for b in range(3):
                        v = 0.0
                        for c in range(3):
                            if ov[c] != 0.0:
                                v += Jr[c, a] * Jr[c, b]
                        H[o + a, o + b] += lw * v
    return cost + lw * lcost


@njit(**_NB)
def _temporal(Rl, t, pR, pt, ir, it, H, g, want_grad):
    J = Rl.shape[0]
    rel = np.empty((3, 3))
    e = np.empty(3)
    cost = 0.0
    for j in range(J):
        for a in range(3):
            for b in range(3):
                rel[a, b] = pR[j, 0, a] * Rl[j, 0, b] + pR[j, 1, a] * Rl[j, 1, b] + pR[j, 2, a] * Rl[j, 2, b]
        _log(rel, e)
        for a in range(3):
            cost += e[a] * e[a] * ir[j]
            if want_grad:
                g[3 * j + a] += e[a] * ir[j]
                H[3 * j + a, 3 * j + a] += ir[j]
    o = 3 * J
    for a in range(3):
        d = t[a] - pt[a]
        cost += d * d * it
        if want_grad:
            g[o + a] += d * it
            H[o + a, o + a] += it
    return cost


@njit(**_NB)
def _lever(coef, y, W, pw, m, ai, a, K, out, row):
    """out[row] = sum_k coef[m, ai, k] y[m, k] - W[m, ai] pw[a]: marker m's lever arm about joint a (its
    skinning-blended rest offsets minus the joint's weighted world position), what the pose Jacobian crosses."""
    for cc in range(3):
        s = 0.0
        for k in range(K):
            s += coef[m, ai, k] * y[m, k, cc]
        out[row, cc] = s - W[m, ai] * pw[a, cc]


@njit(**_NB)
def _assemble(Rl, t, x, Rw, pw, y, obs, vis, wd, act, nact, coef, W, pairs, G, S, q, H, g):
    """Data term of the normal equations into H (n, n) and g (n,); returns the data cost.

    The Jacobian of marker m w.r.t. joint a's increment is J_a = -[c_a]x Rw_a (module docstring of
    body.kinematics), so a block of J^T W J is Rw_a^T (sum_m w_m [c_a]x^T [c_b]x) Rw_b with
    [c_a]x^T [c_b]x = (c_a . c_b) I - c_b c_a^T: the sums G_ab are accumulated in world axes (12 products a
    marker and joint pair instead of 54) and rotated once per coupled pair. Trans columns are the identity:
    H_at = Rw_a^T [S_a]x with S_a = sum_m w_m c_a, g_a = Rw_a^T q_a with q_a = sum_m w_m c_a x r_m."""
    M = x.shape[0]
    J = Rl.shape[0]
    n = 3 * J + 3
    K = y.shape[1]
    A_max = act.shape[1]
    for i in range(n):
        g[i] = 0.0
        for j in range(n):
            H[i, j] = 0.0
    for p in range(pairs.shape[0]):
        a = pairs[p, 0]
        b = pairs[p, 1]
        for i in range(3):
            for j in range(3):
                G[a, b, i, j] = 0.0
    for a in range(J):
        for i in range(3):
            S[a, i] = 0.0
            q[a, i] = 0.0
    cost = 0.0
    wsum = 0.0
    gt0 = 0.0
    gt1 = 0.0
    gt2 = 0.0
    c = np.empty((A_max, 3))
    for m in range(M):
        if not vis[m] or wd[m] == 0.0:
            continue
        r0 = x[m, 0] - obs[m, 0]
        r1 = x[m, 1] - obs[m, 1]
        r2 = x[m, 2] - obs[m, 2]
        w = wd[m]
        cost += w * (r0 * r0 + r1 * r1 + r2 * r2)
        wsum += w
        gt0 += w * r0
        gt1 += w * r1
        gt2 += w * r2
        A = nact[m]
        for ai in range(A):
            a = act[m, ai]
            _lever(coef, y, W, pw, m, ai, a, K, c, ai)
            S[a, 0] += w * c[ai, 0]
            S[a, 1] += w * c[ai, 1]
            S[a, 2] += w * c[ai, 2]
            q[a, 0] += w * (c[ai, 1] * r2 - c[ai, 2] * r1)
            q[a, 1] += w * (c[ai, 2] * r0 - c[ai, 0] * r2)
            q[a, 2] += w * (c[ai, 0] * r1 - c[ai, 1] * r0)
        for ai in range(A):
            a = act[m, ai]
            ca0 = w * c[ai, 0]
            ca1 = w * c[ai, 1]
            ca2 = w * c[ai, 2]
            for bi in range(ai, A):
                b = act[m, bi]
                cb0 = c[bi, 0]
                cb1 = c[bi, 1]
                cb2 = c[bi, 2]
                d = ca0 * cb0 + ca1 * cb1 + ca2 * cb2
                Gab = G[a, b]
                Gab[0, 0] += d - cb0 * ca0
                Gab[0, 1] -= cb0 * ca1
                Gab[0, 2] -= cb0 * ca2
                Gab[1, 0] -= cb1 * ca0
                Gab[1, 1] += d - cb1 * ca1
                Gab[1, 2] -= cb1 * ca2
                Gab[2, 0] -= cb2 * ca0
                Gab[2, 1] -= cb2 * ca1
                Gab[2, 2] += d - cb2 * ca2
    T = np.empty((3, 3))
    for p in range(pairs.shape[0]):
        a = pairs[p, 0]
        b = pairs[p, 1]
        Gab = G[a, b]
        for i in range(3):  # T = Rw_a^T G_ab
            for j in range(3):
                T[i, j] = Rw[a, 0, i] * Gab[0, j] + Rw[a, 1, i] * Gab[1, j] + Rw[a, 2, i] * Gab[2, j]
        for i in range(3):
            for j in range(3):
                v = T[i, 0] * Rw[b, 0, j] + T[i, 1] * Rw[b, 1, j] + T[i, 2] * Rw[b, 2, j]
                H[3 * a + i, 3 * b + j] = v
                H[3 * b + j, 3 * a + i] = v
    o = 3 * J
    for a in range(J):
        s0 = S[a, 0]
        s1 = S[a, 1]
        s2 = S[a, 2]
        for i in range(3):  # Rw_a^T [S_a]x, rows i
            e0 = Rw[a, 0, i]
            e1 = Rw[a, 1, i]
            e2 = Rw[a, 2, i]
            h0 = e1 * s2 - e2 * s1  # row i of Rw_a^T [S_a]x is e_i x S_a (e_i: column i of Rw_a)
            h1 = e2 * s0 - e0 * s2
            h2 = e0 * s1 - e1 * s0
            H[3 * a + i, o] = h0
            H[3 * a + i, o + 1] = h1
            H[3 * a + i, o + 2] = h2
            H[o, 3 * a + i] = h0
            H[o + 1, 3 * a + i] = h1
            H[o + 2, 3 * a + i] = h2
            g[3 * a + i] = e0 * q[a, 0] + e1 * q[a, 1] + e2 * q[a, 2]
    for i in range(3):
        H[o + i, o + i] = wsum
    g[o] = gt0
    g[o + 1] = gt1
    g[o + 2] = gt2
    return cost


@njit(**_NB)
def _data_cost(x, obs, vis, w, inv_s2):
    cost = 0.0
    for m in range(x.shape[0]):
        if vis[m]:
            d0 = x[m, 0] - obs[m, 0]
            d1 = x[m, 1] - obs[m, 1]
            d2 = x[m, 2] - obs[m, 2]
            cost += w[m] * (d0 * d0 + d1 * d1 + d2 * d2)
    return cost * inv_s2


@njit(**_NB)
def _chol_factor(H, elim, U, pp):
    """A right-looking Cholesky of H permuted by elim's perm (P H P^T = U^T U, U upper with rows contiguous).

    elim = (perm, pc, pn, bc, bn) from `elimination`: perm moves whole 3-blocks (a joint's axes, then trans),
    leaves first, so a joint's rows meet only its chains; pc[k, :pn[k]] are the columns right of the diagonal
    where row k of U can be nonzero (H's coupling and the fill-in, known from the rig), bc[b, :bn[b]] those
    right of block b. Only they are touched (entries off them stay zero: every skipped product is an exact
    zero). A joint's three rows are eliminated as one panel: its own rows step by step, the rows below it with
    the panel's three updates fused, subtracted in the row-by-row order (the same factor to the bit, with a
    third of the indexing). pp: scratch (3, n). Returns False when H is not positive definite."""
    perm, pc, pn, bc, bn = elim
    n = H.shape[0]
    nb = n // 3
    for bi in range(nb):  # gathered block by block
        hi = perm[3 * bi]
        for bj in range(bi, nb):
            hj = perm[3 * bj]
            for a in range(3):
                for b in range(3):
                    U[3 * bi + a, 3 * bj + b] = H[hi + a, hj + b]
    p0 = pp[0]  # the panel's three rows at the columns right of it
    p1 = pp[1]
    p2 = pp[2]
    for blk in range(nb):
        k0 = 3 * blk
        for k in range(k0, k0 + 3):
            d = U[k, k]
            if not d > 0.0:
                return False
            d = np.sqrt(d)
            U[k, k] = d
            cnt = pn[k]
            for a in range(cnt):
                U[k, pc[k, a]] /= d
            for a in range(cnt):  # this step's updates of the panel's own later rows
                i = pc[k, a]
                if i >= k0 + 3:
                    break
                u = U[k, i]
                for b in range(a, cnt):
                    j = pc[k, b]
                    U[i, j] -= u * U[k, j]
        c = bn[blk]
        for a in range(c):
            j = bc[blk, a]
            p0[a] = U[k0, j]
            p1[a] = U[k0 + 1, j]
            p2[a] = U[k0 + 2, j]
        for a in range(c):
            i = bc[blk, a]
            u0 = p0[a]
            u1 = p1[a]
            u2 = p2[a]
            Ui = U[i]
            for b in range(a, c):
                j = bc[blk, b]
                Ui[j] = ((Ui[j] - u0 * p0[b]) - u1 * p1[b]) - u2 * p2[b]
    return True


@njit(**_NB)
def _chol_solve(H, g, elim, U, step, tmp, pp):
    """step = -H^-1 g by `_chol_factor` and its two sparse triangular solves. Returns False when H is not
    positive definite (the caller then rejects the step)."""
    perm, pc, pn = elim[0], elim[1], elim[2]
    n = H.shape[0]
    if not _chol_factor(H, elim, U, pp):
        return False
    for i in range(n):
        tmp[i] = g[perm[i]]
    _forward_sub(U, pc, pn, tmp)
    _back_sub(U, pc, pn, tmp)
    for i in range(n):
        step[perm[i]] = -tmp[i]
    return True


@njit(**_NB)
def _forward_sub(U, pc, pn, z):
    """z <- U^-T z in place, U from `_chol_factor` (row k's columns pc[k, :pn[k]])."""
    for k in range(z.shape[0]):
        v = z[k] / U[k, k]
        z[k] = v
        for a in range(pn[k]):
            i = pc[k, a]
            z[i] -= U[k, i] * v


@njit(**_NB)
def _back_sub(U, pc, pn, z):
    """z <- U^-1 z in place, U from `_chol_factor`."""
    for i in range(z.shape[0] - 1, -1, -1):
        s = z[i]
        for a in range(pn[i]):
            j = pc[i, a]
            s -= U[i, j] * z[j]
        z[i] = s / U[i, i]


# --------------------------------------------------------------------------------------------- one frame
@njit(**_NB)
def _solve_one(Rl0, t0, obs, vis, stiff, iters, robust, has_pred, pR, pt, ir, it,
               order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, pairs, nb, has_nb, perm,
               pc, pn, bc, bn, mean, prec, lo, hi, inv_s2, rsig, pw_prior, lw, outR, outT):
    J = Rl0.shape[0]
    M, K = bones.shape
    n = 3 * J + 3
    Rc = Rl0.copy()
    tc = t0.copy()
    Rn = np.empty_like(Rc)
    tn = np.empty(3)
    Rw = np.empty((J, 3, 3))
    pwc = np.empty((J, 3))
    yc = np.empty((M, K, 3))
    xc = np.empty((M, 3))
    Rw2 = np.empty((J, 3, 3))
    pw2 = np.empty((J, 3))
    y2 = np.empty((M, K, 3))
    x2 = np.empty((M, 3))
    res = np.empty(M)
    w = np.empty(M)
    wd = np.empty(M)
    H = np.empty((n, n))
    g = np.empty(n)
    L = np.empty((n, n))
    step = np.empty(n)
    tmp = np.empty(n)
    pp = np.empty((3, n))
    elim = (perm, pc, pn, bc, bn)
    G = np.empty((J, J, 3, 3))
    S = np.empty((J, 3))
    q = np.empty((J, 3))
    E = np.empty((3, 3))
    sw = pw_prior * stiff
    _forward(Rc, tc, order, parents, rest, points, bones, bone_w, posedirs, Rw, pwc, yc, xc)
    _residuals(xc, obs, vis, res)
    lam = 1e-3
    for _it in range(iters):
        if robust:
            _robust(res, vis, rsig, nb, has_nb, w)
        else:
            for m in range(M):
                w[m] = 1.0 if vis[m] else 0.0
        for m in range(M):
            wd[m] = w[m] * inv_s2
        cost0 = _assemble(Rc, tc, xc, Rw, pwc, yc, obs, vis, wd, act, nact, coef, W, pairs, G, S, q, H, g)
        cost0 += _prior(Rc, mean, prec, lo, hi, sw, lw, H, g, True)
        if has_pred:
            cost0 += _temporal(Rc, tc, pR, pt, ir, it, H, g, True)
        for i in range(n):
            H[i, i] = H[i, i] * (1.0 + lam) + 1e-9
        ok = _chol_solve(H, g, elim, L, step, tmp, pp)
        if ok:
            for j in range(J):
                _exp(step[3 * j], step[3 * j + 1], step[3 * j + 2], E)
                for a in range(3):
                    for b in range(3):
                        Rn[j, a, b] = Rc[j, a, 0] * E[0, b] + Rc[j, a, 1] * E[1, b] + Rc[j, a, 2] * E[2, b]
            for a in range(3):
                tn[a] = tc[a] + step[3 * J + a]
            _forward(Rn, tn, order, parents, rest, points, bones, bone_w, posedirs, Rw2, pw2, y2, x2)
            cost1 = _data_cost(x2, obs, vis, w, inv_s2) + _prior(Rn, mean, prec, lo, hi, sw, lw, H, g, False)
            if has_pred:
                cost1 += _temporal(Rn, tn, pR, pt, ir, it, H, g, False)
            ok = cost1 <= cost0
        if ok:
            Rc, Rn = Rn, Rc
            tc, tn = tn, tc
            Rw, Rw2 = Rw2, Rw
            pwc, pw2 = pw2, pwc
            yc, y2 = y2, yc
            xc, x2 = x2, xc
            _residuals(xc, obs, vis, res)
            lam = max(lam / 3.0, 1e-7)
        else:
            lam = min(lam * 5.0, 1e4)
    outR[:] = Rc
    outT[:] = tc


@njit(parallel=True, **_NB)
def _solve_all(R, trans, obs, vis, stiff, iters, robust, has_pred, pR, pT, ir, it,
               order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, pairs, nb, has_nb, perm,
               pc, pn, bc, bn, mean, prec, lo, hi, inv_s2, rsig, pw_prior, lw, outR, outT):
    B = R.shape[0]
    for b in prange(B):
        bp = np.int64(b) if has_pred else np.int64(0)
        _solve_one(R[b], trans[b], obs[b], vis[b], stiff[b], iters, robust, has_pred, pR[bp], pT[bp], ir[bp],
                   it[bp], order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, pairs, nb,
                   has_nb, perm, pc, pn, bc, bn, mean, prec, lo, hi, inv_s2, rsig, pw_prior, lw, outR[b], outT[b])


@njit(**_NB)
def _solve_all_serial(R, trans, obs, vis, stiff, iters, robust, has_pred, pR, pT, ir, it,
               order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, pairs, nb, has_nb, perm,
               pc, pn, bc, bn, mean, prec, lo, hi, inv_s2, rsig, pw_prior, lw, outR, outT):
    B = R.shape[0]
    for b in range(B):
        bp = np.int64(b) if has_pred else np.int64(0)
        _solve_one(R[b], trans[b], obs[b], vis[b], stiff[b], iters, robust, has_pred, pR[bp], pT[bp], ir[bp],
                   it[bp], order, parents, rest, points, bones, bone_w, posedirs, act, nact, coef, W, pairs, nb,
                   has_nb, perm, pc, pn, bc, bn, mean, prec, lo, hi, inv_s2, rsig, pw_prior, lw, outR[b], outT[b])


@njit(**_NB)
def _forward_one(R, trans, order, parents, rest, points, bones, bone_w, posedirs, x):
    """Markers x (M, 3) of one frame (the per-frame body of the serial and parallel loops below)."""
    J = R.shape[0]
    M, K = bones.shape
    Rw = np.empty((J, 3, 3))
    pw = np.empty((J, 3))
    y = np.empty((M, K, 3))
    _forward(R, trans, order, parents, rest, points, bones, bone_w, posedirs, Rw, pw, y, x)


@njit(**_NB)
def _robust_cost_one(R, trans, obs, vis, order, parents, rest, points, bones, bone_w, posedirs):
    """fit.track._robust_cost of one frame: mean of min(residual, 5 cm)^2 over visible markers."""
    M = bones.shape[0]
    x = np.empty((M, 3))
    res = np.empty(M)
    _forward_one(R, trans, order, parents, rest, points, bones, bone_w, posedirs, x)
    _residuals(x, obs, vis, res)
    s = 0.0
    cnt = 0
    for m in range(M):
        if vis[m]:
            r = min(res[m], 0.05)
            s += r * r
            cnt += 1
    return s / max(cnt, 1)


# Each batch kernel twice, parallel (prange) and serial: waking numba's threads costs more than small
# batches gain (see _pick); the per-frame work is one shared function.
@njit(parallel=True, **_NB)
def _forward_all(R, trans, order, parents, rest, points, bones, bone_w, posedirs, x):
    for b in prange(R.shape[0]):
        _forward_one(R[b], trans[b], order, parents, rest, points, bones, bone_w, posedirs, x[b])


@njit(**_NB)
def _forward_all_serial(R, trans, order, parents, rest, points, bones, bone_w, posedirs, x):
    for b in range(R.shape[0]):
        _forward_one(R[b], trans[b], order, parents, rest, points, bones, bone_w, posedirs, x[b])


@njit(parallel=True, **_NB)
def _robust_cost_all(R, trans, obs, vis, order, parents, rest, points, bones, bone_w, posedirs, out):
    for b in prange(R.shape[0]):
        out[b] = _robust_cost_one(R[b], trans[b], obs[b], vis[b], order, parents, rest, points, bones, bone_w,
                                  posedirs)


@njit(**_NB)
def _robust_cost_all_serial(R, trans, obs, vis, order, parents, rest, points, bones, bone_w, posedirs, out):
    for b in range(R.shape[0]):
        out[b] = _robust_cost_one(R[b], trans[b], obs[b], vis[b], order, parents, rest, points, bones, bone_w,
                                  posedirs)


@njit(parallel=True, **_NB)
def _costs_all(R, trans, obs, vis, w, stiff, has_pred, pR, pT, ir, it, order, parents, rest, points, bones,
               bone_w, posedirs, mean, prec, lo, hi, inv_s2, pw_prior, lw, out):
    B, J = R.shape[:2]
    M, K = bones.shape
    n = 3 * J + 3
    for b in prange(B):
        Rw = np.empty((J, 3, 3))
        pw = np.empty((J, 3))
        y = np.empty((M, K, 3))
        x = np.empty((M, 3))
        H = np.zeros((n, n))
        g = np.zeros(n)
        _forward(R[b], trans[b], order, parents, rest, points, bones, bone_w, posedirs, Rw, pw, y, x)
        c = _data_cost(x, obs[b], vis[b], w[b], inv_s2)
        c += _prior(R[b], mean, prec, lo, hi, pw_prior * stiff[b], lw, H, g, False)
        if has_pred:
            c += _temporal(R[b], trans[b], pR[b], pT[b], ir[b], it[b], H, g, False)
        out[b] = c


# ------------------------------------------------------------------------------ stage 2's tracker, compiled
# fit.track's key-frame loop and fill-in levels, decision for decision (the numpy path there is the reference):
# a segment's keys run one after another on one thread, segments side by side; a level's midpoints side by side.
@njit(**_NB)
def _interp(Ra, Rb, t, out):
    """body.rotations.interpolate_rotmats for one rotation: Ra exp(t log(Ra^T Rb))."""
    rel = np.empty((3, 3))
    v = np.empty(3)
    E = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            rel[a, b] = Ra[0, a] * Rb[0, b] + Ra[1, a] * Rb[1, b] + Ra[2, a] * Rb[2, b]
    _log(rel, v)
    _exp(v[0] * t, v[1] * t, v[2] * t, E)
    for a in range(3):
        for b in range(3):
            out[a, b] = Ra[a, 0] * E[0, b] + Ra[a, 1] * E[1, b] + Ra[a, 2] * E[2, b]


@njit(**_NB)
def _joint_excess(Rj, loj, hij, th, acc):
    """Adds joint rotation Rj's limit excess to acc: acc[0] = max(acc[0], largest |excess|), acc[1] += its
    excess^2 (component by component); th (3,) scratch."""
    _log(Rj, th)
    for a in range(3):
        ov = max(th[a] - hij[a], 0.0) + min(th[a] - loj[a], 0.0)
        if np.isnan(ov):
            ov = 0.0
        acc[0] = max(acc[0], abs(ov))
        acc[1] += ov * ov


@njit(**_NB)
def _limit_excess(R, lo, hi):
    """fit.track._limit_excess of one frame over all joints: (largest |excess|, sum of excess^2) rad, rad^2."""
    th = np.empty(3)
    acc = np.zeros(2)
    for j in range(R.shape[0]):
        _joint_excess(R[j], lo[j], hi[j], th, acc)
    return acc[0], acc[1]


@njit(**_NB)
def _solve_k(R0, t0, obs, vis, stiff, iters, has_pred, pR, pT, ir, it, kin, jac, pri, sc, outR, outT):
    """_solve_one with the rig, Jacobian layout, prior and scalars as tuples (robust weights on)."""
    _solve_one(R0, t0, obs, vis, stiff, iters, True, has_pred, pR, pT, ir, it, kin[0], kin[1], kin[2], kin[3],
               kin[4], kin[5], kin[6], jac[0], jac[1], jac[2], jac[3], jac[4], jac[5], jac[6], jac[7], jac[8], jac[9],
               jac[10], jac[11], pri[0], pri[1], pri[2], pri[3], sc[0], sc[1], sc[2], sc[3], outR, outT)


@njit(**_NB)
def _rcost(R, t, obs, vis, kin):
    return _robust_cost_one(R, t, obs, vis, kin[0], kin[1], kin[2], kin[3], kin[4], kin[5], kin[6])


@njit(**_NB)
def _unwound(R, lo, hi, oor, out):
    """out = R with every joint that lies more than oor past one of its limits back at rest (identity)."""
    th = np.empty(3)
    acc = np.empty(2)
    for j in range(R.shape[0]):
        acc[:] = 0.0
        _joint_excess(R[j], lo[j], hi[j], th, acc)
        for a in range(3):
            for b in range(3):
                out[j, a, b] = (1.0 if a == b else 0.0) if acc[0] > oor else R[j, a, b]


@njit(**_NB)
def _in_range_no_costlier(R1, t1, R0, t0, obs, vis, kin, lo, hi, inv_s2, lwh, oor):
    """fit.track's test of the same name for one frame: R1, t1 within oor of the limits and costing no more
    than R0, t0 (markers plus the limits held hard, weight lwh)."""
    return _limit_excess(R1, lo, hi)[0] <= oor and (_limited_cost_one(R1, t1, obs, vis, kin, lo, hi, inv_s2, lwh)
                                                    <= _limited_cost_one(R0, t0, obs, vis, kin, lo, hi, inv_s2, lwh))


@njit(**_NB)
def _cold_one(hypR, hypT, obs, vis, stiff, iters, kin, jac, pri, sc, outR, outT, oor, sch):
    """fit.track's cold start of one frame: the four heading hypotheses (root hypR (4,3,3), trans hypT (4,3)),
    `iters` iterations each without a temporal term; the lowest robust cost is kept (the first on a tie, as
    argmin) and returned. oor > 0: a result more than oor past a limit is re-solved from itself with those
    joints at rest under the hard-limit scalars sch, and that kept where in range and no costlier with the
    limits held hard."""
    J = outR.shape[0]
    R0 = np.zeros((J, 3, 3))
    Rt = np.empty((J, 3, 3))
    tt = np.empty(3)
    dR = np.zeros((J, 3, 3))
    dT = np.zeros(3)
    dI = np.zeros(J)
    best = np.inf
    for h in range(4):
        for j in range(J):
            for a in range(3):
                for b in range(3):
                    R0[j, a, b] = hypR[h, a, b] if j == 0 else (1.0 if a == b else 0.0)
        _solve_k(R0, hypT[h], obs, vis, stiff, iters, False, dR, dT, dI, 0.0, kin, jac, pri, sc, Rt, tt)
        c = _rcost(Rt, tt, obs, vis, kin)
        if h == 0 or c < best:
            best = c
            outR[:] = Rt
            outT[:] = tt
    lo, hi, inv_s2, lwh = pri[2], pri[3], sc[0], sch[3]
    if oor > 0.0 and _limit_excess(outR, lo, hi)[0] > oor:
        _unwound(outR, lo, hi, oor, R0)
        _solve_k(R0, outT, obs, vis, stiff, iters, False, dR, dT, dI, 0.0, kin, jac, pri, sch, Rt, tt)
        if _in_range_no_costlier(Rt, tt, outR, outT, obs, vis, kin, lo, hi, inv_s2, lwh, oor):
            outR[:] = Rt
            outT[:] = tt
            best = _rcost(Rt, tt, obs, vis, kin)
    return best


@njit(**_NB)
def _limited_cost_one(R, t, obs, vis, kin, lo, hi, inv_s2, lw):
    """fit.track._limited_cost of one frame."""
    nv = 0
    for m in range(vis.shape[0]):
        if vis[m]:
            nv += 1
    _, sq = _limit_excess(R, lo, hi)
    return _rcost(R, t, obs, vis, kin) * max(nv, 1) * inv_s2 + lw * sq


@njit(parallel=True, **_NB)
def _cold_keys(obs, vis, stiff, keys, hypR, hypT, cold_iters, kin, jac, pri, sc, aR, aT, aC, oor, sch):
    """Every key's cold start (`_cold_one`) side by side: aR (nk, J, 3, 3), aT (nk, 3), aC (nk,) robust cost."""
    for k in prange(keys.shape[0]):
        p = keys[k]
        aC[k] = _cold_one(hypR[k], hypT[k], obs[p], vis[p], stiff[p], cold_iters, kin, jac, pri, sc, aR[k], aT[k],
                          oor, sch)


@njit(parallel=True, **_NB)
def _track_keys(obs, vis, tim, stiff, hidden, hscale, keys, seg_lo, cold_first, hypR, hypT,
                has_carry, cR, cT, ctime, knobs, flags, kin, jac, pri, sc, R_v, t_v, ahead, aR, aT, aC, sch):
    """The key-frame phase of fit.track.track_frames: segment s holds keys[seg_lo[s]:seg_lo[s+1]] (frame
    positions), cold-started at its first key where cold_first[s] (hypotheses hypR (nk,4,3,3), hypT (nk,4,3)
    per key), else continued from the carry (cR (2,J,3,3), cT (2,3), ctime (2,)). knobs: chain_iters,
    cold_iters; flags (lost threshold m^2, hidden_velocity_tau_s, temporal_rot_rad_s, temporal_trans_m_s,
    OUT_OF_RANGE_RAD, restart_out_of_range); sch: the scalars with the limits held hard (restarts out of a
    far-out-of-range basin). Writes R_v, t_v at the keys."""
    J = R_v.shape[1]
    chain_iters, cold_iters = knobs[0], knobs[1]
    lost2, tau, rot_s, trans_s, oor, restart = flags[0], flags[1], flags[2], flags[3], flags[4], flags[5] != 0.0
    inv_s2, lw = sc[0], sc[3]
    lo, hi = pri[2], pri[3]
    oor_cold = oor if restart else -1.0
    for s in prange(seg_lo.shape[0] - 1):
        Rp = np.empty((J, 3, 3))
        tp = np.empty(3)
        Rr = np.empty((J, 3, 3))
        tr = np.empty(3)
        Rk = np.empty((J, 3, 3))
        tk = np.empty(3)
        ir = np.empty(J)
        vel = np.empty(3)
        rel = np.empty((3, 3))
        E = np.empty((3, 3))
        tmp = np.empty((3, 3))
        dR = np.zeros((J, 3, 3))
        dT = np.zeros(3)
        dI = np.zeros(J)
        h0 = -1  # the segment's last two keys (frame positions), older first
        h1 = -1
        nh = 0
        k0 = seg_lo[s]
        if cold_first[s]:
            p = keys[k0]
            if ahead:
                R_v[p] = aR[k0]
                t_v[p] = aT[k0]
            else:
                _cold_one(hypR[k0], hypT[k0], obs[p], vis[p], stiff[p], cold_iters, kin, jac, pri, sc, R_v[p], t_v[p],
                          oor_cold, sch)
            h1 = p
            nh = 1
            k0 += 1
        for k in range(k0, seg_lo[s + 1]):
            p = keys[k]
            tm2 = tim[p]
            # constant-velocity prediction: from the carry (no key yet), the last two keys, or the last key
            if nh == 1:
                tm1 = tim[h1]
                Rp[:] = R_v[h1]
                tp[:] = t_v[h1]
            else:
                if nh == 0:
                    R0, t0, tm0, R1, t1, tm1 = cR[0], cT[0], ctime[0], cR[1], cT[1], ctime[1]
                else:
                    R0, t0, tm0, R1, t1, tm1 = R_v[h0], t_v[h0], tim[h0], R_v[h1], t_v[h1], tim[h1]
                span = tm1 - tm0
                ratio = (tm2 - tm1) / (1.0 if span == 0 else span) if abs(span) > 0 else 0.0
                ratio = min(max(ratio, -1.0), 1.0)
                for j in range(J):
                    for a in range(3):
                        for b in range(3):
                            rel[a, b] = R0[j, 0, a] * R1[j, 0, b] + R0[j, 1, a] * R1[j, 1, b] + R0[j, 2, a] * R1[j, 2, b]
                    _log(rel, vel)
                    _exp(vel[0] * ratio, vel[1] * ratio, vel[2] * ratio, E)
                    for a in range(3):
                        for b in range(3):
                            Rp[j, a, b] = R1[j, a, 0] * E[0, b] + R1[j, a, 1] * E[1, b] + R1[j, a, 2] * E[2, b]
                for a in range(3):
                    tp[a] = t1[a] + (t1[a] - t0[a]) * ratio
            dt = tm2 - tm1
            # a hidden joint keeps the seen share of its velocity (fading), as in fit.track
            fade = np.exp(-abs(dt) / max(tau, 1e-6))
            Rl = cR[1] if nh == 0 else R_v[h1]
            for j in range(J):
                hold = min(hidden[p, j], 1.0 - fade)
                _interp(Rl[j], Rp[j], 1.0 - hold, tmp)
                Rp[j] = tmp
            sr = max(rot_s * abs(dt), 0.01)
            st = max(trans_s * abs(dt), 0.003)
            for j in range(J):
                sg = sr * hscale[p, j]
                ir[j] = 1.0 / (sg * sg)
            _solve_k(Rp, tp, obs[p], vis[p], stiff[p], chain_iters, True, Rp, tp, ir, 1.0 / (st * st), kin, jac,
                     pri, sc, R_v[p], t_v[p])
            # lost track: a cold restart, the better kept
            cost = _rcost(R_v[p], t_v[p], obs[p], vis[p], kin)
            if cost > lost2:
                if ahead:
                    cc = aC[k]
                    Rk[:] = aR[k]
                    tk[:] = aT[k]
                else:
                    cc = _cold_one(hypR[k], hypT[k], obs[p], vis[p], stiff[p], cold_iters, kin, jac, pri, sc, Rk, tk,
                                   oor_cold, sch)
                if cc < cost:
                    R_v[p] = Rk
                    t_v[p] = tk
            # far out of range: re-solved from the last key without the temporal term, kept where better
            if restart and nh >= 1 and _limit_excess(R_v[p], lo, hi)[0] > oor:
                c_keep = _limited_cost_one(R_v[p], t_v[p], obs[p], vis[p], kin, lo, hi, inv_s2, lw)
                _solve_k(R_v[h1], t_v[h1], obs[p], vis[p], stiff[p], cold_iters, False, dR, dT, dI, 0.0, kin, jac,
                         pri, sc, Rr, tr)
                worse = _limit_excess(Rr, lo, hi)[0] > oor or (
                    _limited_cost_one(Rr, tr, obs[p], vis[p], kin, lo, hi, inv_s2, lw) > c_keep)
                if not worse:
                    R_v[p] = Rr
                    t_v[p] = tr
                else:  # the restart found the wound basin too: once more from the last key, limits held hard
                    _solve_k(R_v[h1], t_v[h1], obs[p], vis[p], stiff[p], cold_iters, False, dR, dT, dI, 0.0, kin,
                             jac, pri, sch, Rr, tr)
                    if _in_range_no_costlier(Rr, tr, R_v[p], t_v[p], obs[p], vis[p], kin, lo, hi, inv_s2, sch[3], oor):
                        R_v[p] = Rr
                        t_v[p] = tr
            h0 = h1
            h1 = p
            nh += 1


@njit(parallel=True, **_NB)
def _fill_level(a, b, mid, frac, sr, st, iters, skip, tol_m, need, obs, vis, stiff, hscale, kin, jac, pri, sc,
                R_v, t_v, rms_v, solved):
    """One bisection level of fit.track.track_frames: midpoint mid[i] of solved a[i], b[i] starts from (and is
    pulled toward) the geodesic interpolation at frac[i]; where `skip`, a midpoint whose interpolation's robust
    RMS is within tol_m of its neighbours' (rms_v, computed first for the frames in `need`) keeps it unsolved."""
    J = R_v.shape[1]
    for i in prange(need.shape[0]):
        f = need[i]
        rms_v[f] = np.sqrt(_rcost(R_v[f], t_v[f], obs[f], vis[f], kin))
    for i in prange(mid.shape[0]):
        m, fa, fb, u = mid[i], a[i], b[i], frac[i]
        Ri = np.empty((J, 3, 3))
        ti = np.empty(3)
        ir = np.empty(J)
        for j in range(J):
            _interp(R_v[fa, j], R_v[fb, j], u, Ri[j])
        for c in range(3):
            ti[c] = t_v[fa, c] + (t_v[fb, c] - t_v[fa, c]) * u
        if skip:
            r = np.sqrt(_rcost(Ri, ti, obs[m], vis[m], kin))
            if r <= max(rms_v[fa], rms_v[fb]) + tol_m:
                R_v[m] = Ri
                t_v[m] = ti
                solved[m] = True
                rms_v[m] = r
                continue
        for j in range(J):
            sg = sr[i] * hscale[m, j]
            ir[j] = 1.0 / (sg * sg)
        _solve_k(Ri, ti, obs[m], vis[m], stiff[m], iters, True, Ri, ti, ir, 1.0 / (st[i] * st[i]), kin, jac, pri,
                 sc, R_v[m], t_v[m])
        solved[m] = True
        rms_v[m] = np.nan


# ------------------------------------------------------------------------------------------ python side
_ORDERS: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}  # parents -> (chain order, elimination permutation)


def elimination(perm: np.ndarray, blocks: np.ndarray) -> tuple:
    """`_chol_factor`'s pattern: (perm, pc, pn, bc, bn) for n = 3 nb unknowns in 3-blocks.

    perm (n,) moves whole 3-blocks (block b of the factor is H's block perm[3 b] // 3); blocks (nb, nb) bool: H's
    blocks that can be nonzero (symmetric, the diagonal set). The fill-in is found by eliminating the blocks in
    order (each couples all later blocks it is coupled with); pc[k, :pn[k]] lists row k's columns right of the
    diagonal (the rest of its block, then the coupled later blocks), bc[b, :bn[b]] the columns right of block b."""
    n = len(perm)
    nb = n // 3
    at = perm[0::3] // 3                                     # H's block at each factor position
    B = np.asarray(blocks, dtype=bool)[np.ix_(at, at)].copy()
    for k in range(nb):
        later = k + 1 + np.flatnonzero(B[k, k + 1:])
        B[np.ix_(later, later)] = True
    pc = np.zeros((n, n), dtype=np.int64)
    pn = np.zeros(n, dtype=np.int64)
    bc = np.zeros((nb, n), dtype=np.int64)
    bn = np.zeros(nb, dtype=np.int64)
    for b in range(nb):
        right = (3 * (b + 1 + np.flatnonzero(B[b, b + 1:]))[:, None] + np.arange(3)).ravel()
        bc[b, :len(right)], bn[b] = right, len(right)
        for r in range(3):
            k = 3 * b + r
            cols = np.concatenate([np.arange(k + 1, 3 * b + 3), right])
            pc[k, :len(cols)], pn[k] = cols, len(cols)
    return np.ascontiguousarray(perm, dtype=np.int64), pc, pn, bc, bn


class _Packed:
    """A MarkerRig's arrays in the layout the kernels want (per-marker active joints, elimination order)."""

    def __init__(self, rig):
        # own writable copies: a read-only input (a model loaded from disk) would compile a second signature
        par = np.array(rig.parents, dtype=np.int64)
        J = len(par)
        # parents before children for the chain; the Cholesky eliminates leaves first (no fill-in on a tree)
        key = par.tobytes()
        if key not in _ORDERS:
            depth = np.zeros(J, dtype=np.int64)
            for _ in range(J):
                for j in range(J):
                    depth[j] = 0 if par[j] < 0 else depth[par[j]] + 1
            order = np.argsort(depth, kind="stable").astype(np.int64)
            elim = order[::-1]
            _ORDERS[key] = (order, np.concatenate([(3 * elim[:, None] + np.arange(3)).ravel(),
                                                   3 * J + np.arange(3)]).astype(np.int64))
        self.order, self.perm = _ORDERS[key]
        self.parents = par
        self.rest = np.array(rig.rest_joints, dtype=np.float64)
        self.points = np.array(rig.points, dtype=np.float64)
        self.bones = np.array(rig.bones, dtype=np.int64)
        self.bone_w = np.array(rig.bone_w, dtype=np.float64)
        M, K = self.bones.shape
        self.posedirs = (np.zeros((M, 3, 0)) if rig.posedirs is None
                         else np.array(rig.posedirs, dtype=np.float64))
        self._rig = weakref.ref(rig)
        self._jac = None

    def jac(self):
        """(act, nact, coef, W, pairs, nb, has_nb, perm, pc, pn, bc, bn): the Jacobian's layout and the
        Cholesky's pattern (`elimination`), built on first use (a rig
        only evaluated, as in stage 1's finite differences, never needs it)."""
        if self._jac is None:
            self._jac = self._build_jac(self._rig())
        return self._jac

    def _build_jac(self, rig):
        J = len(self.parents)
        M, K = self.bones.shape
        # a marker's active joints and coefficients from its Jacobian group (the same numbers as jacobian_blocks)
        A = max(len(act) for _, act, _ in rig.groups)
        act_ = np.zeros((M, A), dtype=np.int64)
        nact = np.zeros(M, dtype=np.int64)
        coef_ = np.zeros((M, A, K))
        W = np.zeros((M, A))
        for mids, act, coef in rig.groups:
            Wg = coef.sum(axis=2)
            for r, m in enumerate(mids):
                keep = np.flatnonzero(np.any(coef[r] != 0, axis=1))
                nact[m] = len(keep)
                act_[m, :len(keep)] = act[keep]
                coef_[m, :len(keep)] = coef[r, keep]
                W[m, :len(keep)] = Wg[r, keep]
        # joint pairs (a <= b) that some marker's Jacobian couples: the only off-zero blocks of the data term
        co = np.zeros((J, J), dtype=bool)
        for m in range(M):
            a = act_[m, :nact[m]]
            co[np.ix_(a, a)] = True
        pairs = np.argwhere(np.triu(co)).astype(np.int64)
        has_nb = rig.neighbors is not None
        nb = np.array(rig.neighbors if has_nb else np.zeros((1, 1)), dtype=np.float64)
        # H's blocks: the data term's coupled pairs, each moved joint with trans, every joint's own block (the
        # pose prior, the temporal term), trans with itself
        blocks = np.zeros((J + 1, J + 1), dtype=bool)
        blocks[:J, :J] = co | co.T
        moved = co.any(axis=1)
        blocks[:J, J] = blocks[J, :J] = moved
        blocks[np.arange(J + 1), np.arange(J + 1)] = True
        return (act_, nact, coef_, W, pairs, nb, has_nb, *elimination(self.perm, blocks))

    def kin(self):
        return (self.order, self.parents, self.rest, self.points, self.bones, self.bone_w, self.posedirs)


_PACKED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Below this many frames a call runs on the calling thread: waking the worker threads costs more than it saves
# (milliseconds on a loaded machine, where they wait for a core), and most key-frame steps are a few frames.
PARALLEL_MIN_FRAMES = 64


def _pick(parallel, serial, B: int):
    return parallel if B >= PARALLEL_MIN_FRAMES and numba.get_num_threads() > 1 else serial


def _packed(rig) -> _Packed:
    p = _PACKED.get(rig)
    if p is None:
        p = _PACKED[rig] = _Packed(rig)
    return p


def _prior_arrays(prior):
    return tuple(np.array(a, dtype=np.float64) for a in (prior.mean, prior.precision, prior.lo, prior.hi))


def _c(a, dtype=np.float64):
    """C-contiguous and writable (read-only arrays would compile another signature)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


def _pred_arrays(pred, B, J):
    if pred is None:
        return False, np.zeros((1, J, 3, 3)), np.zeros((1, 3)), np.zeros((1, J)), np.zeros(1)
    ir = 1.0 / np.asarray(pred.sig_rot, dtype=np.float64) ** 2
    ir = np.broadcast_to(ir[:, None], (B, J)) if ir.ndim == 1 else ir
    it = 1.0 / np.asarray(pred.sig_trans, dtype=np.float64) ** 2
    return True, _c(pred.R), _c(pred.trans), _c(ir), _c(it)


def solve_frames(rig, R, trans, obs, vis, prior, cfg, iters, *, pred=None, stiff=None, robust=True):
    """`fit.solver.solve_frames`, compiled: same arguments, same result (to rounding)."""
    B, J = R.shape[:2]
    if B == 0:
        return np.empty_like(R), np.empty_like(trans)
    pk = _packed(rig)
    stiff = np.ones(B) if stiff is None else _c(stiff)
    obs0 = _c(np.where(vis[..., None], obs, 0.0))
    visc = _c(vis, np.bool_)
    has_pred, pR, pT, ir, it = _pred_arrays(pred, B, J)
    outR = np.empty((B, J, 3, 3))
    outT = np.empty((B, 3))
    _pick(_solve_all, _solve_all_serial, B)(
        _c(R), _c(trans), obs0, visc, stiff, int(iters), bool(robust), has_pred, pR, pT, ir, it, *pk.kin(), *pk.jac(),
        *_prior_arrays(prior), 1.0 / cfg.data_sigma_m ** 2, cfg.robust_sigma_m, cfg.pose_prior_weight,
        cfg.limit_weight, outR, outT)
    return outR, outT


def marker_forward(rig, R, trans) -> np.ndarray:
    """`MarkerRig.forward(R, trans)` compiled: markers (B, M, 3)."""
    pk = _packed(rig)
    x = np.empty((R.shape[0], rig.num_markers, 3))
    if len(R):
        _pick(_forward_all, _forward_all_serial, len(R))(_c(R), _c(trans), *pk.kin(), x)
    return x


def robust_cost(rig, R, trans, obs, vis) -> np.ndarray:
    """`fit.track._robust_cost` compiled: (B,) mean of min(residual, 5 cm)^2 over visible markers (m^2)."""
    pk = _packed(rig)
    out = np.empty(R.shape[0])
    if len(R):
        _pick(_robust_cost_all, _robust_cost_all_serial, len(R))(
            _c(R), _c(trans), _c(np.where(vis[..., None], obs, 0.0)), _c(vis, np.bool_), *pk.kin(), out)
    return out


def frame_costs(rig, R, trans, obs, vis, w, prior, cfg, *, pred=None, stiff=None) -> np.ndarray:
    """(B,) the solver's cost at (R, trans) with data weights w (B, M) (for the tests: what both solvers minimize)."""
    B, J = R.shape[:2]
    pk = _packed(rig)
    stiff = np.ones(B) if stiff is None else _c(stiff)
    has_pred, pR, pT, ir, it = _pred_arrays(pred, B, J)
    out = np.empty(B)
    _costs_all(_c(R), _c(trans), _c(np.where(vis[..., None], obs, 0.0)), _c(vis, np.bool_), _c(w), stiff, has_pred,
               pR, pT, ir, it, *pk.kin(), *_prior_arrays(prior), 1.0 / cfg.data_sigma_m ** 2, cfg.pose_prior_weight,
               cfg.limit_weight, out)
    return out


def kernels() -> tuple:
    """The compiled functions of this module that `fit.warmup.warm_up` makes ready (and `fit.warmup.needs_compile`
    looks for)."""
    return (_solve_all, _solve_all_serial, _robust_cost_all, _costs_all, _forward_all, _track_keys, _fill_level,
            _cold_keys)


def toy_rig():
    """(toy model arrays, its BodyShape, the 12 marker vertex ids, a rig of them on its template): the tiny body
    the warm-ups compile on."""
    from body.kinematics import BodyShape, build_marker_rig
    from body.testing import make_toy_smpl_arrays

    toy = make_toy_smpl_arrays(num_betas=2)
    shape = BodyShape.from_model(toy)
    ids = np.arange(0, toy.num_vertices, max(1, toy.num_vertices // 12))[:12]
    zero = np.zeros(shape.num_betas)
    return toy, shape, ids, build_marker_rig(shape, zero, ids, shape.rest_vertices(zero, ids))


def warm_up() -> float:
    """Compile (or load from numba's disk cache) the per-frame solver kernels on a tiny toy body; returns the
    seconds it took. Every later call with real data reuses these (the kernels take the same argument types).
    The tracker's kernels (`track_keys`, `fill_level`) are driven by fit.track: `fit.warmup.warm_up` does all."""
    from fit.config import FitConfig
    from fit.prior import default_pose_prior

    t0 = time.perf_counter()
    rig = toy_rig()[3]
    J = rig.num_joints
    prior, cfg = default_pose_prior(J), FitConfig()
    from fit.solver import Prediction

    for B in (2, PARALLEL_MIN_FRAMES):  # the serial and the parallel kernels
        R = np.broadcast_to(np.eye(3), (B, J, 3, 3)).copy()
        tr = np.zeros((B, 3))
        obs = marker_forward(rig, R, tr)
        vis = np.ones(obs.shape[:2], dtype=bool)
        solve_frames(rig, R, tr, obs, vis, prior, cfg, 1, pred=Prediction(R, tr, np.ones(B), np.ones(B)))
        robust_cost(rig, R, tr, obs, vis)
    frame_costs(rig, R, tr, obs, vis, vis.astype(np.float64), prior, cfg)
    return time.perf_counter() - t0


def _kernel_args(rig, prior, cfg):
    pk = _packed(rig)
    sc = (1.0 / cfg.data_sigma_m ** 2, float(cfg.robust_sigma_m), float(cfg.pose_prior_weight), float(cfg.limit_weight))
    return pk.kin(), pk.jac(), _prior_arrays(prior), sc


def track_keys(rig, prior, cfg, obs_v, vis_v, tim_v, stiff_v, hidden_v, hscale_v, keys, seg_lo, cold_first,
               hypR, hypT, carry, R_v, t_v, out_of_range_rad: float, hard_limits: float,
               cold_ahead: bool = False) -> None:
    """fit.track's key-frame phase in one call (see `_track_keys`): writes R_v (n, J, 3, 3), t_v (n, 3) at the
    keys. carry: (R (2, J, 3, 3), trans (2, 3), time (2,)) or None. hard_limits: the limit weight's factor in
    the re-solves out of a far-out-of-range basin (fit.track.HARD_LIMITS). cold_ahead: every key's cold start is
    solved first, all side by side, and the sequential phase takes it from there when it needs it: the same
    results (a cold start depends on its key's markers only), faster when most keys are lost, slower when few
    are (the unused cold starts are wasted)."""
    J = R_v.shape[1]
    kin, jac, pri, sc = _kernel_args(rig, prior, cfg)
    sch = (sc[0], sc[1], sc[2], sc[3] * float(hard_limits))
    oor_cold = out_of_range_rad if cfg.restart_out_of_range else -1.0
    obs_v, vis_v, stiff_v, keys = _c(obs_v), _c(vis_v, np.bool_), _c(stiff_v), _c(keys, np.int64)
    hypR, hypT = _c(hypR), _c(hypT)
    nk = len(keys) if cold_ahead else 0
    aR, aT, aC = np.empty((nk, J, 3, 3)), np.empty((nk, 3)), np.empty(nk)
    if cold_ahead:
        with numba.parallel_chunksize(1):
            _cold_keys(obs_v, vis_v, stiff_v, keys, hypR, hypT, int(cfg.cold_iters), kin, jac, pri, sc, aR, aT, aC,
                       oor_cold, sch)
    if carry is None:
        cR, cT, ctime = np.zeros((2, J, 3, 3)), np.zeros((2, 3)), np.zeros(2)
    else:
        cR, cT, ctime = (_c(x) for x in carry)
    knobs = np.array([cfg.chain_iters, cfg.cold_iters], dtype=np.int64)
    flags = np.array([(cfg.lost_mm / 1000.0) ** 2, cfg.hidden_velocity_tau_s, cfg.temporal_rot_rad_s,
                      cfg.temporal_trans_m_s, out_of_range_rad, float(cfg.restart_out_of_range)])
    # segments one at a time to whichever thread is free (a static split of five segments over two threads
    # would give one of them three)
    with numba.parallel_chunksize(1):
        _track_keys(obs_v, vis_v, _c(tim_v), stiff_v, _c(hidden_v), _c(hscale_v),
                    keys, _c(seg_lo, np.int64), _c(cold_first, np.bool_), hypR, hypT,
                    carry is not None, cR, cT, ctime, knobs, flags, kin, jac, pri, sc, R_v, t_v, cold_ahead, aR, aT,
                    aC, sch)


def fill_level(rig, prior, cfg, a, b, mid, frac, sr, st, iters: int, skip: bool, need, obs_v, vis_v, stiff_v,
               hscale_v, R_v, t_v, rms_v, solved) -> None:
    """One bisection level of fit.track in one call (see `_fill_level`); R_v, t_v, rms_v, solved in place."""
    _fill_level(_c(a, np.int64), _c(b, np.int64), _c(mid, np.int64), _c(frac), _c(sr), _c(st), int(iters),
                bool(skip), cfg.interp_tol_mm / 1000.0, _c(need, np.int64), _c(obs_v), _c(vis_v, np.bool_),
                _c(stiff_v), _c(hscale_v), *_kernel_args(rig, prior, cfg), R_v, t_v, rms_v, solved)
