"""Stage 2: per-frame pose + trans for one trial (betas and markers fixed), warm-started and batched.

Order of work inside a chunk of frames (all frames with enough markers; the others stay NaN):
1. key frames every `key_stride` usable frames are tracked one after another (constant-velocity
   extrapolation as start and temporal term) in segments of `segment_keys` keys that run side by side in
   one batch (a tail shorter than half a segment extends the last one); a segment starts cold (rigid
   alignment, four heading hypotheses, `cold_iters`), except the first segment of a later chunk, which
   continues from the previous chunk's last two frames (`Carry`: this is what makes a resumed fit equal to
   an uninterrupted one); a key whose robust residual says the track was lost is re-initialized cold and
   the better solution kept; a key with a joint far outside its limits (`restart_out_of_range`) is re-solved
   from the previous key's pose without the temporal term and the restart kept where it is in range and
   costs less, and where that finds the same basin, once more with the limits held hard (`HARD_LIMITS`),
   kept where in range and no costlier with them; a cold start far outside a limit is re-solved the same
   way with those joints at rest;
2. the frames between solved ones are filled in by bisection: every midpoint of every gap is solved in one
   batch, started from and pulled toward the geodesic interpolation of its two solved neighbours; on the
   last levels (gaps <= `interp_max_gap`) a midpoint whose interpolated pose already fits its markers as
   well as its neighbours fit theirs (robust RMS within `interp_tol_mm`) keeps it without a solve;
3. `refine_iters` batched sweeps re-solve every frame with both neighbours as the temporal term.
Each step is a batched `solve_frames` call, so the cost is a handful of big array operations per level.
"""
from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import numpy as np
from core.threads import one_blas_thread

from fit.config import FitConfig
from fit.prior import PosePrior
from body.kinematics import MarkerRig, ancestry
from body.rotations import interpolate_rotmats, rotmat_to_rotvec, rotvec_to_rotmat
from fit import compiled
from fit.solver import Prediction, marker_residuals, solve_frames

__all__ = ["Carry", "TrackResult", "track_frames", "usable_frames", "rigid_init", "markers"]

_BATCH = 256  # frames per solver call (keeps the normal matrices in cache)


@dataclass(frozen=True, eq=False)
class Carry:
    """The last two solved frames before a chunk: R (2, J, 3, 3), trans (2, 3), time (2,) s (older first)."""

    R: np.ndarray
    trans: np.ndarray
    time: np.ndarray


@dataclass(frozen=True, eq=False)
class TrackResult:
    """R (T, J, 3, 3) and trans (T, 3), NaN where not valid; valid (T,) bool."""

    R: np.ndarray
    trans: np.ndarray
    valid: np.ndarray

    def carry(self, times: np.ndarray) -> Carry | None:
        idx = np.flatnonzero(self.valid)
        if len(idx) == 0:
            return None
        idx = idx[-2:] if len(idx) >= 2 else np.array([idx[0], idx[0]])
        return Carry(self.R[idx], self.trans[idx], times[idx])


def usable_frames(vis: np.ndarray, cfg: FitConfig) -> np.ndarray:
    """(T,) bool: frames with at least `min_markers` visible markers."""
    return vis.sum(axis=1) >= cfg.min_markers


def _kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimizing sum w |R src + t - dst|^2; src, dst (N, 3), w (N,)."""
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    Hm = (src - cs).T @ ((dst - cd) * w[:, None])
    U, _, Vt = np.linalg.svd(Hm)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cd - R @ cs


def _rigid_rest(rig: MarkerRig) -> tuple[np.ndarray, np.ndarray]:
    """The rest-pose markers (M, 3) and their alignment weights (M,) of `rigid_init`."""
    J = rig.num_joints
    rest = rig.forward(np.broadcast_to(np.eye(3), (1, J, 3, 3)).copy(), np.zeros((1, 3)))[0]
    # Markers skinned to the trunk move least between poses: they dominate the alignment.
    trunk = np.zeros(J)
    trunk[[j for j in (0, 3, 6, 9, 12, 13, 14) if j < J]] = 1.0
    return rest, 0.1 + (rig.bone_w * trunk[rig.bones]).sum(axis=1)


_YAWS = (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi)


def rigid_init(rig: MarkerRig, obs: np.ndarray, vis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root rotation (4, 3, 3) and trans (4, 3) hypotheses for one frame: Kabsch of the rest markers, yawed 0/90/180/270."""
    rest, wt = _rigid_rest(rig)
    m = vis
    R, t = _kabsch(rest[m], obs[m], wt[m])
    # The rig rotates the root about its rest pelvis p0: x = R0 (p - p0) + p0 + trans, so trans = R p0 + t - p0
    # puts the pelvis where the alignment put it, whatever the heading.
    p0 = rig.rest_joints[0]
    trans = R @ p0 + t - p0
    Rs = [R @ rotvec_to_rotmat(np.array([0.0, yaw, 0.0])) for yaw in _YAWS]
    return np.stack(Rs), np.repeat(trans[None], 4, axis=0)


