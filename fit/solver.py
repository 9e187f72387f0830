"""Batched Levenberg-Marquardt over many frames at once: pose + trans per frame, body and markers fixed.

Per frame the unknowns are 3 per joint (a right-composed rotation increment, see `body.kinematics`) and 3 for trans.
The cost is a sum of squares, each term scaled so that a typical deviation costs 1:
  data      sum_m w_m |x_m - o_m|^2 / data_sigma^2, w_m from Geman-McClure IRLS (outliers -> w ~ 0)
  prior     stiff * pose_prior_weight * (theta_j - mu_j)^T P_j (theta_j - mu_j) over joints 1..J-1
  limits    limit_weight * hinge(theta - hi, lo - theta)^2
  temporal  |log(R_pred_j^T R_j)|^2 / sig_rot^2 + |t - t_pred|^2 / sig_trans^2 (when a prediction is given)
Frames are independent, so B frames make one (B, 3J+3, 3J+3) batched solve; each frame accepts or rejects
its own step (LM damping per frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fit.config import FitConfig
from fit.prior import PosePrior
from body.kinematics import MarkerRig
from body.rotations import right_jacobian_inv, rotmat_to_rotvec, rotvec_to_rotmat

__all__ = ["Prediction", "solve_frames", "robust_weights", "marker_residuals", "assemble"]


@dataclass(frozen=True, eq=False)
class Prediction:
    """Where each frame is expected to be (temporal term): R (B, J, 3, 3), trans (B, 3), sigmas rad / m:
    sig_rot (B,) or per joint (B, J), sig_trans (B,)."""

    R: np.ndarray
    trans: np.ndarray
    sig_rot: np.ndarray
    sig_trans: np.ndarray


def robust_weights(res: np.ndarray, vis: np.ndarray, sigma: float, neighbors: np.ndarray | None = None) -> np.ndarray:
    """Geman-McClure IRLS weights (B, M) from residual norms (B, M) m; the scale adapts to each frame's median.

    A marker is only treated as an outlier when it is off on its own: if most of its visible segment
    neighbours (`neighbors` (M, M)) are off too, the body is wrong there (a limb not yet converged), not
    the label, and the marker keeps full weight so that it can pull the limb back.
    """
    r = np.where(vis, res, 0.0)
    cnt = vis.sum(axis=1, keepdims=True)
    med = np.where(cnt > 0, np.sort(np.where(vis, r, np.inf), axis=1)[np.arange(len(r)), np.maximum(cnt[:, 0] - 1, 0) // 2][:, None], sigma)
    s = np.maximum(sigma, 2.0 * med)
    w = (s * s / (s * s + r ** 2)) ** 2
    if neighbors is not None:
        bad = ((r > s) & vis).astype(np.float64)
        nvis = vis.astype(np.float64) @ neighbors
        frac = (bad @ neighbors) / np.maximum(nvis, 1.0)
        w = np.where((frac >= 0.5) & (nvis >= 2), 1.0, w)
    return np.where(vis, w, 0.0)


def marker_residuals(rig: MarkerRig, R: np.ndarray, trans: np.ndarray, obs: np.ndarray, vis: np.ndarray) -> np.ndarray:
    """(B, M) distance (m) between fitted and observed markers, NaN where not visible."""
    x = rig.forward(R, trans)
    d = np.linalg.norm(x - np.where(vis[..., None], obs, 0.0), axis=-1)
    return np.where(vis, d, np.nan)


def _prior_terms(theta, prior: PosePrior, cfg: FitConfig, stiff):
    """Cost (B,), gradient (B, J, 3) and Hessian blocks (B, J, 3, 3) of prior + limits w.r.t. local increments."""
    Jr = right_jacobian_inv(theta)                                   # (B, J, 3, 3)
    JrT = np.swapaxes(Jr, -1, -2)
    d = theta - prior.mean
    sw = (cfg.pose_prior_weight * stiff)[:, None, None]
    Pd = np.einsum("jik,bjk->bji", prior.precision, d) * sw
    cost = np.einsum("bji,bji->b", d, Pd)
    g = (JrT @ Pd[..., None])[..., 0]
    H = (JrT @ prior.precision[None]) @ Jr * sw[..., None]
    over = prior.limit_violation(theta)
    if np.any(over):
        lw = cfg.limit_weight
        cost = cost + lw * np.einsum("bji,bji->b", over, over)
        g = g + lw * (JrT @ over[..., None])[..., 0]
        H = H + lw * (JrT * (over != 0)[:, :, None, :]) @ Jr
    return cost, g, H


def _cost_at(x, R, trans, obs, vis, w, prior_sub, cfg, stiff, pred):
    """Cost (B,) at (R, trans) whose markers are x (B, M, 3), with fixed data weights w (B, M); residual norms."""
    r = np.where(vis[..., None], x - obs, 0.0)
    rr = np.einsum("bmc,bmc->bm", r, r)
    cost = np.einsum("bm,bm->b", w, rr) / cfg.data_sigma_m ** 2
    theta = rotmat_to_rotvec(R)
    cost = cost + _prior_terms(theta[:, 1:], prior_sub, cfg, stiff)[0]
    if pred is not None:
        e = rotmat_to_rotvec(np.swapaxes(pred.R, -1, -2) @ R)
        cost = cost + np.einsum("bji,bji,bj->b", e, e, _rot_weights(pred, R.shape[1]))
        dt = trans - pred.trans
        cost = cost + np.einsum("bi,bi->b", dt, dt) / pred.sig_trans ** 2
    return cost, np.sqrt(rr)


def _rot_weights(pred: Prediction, J: int) -> np.ndarray:
    """(B, J) 1 / sig_rot^2 of the temporal rotation term."""
    ir = 1.0 / np.asarray(pred.sig_rot, dtype=np.float64) ** 2
    return np.broadcast_to(ir[:, None], (len(ir), J)) if ir.ndim == 1 else ir


def _sub(prior: PosePrior) -> PosePrior:
    return PosePrior(prior.mean[1:], prior.precision[1:], prior.lo[1:], prior.hi[1:], prior.name)


def assemble(rig, R, trans, obs0, vis, wd, prior_sub, cfg, stiff, pred, fwd=None):
    """Normal equations of B frames: H (B, n, n), g (B, n), cost (B,); wd (B, M) data weights incl. 1/sigma^2.

    fwd: the (x, bones) of `rig.forward(R, trans, with_bones=True)` when the caller has them already."""
    B, J = R.shape[:2]
    n = 3 * J + 3
    diag = np.arange(n)
    x, bones = rig.forward(R, trans, with_bones=True) if fwd is None else fwd
    r = np.where(vis[..., None], x - obs0, 0.0)                     # (B, M, 3)
    H = np.zeros((B, n * n))
    g = np.zeros((B, n))
    for mids, ids, jac in rig.jacobian_blocks(bones):
        m = len(mids)
        Jm = jac.reshape(B, 3 * m, -1)
        Jw = (jac * wd[:, mids, None, None]).reshape(B, 3 * m, -1)
        flat = (ids[:, None] * n + ids[None, :]).ravel()
        H[:, flat] += np.matmul(np.swapaxes(Jw, 1, 2), Jm).reshape(B, -1)
        g[:, ids] += np.matmul(np.swapaxes(Jw, 1, 2), r[:, mids].reshape(B, 3 * m, 1))[..., 0]
    H = H.reshape(B, n, n)
    theta = rotmat_to_rotvec(R)
    c_p, g_p, H_p = _prior_terms(theta[:, 1:], prior_sub, cfg, stiff)
    jj = np.arange(3, 3 * J).reshape(J - 1, 3)
    g[:, 3:3 * J] += g_p.reshape(B, -1)
    H[:, jj[:, :, None], jj[:, None, :]] += H_p
    cost = np.einsum("bm,bmc,bmc->b", wd, r, r) + c_p
    if pred is not None:
        e = rotmat_to_rotvec(np.swapaxes(pred.R, -1, -2) @ R)       # d e / d incr = Jr_inv(e) ~ I (e small)
        ir = _rot_weights(pred, J)                                    # (B, J)
        g[:, : 3 * J] += (e * ir[:, :, None]).reshape(B, -1)
        H[:, diag[: 3 * J], diag[: 3 * J]] += np.repeat(ir, 3, axis=1)
        it = 1.0 / pred.sig_trans ** 2
        dtr = trans - pred.trans
        g[:, 3 * J:] += dtr * it[:, None]
        H[:, diag[3 * J:], diag[3 * J:]] += it[:, None]
        cost = cost + np.einsum("bji,bji,bj->b", e, e, ir) + np.einsum("bi,bi->b", dtr, dtr) * it
    return H, g, cost, r


def solve_frames(
    rig: MarkerRig,
    R: np.ndarray,
    trans: np.ndarray,
    obs: np.ndarray,
    vis: np.ndarray,
    prior: PosePrior,
    cfg: FitConfig,
    iters: int,
    *,
    pred: Prediction | None = None,
    stiff: np.ndarray | None = None,
    robust: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Run `iters` LM iterations on B frames. R (B, J, 3, 3), trans (B, 3), obs (B, M, 3) m, vis (B, M) bool.

    Returns the new (R, trans); inputs are not modified.
    """
    B, J = R.shape[:2]
    n = 3 * J + 3
    if stiff is None:
        stiff = np.ones(B)
    obs0 = np.where(vis[..., None], obs, 0.0)
    sub = _sub(prior)
    lam = np.full(B, 1e-3)
    inv_s2 = 1.0 / cfg.data_sigma_m ** 2
    diag = np.arange(n)
    fwd = rig.forward(R, trans, with_bones=True)
    res = np.linalg.norm(np.where(vis[..., None], fwd[0] - obs0, 0.0), axis=-1)
    for it in range(iters):
        w = robust_weights(res, vis, cfg.robust_sigma_m, rig.neighbors) if robust else vis.astype(np.float64)
        wd = w * inv_s2
        H, g, cost0, _ = assemble(rig, R, trans, obs0, vis, wd, sub, cfg, stiff, pred, fwd)
        H[:, diag, diag] *= 1.0 + lam[:, None]
        H[:, diag, diag] += 1e-9
        step = -np.linalg.solve(H, g[..., None])[..., 0]
        R_new = R @ rotvec_to_rotmat(step[:, : 3 * J].reshape(B, J, 3))
        t_new = trans + step[:, 3 * J:]
        # The forward pass at the new state prices the step and, where accepted, linearizes the next iteration.
        fwd_new = rig.forward(R_new, t_new, with_bones=it + 1 < iters)
        x_new = fwd_new[0] if isinstance(fwd_new, tuple) else fwd_new
        cost1, res1 = _cost_at(x_new, R_new, t_new, obs0, vis, w, sub, cfg, stiff, pred)
        ok = cost1 <= cost0
        res = np.where(ok[:, None], res1, res)
        R = np.where(ok[:, None, None, None], R_new, R)
        trans = np.where(ok[:, None], t_new, trans)
        lam = np.where(ok, np.maximum(lam / 3.0, 1e-7), np.minimum(lam * 5.0, 1e4))
        if it + 1 < iters:
            if ok.all():
                fwd = fwd_new
            elif ok.any():
                (x0, (Rw0, pw0, y0)), (x1, (Rw1, pw1, y1)) = fwd, fwd_new
                o3 = ok[:, None, None]
                fwd = (np.where(o3, x1, x0), (np.where(ok[:, None, None, None], Rw1, Rw0), np.where(o3, pw1, pw0),
                                              np.where(ok[:, None, None, None], y1, y0)))
    return R, trans
