"""Synthetic fits of the toy body and their trials, for the report tests (no fitter run)."""
from __future__ import annotations

import numpy as np

from fit.result import Fit
from mocap_ingest.trial import Trial


def make_fit(toy, poses, *, trans=None, noise_mm=3.0, trial_labels=None, drop=(), extra=0, events=(),
             outlier=None, drift=None, valid=None, seed=0):
    """A 'fit' of the toy body with the given poses (T, 24, 3) and its trial (markers = model markers + noise).

    trial_labels: labels of the trial's markers (default: the layout's), `drop`: layout labels the trial lacks,
    extra: how many markers outside the layout the trial also has."""
    from fit.export import fitted_markers

    T = len(poses)
    rng = np.random.default_rng(seed)
    if trans is None:
        trans = np.zeros((T, 3))
        trans[:, 1] = 1.0
    anchors = np.arange(0, toy.num_vertices, toy.num_vertices // 10)[:10]
    labels = tuple(f"M{i}" for i in range(len(anchors)))
    valid = np.ones(T, bool) if valid is None else np.asarray(valid, bool)
    poses = np.where(valid[:, None, None], poses, np.nan)
    trans = np.where(valid[:, None], trans, np.nan)
    resid = np.abs(rng.normal(noise_mm, 1.0, (T, len(anchors))))
    resid[~valid] = np.nan
    present = np.array([lab not in drop for lab in labels])
    resid[:, ~present] = np.nan
    fit = Fit(trial_id="s/t", subject="A01", rate_hz=60.0, betas=np.zeros(4), poses=poses, trans=trans,
              frame_valid=valid, marker_labels=labels, marker_residual_mm=resid,
              outlier=np.zeros((T, len(anchors)), bool) if outlier is None else outlier,
              marker_anchors=anchors, marker_points=toy.v_template[anchors],
              marker_drift_mm=np.zeros(len(anchors)) if drift is None else np.asarray(drift, float),
              layout_vertex_ids=anchors, layout_name="toy", body_model_id=toy.model_id,
              body_model_digest=toy.digest, events=tuple(events),
              summary={"residual_median_mm": noise_mm, "height_m": 1.77})
    markers = fitted_markers(fit, toy) + rng.normal(0, 0.003, (T, len(anchors), 3))
    keep = [i for i, lab in enumerate(labels) if lab not in drop]
    mk = markers[:, keep]
    labs = [labels[i] for i in keep]
    if extra:
        mk = np.concatenate([mk, markers[:, :extra] + 0.05], axis=1)
        labs += [f"X{i}" for i in range(extra)]
    labs = tuple(trial_labels or labs)
    missing = ~np.isfinite(mk).all(axis=2)
    trial = Trial(source="mem", subject="A01", rate_hz=60.0, first_frame=1, labels=labs, raw_labels=labs,
                  markers=mk, missing=missing, residuals=np.zeros(missing.shape),
                  unlabeled=np.zeros((T, 0, 3)), unlabeled_labels=(), events=tuple(events))
    return fit, trial


def arm_wave(T: int = 12) -> np.ndarray:
    poses = np.zeros((T, 24, 3))
    poses[:, 16, 2] = np.linspace(0.0, 1.2, T)  # raise the left arm
    return poses
