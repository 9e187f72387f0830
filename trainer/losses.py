"""Losses of the Motion Embedding Module (SportsCap Eq. 5-9) plus the sub-motion cross-entropy.

L_prior = ||W (alpha_bar - alpha_hat)||_2 with W the artifact's prior weights (smaller for larger
eigenvalues) and alpha_bar the training set's mean coefficients (zero for centred PCA coefficients; the
per-sample ground-truth coefficients with `prior_target="gt"`).
L_data  = visibility-weighted mean 2D joint distance (normalized crop units).
L_smpl  = ||theta - theta_hat||_2 + ||beta - beta_hat||_2 over the samples that have ground truth.
L_mem   = w_prior L_prior + w_data L_data + w_smpl L_smpl (paper: 1, 10, 2); total = L_mem + w_cls L_cls.
L_cls   = cross-entropy of the sub-motion head, optionally class-weighted (`class_balanced_weights`): the rare
          sub-motions of a sport (a dive's twist and entry are a few frames each) otherwise lose to the common
          ones, whose prior alone makes them the better guess for any ambiguous frame.
Each term is averaged over the batch. Norms use sqrt(x + eps) so that gradients stay finite at zero.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["LossWeights", "Losses", "class_balanced_weights", "classification_loss", "data_loss", "prior_loss",
           "smpl_loss", "total_loss"]

_EPS = 1e-8


@dataclass(frozen=True)
class LossWeights:
    prior: float = 1.0
    data: float = 10.0
    smpl: float = 2.0
    cls: float = 1.0
    occluded: float = 0.5   # L_data weight of "labeled but not visible" joints (visible: 1, not labeled: 0)


@dataclass(frozen=True)
class Losses:
    total: Tensor
    prior: Tensor
    data: Tensor
    smpl: Tensor
    cls: Tensor

    def as_floats(self) -> dict[str, float]:
        return {k: float(getattr(self, k).detach()) for k in ("total", "prior", "data", "smpl", "cls")}


def _norm(x: Tensor) -> Tensor:
    return torch.sqrt((x * x).sum(-1) + _EPS)


def prior_loss(alpha: Tensor, target: Tensor, weights: Tensor) -> Tensor:
    """alpha, target, weights: (B, K) (weights 0 beyond K_m) -> scalar mean of ||W (target - alpha)||."""
    return _norm(weights * (target - alpha)).mean()


def data_loss(pred: Tensor, gt: Tensor, weight: Tensor) -> Tensor:
    """pred, gt: (B, J, 2); weight: (B, J) >= 0 -> scalar weighted mean joint distance."""
    d = _norm(pred - gt)
    return (weight * d).sum() / weight.sum().clamp_min(1e-6)


def smpl_loss(theta: Tensor, theta_gt: Tensor, betas: Tensor, betas_gt: Tensor, has_gt: Tensor) -> Tensor:
    """theta(_gt): (B, D); betas (B, S), betas_gt (B, S'); has_gt: (B,) bool -> scalar (0 when none has it)."""
    S = min(betas.shape[1], betas_gt.shape[1])
    per = _norm(theta - theta_gt) + _norm(betas[:, :S] - betas_gt[:, :S])
    w = has_gt.float()
    return (w * per).sum() / w.sum().clamp_min(1.0)


def class_balanced_weights(labels, num_classes: int):
    """(M,) float32 cross-entropy weights from training labels (N,) in [0, M) (-1: unlabelled, ignored):
    w_c = N / (M' n_c) over the M' classes present, so every present class carries the same total weight and
    a uniformly labelled set gets all ones; classes with no training frame get 0 (they cannot be learned)."""
    import numpy as np

    lab = np.asarray(labels, np.int64)
    n = np.bincount(lab[lab >= 0], minlength=num_classes)[:num_classes].astype(np.float64)
    present = n > 0
    out = np.zeros(num_classes, np.float32)
    if present.any():
        out[present] = n[present].sum() / (present.sum() * n[present])
    return out


def classification_loss(logits: Tensor, labels: Tensor, class_weights: Tensor | None = None) -> Tensor:
    """logits (B, M), labels (B,) (-1 ignored), class_weights (M,) or None -> scalar cross-entropy; weighted,
    it is the weighted mean over the labelled frames (torch's normalization by the summed target weights)."""
    return torch.nn.functional.cross_entropy(logits, labels, weight=class_weights, ignore_index=-1)


def total_loss(pred, batch: dict, alpha_target: Tensor | None, prior_weights: Tensor | None,
               w: LossWeights, class_weights: Tensor | None = None) -> Losses:
    """pred: model.Prediction; batch: joints2d (B,25,2), visibility (B,25), submotion (B,), and optionally
    theta (B, 69) ground-truth body pose (joints 1..23), betas (B, S), has_gt (B,); alpha_target/prior_weights: (B, K) or None (no L_prior);
    class_weights: (M,) sub-motion cross-entropy weights or None (unweighted)."""
    zero = pred.joints2d.new_zeros(())
    vis = batch["visibility"]
    weight = (vis == 2).float() + w.occluded * (vis == 1).float()
    l_data = data_loss(pred.joints2d, batch["joints2d"], weight)
    l_prior = zero
    if pred.alpha is not None and prior_weights is not None and w.prior != 0:
        l_prior = prior_loss(pred.alpha, alpha_target, prior_weights)
    l_smpl = zero
    if "theta" in batch and w.smpl != 0:
        body = pred.poses[:, 1:].flatten(1)  # joints 1..23: the root is camera-relative and checked by L_data
        l_smpl = smpl_loss(body, batch["theta"], pred.betas, batch["betas"], batch["has_gt"])
    labels = batch["submotion"]
    l_cls = zero
    if w.cls != 0 and bool((labels >= 0).any()):
        l_cls = classification_loss(pred.logits, labels, class_weights)
    total = w.prior * l_prior + w.data * l_data + w.smpl * l_smpl + w.cls * l_cls
    return Losses(total=total, prior=l_prior, data=l_data, smpl=l_smpl, cls=l_cls)
