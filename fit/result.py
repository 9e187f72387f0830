"""`Fit`: what the fitter hands out for one trial (T frames in, T rows out), and its quality summary."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mocap_ingest.trial import Event

__all__ = ["Fit", "quality_summary"]


@dataclass(frozen=True, eq=False)
class Fit:
    """SMPL parameters of one trial. T frames, J joints, M layout markers, S betas.

    betas: (S,); poses: (T, J, 3) rad axis-angle, SMPL order, NaN where frame_valid is False; trans: (T, 3) m;
    frame_valid: (T,) bool; marker_labels: M layout labels; marker_residual_mm: (T, M) fitted-to-observed
    distance in mm, NaN where the marker is missing; outlier: (T, M) bool, down-weighted as a swap / ghost /
    bad sample; marker_anchors: (M,) vertex each latent marker is skinned like; marker_points: (M, 3) m rest-pose
    latent marker positions on the shaped body; marker_drift_mm: (M,) slide from the layout vertex in stage 1.
    """

    trial_id: str
    subject: str | None
    rate_hz: float
    betas: np.ndarray
    poses: np.ndarray
    trans: np.ndarray
    frame_valid: np.ndarray
    marker_labels: tuple[str, ...]
    marker_residual_mm: np.ndarray
    outlier: np.ndarray
    marker_anchors: np.ndarray
    marker_points: np.ndarray
    marker_drift_mm: np.ndarray
    layout_vertex_ids: np.ndarray
    layout_name: str
    body_model_id: str
    body_model_digest: str
    events: tuple[Event, ...] = ()
    config: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    code_version: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])


def quality_summary(residual_mm: np.ndarray, outlier: np.ndarray, frame_valid: np.ndarray, labels, betas,
                    height_m: float, *, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Residual statistics over visible, non-outlier samples of valid frames; flags; shape."""
    res = np.where(frame_valid[:, None], residual_mm, np.nan)
    good = np.isfinite(res) & ~outlier
    vals = res[good]
    cnt = good.sum(axis=1)
    per_frame = np.where(cnt > 0, np.where(good, res, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.nan)
    vis_count = np.isfinite(res).sum(axis=0)
    out_rate = np.where(vis_count > 0, outlier.sum(axis=0) / np.maximum(vis_count, 1), 0.0)
    flagged = [str(l) for l, r in zip(labels, out_rate) if r > 0.05]
    T = len(frame_valid)
    summary = {
        "frames": int(T),
        "frames_valid": int(frame_valid.sum()),
        "frames_invalid": int(T - frame_valid.sum()),
        "residual_mean_mm": float(np.mean(vals)) if vals.size else None,
        "residual_median_mm": float(np.median(vals)) if vals.size else None,
        "residual_p95_mm": float(np.percentile(vals, 95)) if vals.size else None,
        "share_frames_over_20mm": float(np.mean(per_frame[frame_valid] > 20.0)) if frame_valid.any() else None,
        "outlier_samples": int(outlier.sum()),
        "flagged_frames": int(np.any(outlier, axis=1).sum()),
        "flagged_markers": flagged,
        "betas": [float(b) for b in betas],
        "height_m": float(height_m),
    }
    if extra:
        summary.update(extra)
    return summary
