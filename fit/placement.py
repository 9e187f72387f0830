"""Stage 1's last step: each marker's rest point re-solved from the subject's trials tracked by stage 2.

Stage 1 solves placement jointly with the poses of ~24 frames under annealed (weak) pose priors; stage 2
then tracks every frame under the full prior, so a placement tuned to those few loosely held poses leaves
a steady offset on markers whose segment's pose the prior pulls (CMU 135_02's wrist bars: 13 mm median).
Here the trials are tracked with the calibrated rig and stage 2's own configuration, and each marker's point
is re-solved with the poses fixed (stage 2's key frames of the trials, up to `refit_frames` frames). A marker's position is
linear in its rest point (x = A p + c, A the skinning-weighted world rotations of its bones, c the rest), so
the solve is one 3x3 system per marker: exact and cheap, with stage 2's robust (Geman-McClure) weights so
that swaps and ghosts do not move it.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from body.kinematics import MarkerRig, chain_transforms
from fit.config import FitConfig
from fit.prior import PosePrior
from fit.solver import robust_weights
from fit.track import markers, track_frames

__all__ = ["placement_frames", "refit_placement", "solve_points"]

_WINDOW = 256  # frames per contiguous window when a subject's trials exceed the frame budget (one segment)


def placement_frames(lengths: Sequence[int], budget: int) -> list[np.ndarray]:
    """Per trial (of `lengths` frames), the frames whose keys are tracked: all of them, as stage 2 sees them
    (a thinned sequence loses the track in fast moves: a somersault thinned to 30 Hz, CMU's kata to 7 Hz),
    and over `budget` in all, evenly spaced contiguous windows of `_WINDOW` frames from each trial, in
    proportion to its length."""
    total = sum(lengths)
    if total <= budget:
        return [np.arange(n) for n in lengths]
    out = []
    for n in lengths:
        windows = max(1, int(round(n * budget / total / _WINDOW)))
        starts = np.linspace(0, max(n - _WINDOW, 0), windows).astype(int)
        out.append(np.unique(np.concatenate([np.arange(s, min(s + _WINDOW, n)) for s in starts])))
    return out


def solve_points(rig: MarkerRig, R: np.ndarray, trans: np.ndarray, obs: np.ndarray, w: np.ndarray,
                 prior_weight: np.ndarray, cfg: FitConfig) -> np.ndarray:
    """Rest points (M, 3) m minimizing sum_t w[t, m] |x_m(R_t, trans_t; p_m) - obs[t, m]|^2 +
    prior_weight[m] |p_m - rig.points[m]|^2 per marker. R (T, J, 3, 3), trans (T, 3), obs (T, M, 3) m (any
    finite value where w is 0), w (T, M) >= 0, prior_weight (M,) > 0 (a marker never seen keeps its point)."""
    T, M = w.shape
    Rw, _ = chain_transforms(R, rig.parents, rig.rest_joints)
    A = np.zeros((T, M, 3, 3))                                           # dx / dp: skinning-weighted rotations
    for k in range(rig.bones.shape[1]):
        A += rig.bone_w[None, :, k, None, None] * Rw[:, rig.bones[:, k]]
    c = markers(rig, R, trans, cfg) - (A @ rig.points[None, :, :, None])[..., 0]   # the rest (pose blend shapes too)
    Am = np.swapaxes(A, 0, 1).reshape(M, 3 * T, 3)                       # per marker: the stacked 3x3 blocks
    wm = np.repeat(w.T, 3, axis=1)[..., None]                            # (M, 3T, 1)
    r = np.swapaxes(obs - c, 0, 1).reshape(M, 3 * T, 1)
    At = np.swapaxes(Am, 1, 2)
    H = At @ (wm * Am) + prior_weight[:, None, None] * np.eye(3)
    g = (At @ (wm * r))[..., 0] + prior_weight[:, None] * rig.points
    return np.linalg.solve(H, g[..., None])[..., 0]


def refit_placement(rig: MarkerRig, obs: Sequence[np.ndarray], vis: Sequence[np.ndarray],
                    times: Sequence[np.ndarray], prior: PosePrior, cfg: FitConfig,
                    prior_weight: np.ndarray) -> tuple[np.ndarray, float]:
    """Track the key frames among the `placement_frames` of each trial (obs (T, M, 3) m NaN where missing,
    vis (T, M), times (T,) s) with stage 2's tracker and `rig`, then `solve_points` with stage 2's robust weights. Returns the new points
    (M, 3) m and the median marker residual (mm) of the tracked frames with them."""
    keys_only = dataclasses.replace(cfg, key_stride=1)
    Rs, ts, os_, ws, vs = [], [], [], [], []
    for o, v, t, idx in zip(obs, vis, times, placement_frames([len(t) for t in times], cfg.refit_frames)):
        if len(idx) == 0:
            continue
        # stage 2's key frames only, tracked as stage 2 tracks them (its chain of keys `key_stride` apart,
        # the same segments); its in-between frames would cost 2-4x more for the same placement within 0.4 mm
        idx = idx[::cfg.key_stride]
        trk = track_frames(rig, o[idx], v[idx], t[idx], prior, keys_only)
        ok = trk.valid
        if not ok.any():
            continue
        ov, vv = np.where(v[idx][ok][..., None], o[idx][ok], 0.0), v[idx][ok]
        res = np.linalg.norm(np.where(vv[..., None], markers(rig, trk.R[ok], trk.trans[ok], cfg) - ov, 0.0), axis=-1)
        ws.append(robust_weights(res, vv, cfg.robust_sigma_m, rig.neighbors) * vv)
        Rs.append(trk.R[ok]), ts.append(trk.trans[ok]), os_.append(ov), vs.append(vv)
    if not Rs:
        return rig.points, float("nan")
    R, tr, o, w, v = (np.concatenate(z) for z in (Rs, ts, os_, ws, vs))
    pts = solve_points(rig, R, tr, o, w, prior_weight, cfg)
    res = np.linalg.norm(markers(dataclasses.replace(rig, points=pts), R, tr, cfg) - o, axis=-1)[v]
    return pts, float(np.median(res) * 1000)