def rigid_init_batch(rig: MarkerRig, obs: np.ndarray, vis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`rigid_init` of B frames at once: (B, 4, 3, 3), (B, 4, 3); obs (B, M, 3) finite, vis (B, M) bool."""
    rest, wt = _rigid_rest(rig)
    B = len(obs)
    if B == 0:
        return np.empty((0, 4, 3, 3)), np.empty((0, 4, 3))
    w = wt[None] * vis
    w = w / w.sum(axis=1, keepdims=True)                                       # (B, M)
    cs = w @ rest
    cd = np.einsum("bm,bmc->bc", w, obs)
    Hm = np.einsum("bmi,bmj->bij", rest[None] - cs[:, None], (obs - cd[:, None]) * w[..., None])
    U, _, Vt = np.linalg.svd(Hm)
    V, Ut = np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2)
    D = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
    D[:, 2, 2] = np.sign(np.linalg.det(V @ Ut))
    R = V @ D @ Ut
    t = cd - (R @ cs[..., None])[..., 0]
    p0 = rig.rest_joints[0]
    trans = (R @ p0) + t - p0
    yaw = rotvec_to_rotmat(np.array([[0.0, y, 0.0] for y in _YAWS]))            # (4, 3, 3)
    return R[:, None] @ yaw[None], np.repeat(trans[:, None], 4, axis=1)


def hidden_share(rig: MarkerRig, vis: np.ndarray) -> np.ndarray:
    """(T, J) share (0..1) of what a joint's rotation is measured by that is not visible; vis (T, M) bool.

    A joint's rotation is seen through the markers it moves (skinned to it or below it) against the markers
    of its ancestors' own segments. When the markers below go (occlusion) nothing but the prior constrains it;
    when the ancestors' go (a diver's trunk under water, only the legs seen) the visible markers still show the
    limb's world orientation, but not how it splits between this joint and those above it. Either way the
    prior's mean pose is the wrong answer for a joint that was elsewhere a frame ago: the tracker makes the
    joint keep its last pose (its velocity fades) and tightens its temporal term. The ancestor side counts in
    proportion to the share of the whole body that is hidden, so that a few gaps in a well-seen frame (one
    pelvis marker occluded in a tuck) leave the hips free while a body under water holds its shape.
    """
    anc = ancestry(rig.parents)                                                       # (J, J) a is b or above b
    bw = rig.bone_w.astype(np.float64)
    infl = np.einsum("mk,jmk->mj", bw, anc[:, rig.bones].astype(np.float64))           # (M, J) j moves m
    own = np.zeros((len(bw), len(rig.parents)))                                        # (M, J) m on j's segment
    np.add.at(own, (np.repeat(np.arange(len(bw)), bw.shape[1]), rig.bones.ravel()), bw.ravel())
    above = (anc & ~np.eye(len(rig.parents), dtype=bool)).astype(np.float64)          # strict ancestors
    v = vis.astype(np.float64)

    def share(weights: np.ndarray) -> np.ndarray:
        total = weights.sum(axis=0)
        seen = v @ weights
        return np.clip(np.where(total > 0, 1.0 - seen / np.where(total > 0, total, 1.0), 0.0), 0.0, 1.0)

    below = share(infl)
    chain = share(own @ above)                                                          # (T, J); 0 for the root
    return np.maximum(below, chain * below[:, :1])


def _robust_cost(rig, R, trans, obs, vis, cfg: FitConfig) -> np.ndarray:
    """(B,) mean of min(residual, 5 cm)^2 over visible markers (m^2): a track-loss score."""
    if cfg.solver == "compiled":
        return compiled.robust_cost(rig, R, trans, obs, vis)
    res = np.nan_to_num(marker_residuals(rig, R, trans, obs, vis), nan=0.0)
    n = np.maximum(vis.sum(axis=1), 1)
    return (np.minimum(res, 0.05) ** 2 * vis).sum(axis=1) / n


OUT_OF_RANGE_RAD = 0.3  # past a joint's soft limit by this much: a wrong basin, not a body
HARD_LIMITS = 100.0     # a re-solve out of such a basin holds the limits this many times harder


def _limit_excess(R: np.ndarray, prior: PosePrior) -> np.ndarray:
    """(B, J, 3) rad by which each rotation-vector component lies outside the prior's limits (0 inside)."""
    return np.nan_to_num(np.abs(prior.limit_violation(rotmat_to_rotvec(R))), nan=0.0)


