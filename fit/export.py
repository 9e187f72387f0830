"""Export a fit: AMASS .npz (Z-up, SMPL-H `poses`; convention in `body.amass`) and C3D of the fitted
virtual markers under the trial's own labels."""
from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import numpy as np

from body.amass import amass_arrays
from body.arrays import SMPLArrays
from body.markers.labels import split_subject
from core.atomic import atomic_write_bytes
from core.errors import UserInputError
from fit.result import Fit
from body.kinematics import BodyShape, build_marker_rig
from body.rotations import rotvec_to_rotmat
from mocap_ingest.trial import Trial

__all__ = ["EXPORT_SUFFIXES", "export_amass", "export_c3d", "export_format", "fitted_markers",
           "trial_marker_labels"]

EXPORT_SUFFIXES = {"amass": ".npz", "c3d": ".c3d"}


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


def export_format(fmt: str | None, out: str | Path) -> str:
    """The export format for `out`: `fmt` when given (its suffix must match), else the one its suffix names."""
    suffix = Path(out).suffix.lower()
    by_suffix = {v: k for k, v in EXPORT_SUFFIXES.items()}
    if fmt is None:
        if suffix not in by_suffix:
            raise UserInputError(f"cannot tell the export format from the file name {Path(out).name!r}",
                                 hint="name it .npz (AMASS) or .c3d (virtual markers), or pass --format")
        return by_suffix[suffix]
    key = fmt.strip().lower()
    if key not in EXPORT_SUFFIXES:
        raise UserInputError(f"unknown export format {fmt!r}", hint="use --format amass or --format c3d")
    if suffix != EXPORT_SUFFIXES[key]:
        want = Path(out).with_suffix(EXPORT_SUFFIXES[key]).name
        raise UserInputError(f"--format {key} writes a {EXPORT_SUFFIXES[key]} file, not {Path(out).name!r}",
                             hint=f"name it {want}" + (f" or pass --format {by_suffix[suffix]}"
                                                       if suffix in by_suffix else ""))
    return key


def _check_model(fit: Fit, model: SMPLArrays) -> None:
    if model.digest != fit.body_model_digest:
        raise UserInputError(f"the fit was made with body model {fit.body_model_id} ({fit.body_model_digest[:12]}), "
                             f"not {model.model_id} ({model.digest[:12]})", hint="pass the same --body-model")


def export_amass(fit: Fit, model: SMPLArrays, path: str | Path, *, gender: str = "neutral",
                 pose_width: int = 156) -> Path:
    """AMASS .npz (`body.amass.amass_arrays`: Z-up, poses (T, 156) SMPL-H or (T, 72), trans, betas, gender,
    mocap_framerate / mocap_frame_rate, surface_model_type, ...) plus frame_valid (T,), marker_labels and
    marker_residual_mm (T, M); invalid frames hold the nearest valid frame's values. Written atomically.
    `model` must be the fit's body model (its rest root joint places `trans` in the rotated world)."""
    _check_model(fit, model)
    arrays = amass_arrays(_filled(fit.poses, fit.frame_valid), _filled(fit.trans, fit.frame_valid), fit.betas,
                          model, rate_hz=fit.rate_hz, gender=gender, pose_width=pose_width)
    buf = io.BytesIO()
    np.savez(buf, **arrays, frame_valid=fit.frame_valid, marker_labels=np.array(fit.marker_labels),
             marker_residual_mm=fit.marker_residual_mm)
    return atomic_write_bytes(path, buf.getvalue())


def fitted_markers(fit: Fit, model: SMPLArrays) -> np.ndarray:
    """(T, M, 3) m: the latent markers carried by the fitted body; NaN in invalid frames."""
    _check_model(fit, model)
    shape = BodyShape.from_model(model, len(fit.betas))
    rig = build_marker_rig(shape, fit.betas, fit.marker_anchors, fit.marker_points)
    out = np.full((fit.num_frames, len(fit.marker_labels), 3), np.nan)
    v = fit.frame_valid
    if v.any():
        out[v] = rig.forward(rotvec_to_rotmat(fit.poses[v]), fit.trans[v])
    return out


def trial_marker_labels(fit: Fit, trial: Trial) -> list[str]:
    """The fit's layout labels spelled as the trial spells them (CMU `LFWT`, not its canonical `LASI`);
    markers the trial lacks, or whose spelling two layout markers would share, keep the layout label."""
    own = {c: split_subject(r)[1] for c, r in zip(trial.labels, trial.raw_labels)}
    names = [own.get(label, label) for label in fit.marker_labels]
    counts = {n: names.count(n) for n in names}
    return [n if counts[n] == 1 else label for n, label in zip(names, fit.marker_labels)]


def export_c3d(fit: Fit, model: SMPLArrays, path: str | Path, *, labels: Sequence[str] | None = None) -> Path:
    """C3D (mm, Z up) of the fitted virtual markers, with the trial's events; missing in invalid frames.
    labels: one per fit marker (`trial_marker_labels`); default the layout's."""
    from mocap_ingest.c3d_write import write_c3d

    names = list(fit.marker_labels) if labels is None else [str(x) for x in labels]
    if len(names) != len(fit.marker_labels):
        raise UserInputError(f"{len(names)} labels for the fit's {len(fit.marker_labels)} markers")
    write_c3d(path, fitted_markers(fit, model), names, fit.rate_hz, subject=fit.subject, events=fit.events)
    return Path(path)
