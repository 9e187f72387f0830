"""Stage 1's last step: each marker's rest point re-solved from the subject's trials tracked by stage 2.

Stage 1 solves placement jointly with the poses of ~24 frames under annealed (weak) pose priors; stage 2
then tracks every frame under the full prior, so a placement tuned to those few loosely held poses leaves
a steady offset on markers whose segment's pose the prior pulls (CMU 135_02's wrist bars: 13 mm median).
Here the trials are tracked with the calibrated rig and stage 2's own configuration, and each marker's point
is re-solved with the poses fixed (every frame of the trials, up to `refit_frames`). A marker's position is
linear in its rest point (x = A p + c, A the skinning-weighted world rotations of its bones, c the rest), so
the solve is one 3x3 system per marker: exact and cheap, with stage 2's robust (Geman-McClure) weights so
that swaps and ghosts do not move it.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from body.kinematics import MarkerRig
from fit.config import FitConfig
from fit.prior import PosePrior
from fit.solver import robust_weights
from fit.track import track_frames

__all__ = ["placement_frames", "refit_placement", "solve_points"]

_WINDOW = 256  # frames per contiguous window when a subject's trials exceed the frame budget (one segment)


def placement_frames(lengths: Sequence[int], budget: int) -> list[np.ndarray]:
    """Per trial (of `lengths` frames), the frame indices to track: all of them (thinned frames would lose
    the track in fast moves: a somersault thinned to 30 Hz, CMU's kata to 7 Hz), and over `budget` in all, evenly
    spaced contiguous windows of `_WINDOW` frames from each trial, in proportion to its length."""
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
                 prior_weight: np.ndarray) -> np.ndarray:
    """Rest points (M, 3) m minimizing sum_t w[t, m] |x_m(R_t, trans_t; p_m) - obs[t, m]|^2 +
    prior_weight[m] |p_m - rig.points[m]|^2 per marker. R (T, J, 3, 3), trans (T, 3), obs (T, M, 3) m (any
    finite value where w is 0), w (T, M) >= 0, prior_weight (M,) > 0 (a marker never seen keeps its point)."""
    x, (Rw, _, _) = rig.forward(R, trans, with_bones=True)
    A = np.einsum("mk,tmkij->tmij", rig.bone_w, Rw[:, rig.bones])       # (T, M, 3, 3) = dx / dp
    c = x - np.einsum("tmij,mj->tmi", A, rig.points)                    # the rest (pose blend shapes included)
    H = np.einsum("tm,tmki,tmkj->mij", w, A, A) + prior_weight[:, None, None] * np.eye(3)
    g = np.einsum("tm,tmki,tmk->mi", w, A, obs - c) + prior_weight[:, None] * rig.points
    return np.linalg.solve(H, g[..., None])[..., 0]


def refit_placement(rig: MarkerRig, obs: Sequence[np.ndarray], vis: Sequence[np.ndarray],
                    times: Sequence[np.ndarray], prior: PosePrior, cfg: FitConfig,
                    prior_weight: np.ndarray) -> tuple[np.ndarray, float]:
    """Track the `placement_frames` of each trial (obs (T, M, 3) m NaN where missing, vis (T, M), times (T,) s)
    with stage 2's tracker and `rig`, then `solve_points` with stage 2's robust weights. Returns the new points
    (M, 3) m and the median marker residual (mm) of the tracked frames with them."""
    Rs, ts, os_, ws, vs = [], [], [], [], []
    for o, v, t, idx in zip(obs, vis, times, placement_frames([len(t) for t in times], cfg.refit_frames)):
        if len(idx) == 0:
            continue
        trk = track_frames(rig, o[idx], v[idx], t[idx], prior, cfg)
        ok = trk.valid.copy()
        if not ok.any():
            continue
        ov, vv = np.where(v[idx][ok][..., None], o[idx][ok], 0.0), v[idx][ok]
        x = rig.forward(trk.R[ok], trk.trans[ok])
        res = np.linalg.norm(np.where(vv[..., None], x - ov, 0.0), axis=-1)
        ws.append(robust_weights(res, vv, cfg.robust_sigma_m, rig.neighbors) * vv)
        Rs.append(trk.R[ok]), ts.append(trk.trans[ok]), os_.append(ov), vs.append(vv)
    if not Rs:
        return rig.points, float("nan")
    R, tr, o, w, v = (np.concatenate(z) for z in (Rs, ts, os_, ws, vs))
    pts = solve_points(rig, R, tr, o, w, prior_weight)
    res = np.linalg.norm(dataclasses.replace(rig, points=pts).forward(R, tr) - o, axis=-1)[v]
    return pts, float(np.median(res) * 1000) if res.size else float("nan")
