"""Export a fit: AMASS-style .npz (every SMPL tool reads it) and C3D of the fitted virtual markers."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from body.arrays import SMPLArrays
from core.atomic import atomic_write_bytes
from core.errors import UserInputError
from mocap_ingest.fit.result import Fit
from mocap_ingest.fit.rig import BodyShape, build_rig
from mocap_ingest.fit.rotations import rotvec_to_rotmat

__all__ = ["export_amass", "export_c3d", "fitted_markers"]


def _filled(arr: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Invalid rows replaced by the nearest valid row (AMASS readers do not expect NaN); `frame_valid` says which."""
    if valid.all() or not valid.any():
        return np.nan_to_num(arr)
    idx = np.flatnonzero(valid)
    pos = np.clip(np.searchsorted(idx, np.arange(len(valid))), 0, len(idx) - 1)
    prev = np.clip(pos - 1, 0, len(idx) - 1)
    t = np.arange(len(valid))
    near = np.where(np.abs(idx[prev] - t) <= np.abs(idx[pos] - t), idx[prev], idx[pos])
    return arr[near]


def export_amass(fit: Fit, path: str | Path, *, gender: str = "neutral") -> Path:
    """poses (T, 3J) (72 for SMPL), trans (T, 3), betas (S,), gender, mocap_framerate, surface_model_type,
    plus frame_valid (T,) and marker residuals; written atomically."""
    T, J = fit.poses.shape[:2]
    buf = io.BytesIO()
    np.savez(buf, poses=_filled(fit.poses, fit.frame_valid).reshape(T, 3 * J),
             trans=_filled(fit.trans, fit.frame_valid), betas=np.asarray(fit.betas), gender=np.array(gender),
             mocap_framerate=np.array(float(fit.rate_hz)), surface_model_type=np.array(fit.body_model_id),
             frame_valid=fit.frame_valid, marker_labels=np.array(fit.marker_labels),
             marker_residual_mm=fit.marker_residual_mm)
    return atomic_write_bytes(path, buf.getvalue())


def fitted_markers(fit: Fit, model: SMPLArrays) -> np.ndarray:
    """(T, M, 3) m: the latent markers carried by the fitted body; NaN in invalid frames."""
    if model.digest() != fit.body_model_digest:
        raise UserInputError(f"the fit was made with body model {fit.body_model_id} ({fit.body_model_digest[:12]}), "
                             f"not {model.model_id} ({model.digest()[:12]})", hint="pass the same --body-model")
    shape = BodyShape.from_model(model, len(fit.betas))
    rig = build_rig(shape, fit.betas, fit.marker_anchors, fit.marker_points)
    out = np.full((fit.num_frames, len(fit.marker_labels), 3), np.nan)
    v = fit.frame_valid
    if v.any():
        out[v] = rig.forward(rotvec_to_rotmat(fit.poses[v]), fit.trans[v])
    return out


def export_c3d(fit: Fit, model: SMPLArrays, path: str | Path) -> Path:
    """C3D (mm, Z up) of the fitted virtual markers, with the trial's events; missing in invalid frames."""
    from mocap_ingest.c3d_write import write_c3d

    write_c3d(path, fitted_markers(fit, model), list(fit.marker_labels), fit.rate_hz,
              subject=fit.subject, events=fit.events)
    return Path(path)