def out_of_range(R: np.ndarray, prior: PosePrior) -> np.ndarray:
    """(B,) frames with a joint more than OUT_OF_RANGE_RAD outside its limits; R (B, J, 3, 3)."""
    return _limit_excess(R, prior).max(axis=(1, 2)) > OUT_OF_RANGE_RAD


def _limited_cost(rig, R, trans, obs, vis, prior: PosePrior, cfg: FitConfig) -> np.ndarray:
    """(B,) robust marker cost in units of data_sigma_m, summed over visible markers, plus the limit term."""
    data = _robust_cost(rig, R, trans, obs, vis, cfg) * np.maximum(vis.sum(axis=1), 1) / cfg.data_sigma_m ** 2
    over = _limit_excess(R, prior)
    return data + cfg.limit_weight * np.einsum("bji,bji->b", over, over)


def markers(rig: MarkerRig, R: np.ndarray, trans: np.ndarray, cfg: FitConfig) -> np.ndarray:
    """`rig.forward(R, trans)` (B, M, 3), compiled unless cfg.solver is the numpy reference."""
    return compiled.marker_forward(rig, R, trans) if cfg.solver == "compiled" else rig.forward(R, trans)


_CPUS = os.cpu_count() or 1


def _threads() -> int:
    return max(1, min(_CPUS, int(os.environ.get("SPORTSCAP_FIT_THREADS", "2"))))


_POOL: ThreadPoolExecutor | None = None


def _solve_batched(rig, R, trans, obs, vis, prior, cfg, iters, pred, stiff):
    """solve_frames over all frames. The compiled solver takes them in one call (its frame loop is spread over
    the threads); the numpy one in batches of <= _BATCH frames, big levels on a small thread pool (numpy
    releases the GIL in the heavy calls). Frames are independent, so the result does not depend on threading."""
    global _POOL
    if cfg.solver == "compiled":
        compiled.set_threads(_threads())
        return compiled.solve_frames(rig, R, trans, obs, vis, prior, cfg, iters, pred=pred, stiff=stiff)
    outR, outT = np.empty_like(R), np.empty_like(trans)

    def one(s):
        sl = slice(s, s + _BATCH)
        p = None if pred is None else Prediction(pred.R[sl], pred.trans[sl], pred.sig_rot[sl], pred.sig_trans[sl])
        outR[sl], outT[sl] = solve_frames(rig, R[sl], trans[sl], obs[sl], vis[sl], prior, cfg, iters,
                                          pred=p, stiff=stiff[sl])

    starts = list(range(0, len(R), _BATCH))
    if len(starts) > 1 and _threads() > 1:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(_threads(), thread_name_prefix="fit")
        list(_POOL.map(one, starts))
    else:
        for s in starts:
            one(s)
    return outR, outT


def _sigmas(dt: np.ndarray, cfg: FitConfig) -> tuple[np.ndarray, np.ndarray]:
    dt = np.abs(np.asarray(dt, dtype=np.float64))
    return np.maximum(cfg.temporal_rot_rad_s * dt, 0.01), np.maximum(cfg.temporal_trans_m_s * dt, 0.003)


