"""Evaluation: torso-normalized PCK (SportsCap Tab. 2, after Andriluka et al. 2014), MPJPE, sub-motion accuracy.

PCK@a: a labeled joint (visibility > 0) is correct when its 2D error is below a times the torso size, the
ground-truth distance from Neck to MidHip of the same image. MPJPE: mean 3D distance over the 24 SMPL
joints after centring both skeletons on the pelvis, in millimetres (only with 3D ground truth); PA-MPJPE
the same after a per-frame similarity (Procrustes) alignment, i.e. the articulated pose error alone.
"""
from __future__ import annotations

import numpy as np

from trainer.skeleton import MIDHIP, NECK

__all__ = ["evaluate", "pck", "procrustes_align"]

THRESHOLDS = (0.3, 0.5)


def pck(pred: np.ndarray, gt: np.ndarray, vis: np.ndarray, a: float) -> tuple[float, np.ndarray]:
    """pred, gt: (N, 25, 2); vis: (N, 25). Returns (PCK over all labeled joints, per-image correct counts)."""
    torso = np.linalg.norm(gt[:, NECK] - gt[:, MIDHIP], axis=-1)                 # (N,)
    err = np.linalg.norm(pred - gt, axis=-1)                                        # (N, 25)
    labeled = vis > 0
    ok = (err < a * torso[:, None]) & labeled
    return float(ok.sum() / max(labeled.sum(), 1)), ok


def evaluate(pred2d: np.ndarray, gt2d: np.ndarray, vis: np.ndarray, submotion: np.ndarray, classes,
             logits_argmax: np.ndarray | None = None, pred3d: np.ndarray | None = None,
             gt3d: np.ndarray | None = None) -> dict:
    """Metrics dict: pck@0.3, pck@0.5, per_submotion {name: {pck@0.3, pck@0.5, n}}, submotion_accuracy,
    mpjpe_mm (when 3D given), n. submotion: (N,) int class labels (-1 unknown)."""
    out: dict = {"n": int(len(gt2d))}
    for a in THRESHOLDS:
        out[f"pck@{a}"] = pck(pred2d, gt2d, vis, a)[0]
    per = {}
    for i, name in enumerate(classes):
        sel = submotion == i
        if sel.any():
            per[name] = {f"pck@{a}": pck(pred2d[sel], gt2d[sel], vis[sel], a)[0] for a in THRESHOLDS}
            per[name]["n"] = int(sel.sum())
    out["per_submotion"] = per
    known = submotion >= 0
    if logits_argmax is not None and known.any():
        out["submotion_accuracy"] = float((logits_argmax[known] == submotion[known]).mean())
    if pred3d is not None and gt3d is not None:
        p = pred3d - pred3d[:, :1]
        g = gt3d - gt3d[:, :1]
        out["mpjpe_mm"] = float(1000.0 * np.linalg.norm(p - g, axis=-1).mean())
        out["pa_mpjpe_mm"] = float(1000.0 * np.linalg.norm(procrustes_align(pred3d, gt3d) - gt3d, axis=-1).mean())
    return out


def procrustes_align(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """pred, gt: (N, J, 3) -> pred moved by the similarity (rotation, scale, translation) that best fits gt,
    per frame (Umeyama). PA-MPJPE is the articulated error left after it: global orientation, body size
    and position no longer count."""
    mp, mg = pred.mean(1, keepdims=True), gt.mean(1, keepdims=True)
    P, G = pred - mp, gt - mg
    U, S, Vt = np.linalg.svd(np.einsum("nji,njk->nik", P, G))                 # (N, 3, 3)
    d = np.sign(np.linalg.det(np.einsum("nij,njk->nik", U, Vt)))
    D = np.ones((len(pred), 3))
    D[:, 2] = d
    R = np.einsum("nij,nj,njk->nik", U, D, Vt)                                # P @ R ~ G
    scale = (S * D).sum(1) / np.maximum((P ** 2).sum((1, 2)), 1e-12)
    return scale[:, None, None] * np.einsum("nji,nik->njk", P, R) + mg