def _extrapolate(R0, t0, tm0, R1, t1, tm1, tm2):
    """Constant-velocity prediction at time tm2 from frames (tm0, tm1) (batched over the first axis)."""
    span = tm1 - tm0
    ratio = np.where(np.abs(span) > 0, (tm2 - tm1) / np.where(span == 0, 1.0, span), 0.0)
    ratio = np.clip(ratio, -1.0, 1.0)
    vel = rotmat_to_rotvec(np.swapaxes(R0, -1, -2) @ R1)
    Rp = R1 @ rotvec_to_rotmat(vel * ratio[:, None, None])
    return Rp, t1 + (t1 - t0) * ratio[:, None]


def track_frames(
    rig: MarkerRig,
    obs: np.ndarray,
    vis: np.ndarray,
    times: np.ndarray,
    prior: PosePrior,
    cfg: FitConfig,
    carry: Carry | None = None,
    progress: Callable[[int, int], None] | None = None,
    cold_ahead: bool = False,
) -> TrackResult:
    """Fit T frames. obs (T, M, 3) m (NaN where missing), vis (T, M) bool, times (T,) s.
    progress(solved, usable): after each key-frame step and each fill-in level (frames with a pose so far).
    cold_ahead: the compiled solver solves every key's cold start up front, side by side (the same result;
    for a caller whose keys are mostly lost, stage 1's quick track on the template body)."""
    # One BLAS thread: every product here is small; threaded OpenBLAS only spins against the solver's threads.
    with one_blas_thread():
        return _track_frames(rig, obs, vis, times, prior, cfg, carry, progress, cold_ahead)


def _track_frames(rig, obs, vis, times, prior, cfg, carry, progress, cold_ahead) -> TrackResult:
    T, M = vis.shape
    J = rig.num_joints
    obs = np.where(vis[..., None], obs, 0.0)
    valid = usable_frames(vis, cfg)
    R_out = np.full((T, J, 3, 3), np.nan)
    t_out = np.full((T, 3), np.nan)
    vidx = np.flatnonzero(valid)
    if len(vidx) == 0:
        return TrackResult(R_out, t_out, valid)
    stiff_all = np.minimum(M / np.maximum(vis.sum(axis=1), 1), cfg.prior_stiff_max).astype(np.float64)
    hidden_v = hidden_share(rig, vis[vidx])                                      # (n, J)
    hscale_v = 1.0 / (1.0 + cfg.temporal_hidden_gain * hidden_v)                  # temporal sigma factor
    n = len(vidx)
    keys = list(range(0, n, cfg.key_stride))
    if keys[-1] != n - 1:
        keys.append(n - 1)
    keys = np.array(keys)
    solved = np.zeros(n, dtype=bool)
    R_v = np.full((n, J, 3, 3), np.nan)
    t_v = np.full((n, 3), np.nan)

    rms_v = np.full(n, np.nan)  # robust RMS residual (m) of solved frames, for the interpolation test

    def solve_at(pos, R0, T0, pred, iters):
        f = vidx[pos]
        R1, T1 = _solve_batched(rig, R0, T0, obs[f], vis[f], prior, cfg, iters, pred, stiff_all[f])
        R_v[pos], t_v[pos] = R1, T1
        solved[pos] = True
        rms_v[pos] = np.nan

    # 1. key frames: several segments tracked side by side (one batch), each sequentially from its start
    seg = max(2, cfg.segment_keys)
    segs = [keys[i:i + seg] for i in range(0, len(keys), seg)]
    if len(segs) > 1 and len(segs[-1]) < seg // 2:
        # a short tail would buy little parallelism for one more cold start (3x less accurate than a warm
        # one, and at a trial's end, e.g. a diver's entry, often on few markers): it extends the last segment
        segs[-2:] = [np.concatenate(segs[-2:])]
    obs_v, vis_v = obs[vidx], vis[vidx]
    tim_v, stiff_v = times[vidx], stiff_all[vidx]

    hard = dataclasses.replace(cfg, limit_weight=cfg.limit_weight * HARD_LIMITS)

    def _in_range_no_costlier(R1, T1, R0, T0, o, v):
        """(B,) where the candidate R1, T1 is within the limits and costs no more than R0, T0 (markers plus the
        limits held hard: a joint far past its range is a wrong basin unless the markers insist)."""
        return ~out_of_range(R1, prior) & (_limited_cost(rig, R1, T1, o, v, prior, hard)
                                           <= _limited_cost(rig, R0, T0, o, v, prior, hard))

    def cold(pos):
        """Rigid init + four heading hypotheses, many iterations; best robust cost per frame."""
        P = len(pos)
        R0 = np.broadcast_to(np.eye(3), (4 * P, J, 3, 3)).copy()
        T0 = np.zeros((4 * P, 3))
        for i, p in enumerate(pos):
            Rr, tr = rigid_init(rig, obs_v[p], vis_v[p])
            R0[4 * i:4 * i + 4, 0], T0[4 * i:4 * i + 4] = Rr, tr
        rep = np.repeat(np.asarray(pos), 4)
        Rc, Tc = _solve_batched(rig, R0, T0, obs_v[rep], vis_v[rep], prior, cfg, cfg.cold_iters, None,
                                stiff_all[vidx[rep]])
        cost = _robust_cost(rig, Rc, Tc, obs_v[rep], vis_v[rep], cfg).reshape(P, 4)
        best = np.argmin(cost, axis=1) + 4 * np.arange(P)
        Rb, Tb, cb = Rc[best], Tc[best], cost.min(axis=1)
        if cfg.restart_out_of_range:
            # a cold start far past a limit (a forearm wound through 180 deg from the rest pose): re-solved with
            # those joints back at rest and the limits held hard; kept where in range and no costlier with the
            # limits held hard
            bad = np.flatnonzero(out_of_range(Rb, prior))
            if len(bad):
                pb = np.asarray(pos)[bad]
                R0 = Rb[bad].copy()
                R0[_limit_excess(R0, prior).max(axis=2) > OUT_OF_RANGE_RAD] = np.eye(3)
                R1, T1 = _solve_batched(rig, R0, Tb[bad], obs_v[pb], vis_v[pb], prior, hard, cfg.cold_iters, None,
                                        stiff_all[vidx[pb]])
                ok = _in_range_no_costlier(R1, T1, Rb[bad], Tb[bad], obs_v[pb], vis_v[pb])
                Rb[bad[ok]], Tb[bad[ok]] = R1[ok], T1[ok]
                cb[bad[ok]] = _robust_cost(rig, R1[ok], T1[ok], obs_v[pb[ok]], vis_v[pb[ok]], cfg)
        return Rb, Tb, cb

    if cfg.solver == "compiled":
        # the whole phase in one compiled call: each segment's keys in order on one thread, segments side by side
        seg_lo = np.cumsum([0] + [len(sg) for sg in segs])
        cold_first = np.array([i != 0 or carry is None for i in range(len(segs))])
        hypR, hypT = rigid_init_batch(rig, obs_v[keys], vis_v[keys])
        compiled.set_threads(_threads())
        compiled.track_keys(rig, prior, cfg, obs_v, vis_v, tim_v, stiff_v, hidden_v, hscale_v,
                            keys, seg_lo, cold_first, hypR, hypT,
                            None if carry is None else (carry.R, carry.trans, carry.time), R_v, t_v, OUT_OF_RANGE_RAD,
                            HARD_LIMITS, cold_ahead)
        solved[keys] = True
        if progress is not None:
            progress(int(solved.sum()), n)
    else:
        hist: list[list[int]] = [[] for _ in segs]
        cold_segs = [i for i in range(len(segs)) if i != 0 or carry is None]
        if cold_segs:
            pos = np.array([segs[i][0] for i in cold_segs])
            Rc, Tc, _ = cold(pos)
            R_v[pos], t_v[pos] = Rc, Tc
            solved[pos] = True
            for i in cold_segs:
                hist[i].append(int(segs[i][0]))
        for step in range(max(len(sg) for sg in segs)):
            todo = [(i, int(sg[step])) for i, sg in enumerate(segs) if step < len(sg) and not solved[sg[step]]]
            if not todo:
                continue
            # constant-velocity predictions for all segments of this step in one call: from the carry (segment 0
            # of a later chunk, no key yet), from the last two keys, or (one key so far) the last key itself
            pos = np.array([p for _, p in todo])
            tm2 = tim_v[pos]
            two = [k for k, (i, _) in enumerate(todo) if len(hist[i]) != 1]
            one = [k for k, (i, _) in enumerate(todo) if len(hist[i]) == 1]
            b_idx = np.array([hist[i][-1] if hist[i] else -1 for i, _ in todo])
            Rp, tp = np.empty((len(todo), J, 3, 3)), np.empty((len(todo), 3))
            tm1 = np.where(b_idx >= 0, tim_v[np.maximum(b_idx, 0)], carry.time[1] if carry is not None else 0.0)
            if one:
                Rp[one], tp[one] = R_v[b_idx[one]], t_v[b_idx[one]]
            if two:
                R0, t0, tm0, R1, t1 = [], [], [], [], []
                for k in two:
                    h = hist[todo[k][0]]
                    if not h:  # segment 0 after a carry
                        R0.append(carry.R[0]), t0.append(carry.trans[0]), tm0.append(carry.time[0])
                        R1.append(carry.R[1]), t1.append(carry.trans[1])
                    else:
                        R0.append(R_v[h[-2]]), t0.append(t_v[h[-2]]), tm0.append(tim_v[h[-2]])
                        R1.append(R_v[h[-1]]), t1.append(t_v[h[-1]])
                Rp[two], tp[two] = _extrapolate(np.stack(R0), np.stack(t0), np.array(tm0), np.stack(R1), np.stack(t1),
                                                tm1[two], tm2[two])
            dt = tm2 - tm1
            # A hidden joint's velocity was measured by frames that saw it: it keeps the seen share of it, and
            # at least a part that fades with hidden_velocity_tau_s (limbs decelerate; a constant velocity
            # would carry a joint through its range, stopping it at once leaves it where it was last seen).
            last = np.array([hist[i][-1] if hist[i] else -1 for i, _ in todo])
            Rlast = np.where((last >= 0)[:, None, None, None], R_v[np.maximum(last, 0)],
                             carry.R[1][None] if carry is not None else Rp)
            fade = np.exp(-np.abs(dt) / max(cfg.hidden_velocity_tau_s, 1e-6))
            hold = np.minimum(hidden_v[pos], 1.0 - fade[:, None])
            Rp = interpolate_rotmats(Rlast, Rp, 1.0 - hold)
            sr, st = _sigmas(dt, cfg)
            solve_at(pos, Rp, tp, Prediction(Rp, tp, sr[:, None] * hscale_v[pos], st), cfg.chain_iters)
            # Lost track (fast turn, long gap, bad start)? Re-initialize those keys cold and keep the better.
            cost = _robust_cost(rig, R_v[pos], t_v[pos], obs_v[pos], vis_v[pos], cfg)
            lost = cost > (cfg.lost_mm / 1000.0) ** 2
            if np.any(lost):
                Rc, Tc, cc = cold(pos[lost])
                better = cc < cost[lost]
                lp = pos[lost][better]
                R_v[lp], t_v[lp] = Rc[better], Tc[better]
            # A joint far past its limits is a basin the temporal term would hold on to (a fast forearm twist
            # at a tennis contact wound the elbow through 180 deg, which then reads as hyperextended): re-solve
            # those keys from the last key's pose with no temporal pull; keep it where it is in range and costs
            # less (markers plus limits).
            if cfg.restart_out_of_range:
                bad = out_of_range(R_v[pos], prior) & (last >= 0)
                if np.any(bad):
                    pb = pos[bad]
                    R_keep, t_keep = R_v[pb].copy(), t_v[pb].copy()
                    c_keep = _limited_cost(rig, R_keep, t_keep, obs_v[pb], vis_v[pb], prior, cfg)
                    solve_at(pb, R_v[last[bad]], t_v[last[bad]], None, cfg.cold_iters)
                    worse = out_of_range(R_v[pb], prior) | (
                        _limited_cost(rig, R_v[pb], t_v[pb], obs_v[pb], vis_v[pb], prior, cfg) > c_keep)
                    R_v[pb[worse]], t_v[pb[worse]] = R_keep[worse], t_keep[worse]
                    if np.any(worse):
                        # the restart found the wound basin too: once more from the last key, limits held hard
                        pw, lw_ = pb[worse], last[bad][worse]
                        f = vidx[pw]
                        Rh, Th = _solve_batched(rig, R_v[lw_], t_v[lw_], obs[f], vis[f], prior, hard, cfg.cold_iters,
                                                None, stiff_all[f])
                        ok = _in_range_no_costlier(Rh, Th, R_v[pw], t_v[pw], obs_v[pw], vis_v[pw])
                        R_v[pw[ok]], t_v[pw[ok]] = Rh[ok], Th[ok]
            for i, p in todo:
                hist[i].append(p)
            if progress is not None:
                progress(int(solved.sum()), n)

    # 2. bisection fill-in between solved frames
    while not solved.all():
        s = np.flatnonzero(solved)
        if not solved[0] or not solved[-1]:  # cannot happen: keys include both ends
            raise RuntimeError("tracker left an end frame unsolved")
        a, b = s[:-1], s[1:]
        gap = (b - a) >= 2
        a, b = a[gap], b[gap]
        mid = (a + b) // 2
        ta, tb, tm = times[vidx[a]], times[vidx[b]], times[vidx[mid]]
        frac = (tm - ta) / np.where(tb > ta, tb - ta, 1.0)
        sr, st = _sigmas(np.minimum(tm - ta, tb - tm), cfg)
        # wide gaps (few frames, rough interpolation) get the key-frame iterations, the last levels fewer
        gapw = np.median(b - a)
        iters = cfg.level_iters + 1 if gapw > 4 else (cfg.level_iters if gapw > 2 else max(1, cfg.level_iters - 1))
        skip = cfg.interp_tol_mm >= 0 and gapw <= cfg.interp_max_gap
        if cfg.solver == "compiled":
            # the level in one compiled call: interpolation, the skip test below and the solves, frame by frame
            need = np.unique(np.concatenate([a, b])) if skip else np.empty(0, dtype=np.int64)
            need = need[np.isnan(rms_v[need])]
            compiled.set_threads(_threads())
            compiled.fill_level(rig, prior, cfg, a, b, mid, frac, sr, st, iters, skip, need, obs_v, vis_v,
                                stiff_v, hscale_v, R_v, t_v, rms_v, solved)
        else:
            Ri = interpolate_rotmats(R_v[a], R_v[b], np.broadcast_to(frac[:, None], (len(a), J)))
            ti = t_v[a] + (t_v[b] - t_v[a]) * frac[:, None]
            todo = np.ones(len(mid), dtype=bool)
            if skip:
                # A midpoint whose interpolated pose already fits its markers as well as its two solved neighbours
                # fit theirs (within interp_tol_mm robust RMS) keeps the interpolation: one forward pass instead
                # of a solve. Only the data decides; fast or jerky frames fail the test and are solved.
                need = np.unique(np.concatenate([a, b])[np.isnan(rms_v[np.concatenate([a, b])])])
                if len(need):
                    rms_v[need] = np.sqrt(_robust_cost(rig, R_v[need], t_v[need], obs_v[need], vis_v[need], cfg))
                rms_i = np.sqrt(_robust_cost(rig, Ri, ti, obs_v[mid], vis_v[mid], cfg))
                keep = rms_i <= np.maximum(rms_v[a], rms_v[b]) + cfg.interp_tol_mm / 1000.0
                R_v[mid[keep]], t_v[mid[keep]] = Ri[keep], ti[keep]
                solved[mid[keep]] = True
                rms_v[mid[keep]] = rms_i[keep]
                todo = ~keep
            if todo.any():
                m2 = mid[todo]
                solve_at(m2, Ri[todo], ti[todo],
                         Prediction(Ri[todo], ti[todo], sr[todo, None] * hscale_v[m2], st[todo]), iters)
        if progress is not None:
            progress(int(solved.sum()), n)

    # 3. refinement sweeps with both neighbours fixed (Jacobi)
    for _ in range(cfg.refine_iters):
        if n < 3:
            break
        p = np.arange(1, n - 1)
        ta, tb, tm = times[vidx[p - 1]], times[vidx[p + 1]], times[vidx[p]]
        frac = (tm - ta) / np.where(tb > ta, tb - ta, 1.0)
        Ri = interpolate_rotmats(R_v[p - 1], R_v[p + 1], np.broadcast_to(frac[:, None], (len(p), J)))
        ti = t_v[p - 1] + (t_v[p + 1] - t_v[p - 1]) * frac[:, None]
        sr, st = _sigmas(np.minimum(tm - ta, tb - tm), cfg)
        solve_at(p, R_v[p], t_v[p], Prediction(Ri, ti, sr[:, None] * hscale_v[p], st), 1)

    R_out[vidx], t_out[vidx] = R_v, t_v
    return TrackResult(R_out, t_out, valid)
