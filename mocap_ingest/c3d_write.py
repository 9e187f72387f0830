"""Write C3D files the way a Vicon Nexus export looks (for simulated sessions and fit export).

Input is in project conventions (metres, Y up, NaN = missing); the file gets lab conventions (mm, Z up by
default), converted here at the edge. Every missing sample gets residual -1 (the C3D "invalid" flag), valid
ones their residual; POINT:SCALE is negative (float storage) and small so residuals keep 0.01 mm steps;
POINT:RATE is always set (ezc3d aborts the whole process when it is missing). The write is atomic.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from core.atomic import atomic_path
from core.errors import UserInputError
from mocap_ingest.axes import UNIT_TO_M, parse_axis, y_up_to_lab
from mocap_ingest.trial import Event

__all__ = ["write_c3d", "POINT_SCALE"]

# Float storage (negative scale); |scale| is the residual quantum in file units. Vicon Nexus writes -0.01 mm.
POINT_SCALE = -0.01


def _check_markers(markers: np.ndarray, labels: Sequence[str], what: str) -> np.ndarray:
    arr = np.asarray(markers, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise UserInputError(f"{what} must have shape (T, K, 3), got {arr.shape}")
    if arr.shape[1] != len(labels):
        raise UserInputError(f"{what}: {arr.shape[1]} points but {len(labels)} labels")
    return arr


def _to_lab(points_m: np.ndarray, up_axis: str, scale_to_unit: float) -> np.ndarray:
    """(T, K, 3) metres Y-up -> (4, K, T) lab units, w = 1, NaN where missing."""
    lab = points_m @ y_up_to_lab(up_axis).T / scale_to_unit
    out = np.ones((4, lab.shape[1], lab.shape[0]), dtype=np.float64)
    out[:3] = lab.transpose(2, 1, 0)
    return out


def write_c3d(
    path: str | Path,
    markers: np.ndarray,
    labels: Sequence[str],
    rate_hz: float,
    *,
    subject: str | None = None,
    events: Iterable[Event] = (),
    first_frame: int = 0,
    units: str = "mm",
    up_axis: str = "Z",
    residuals: np.ndarray | None = None,
    unlabeled: np.ndarray | None = None,
    unlabeled_labels: Sequence[str] = (),
    marker_set: str = "",
    is_static: bool = False,
    manufacturer: str = "Vicon",
    software: str = "sportscap",
    version: str = "",
) -> Path:
    """Write one subject's markers (plus optional unlabeled points) to a C3D file at `path`; returns it.

    markers:   (T, K, 3) float, metres, project Y up; NaN (any coordinate) = missing -> residual -1.
    labels:    K marker labels without prefix; with `subject` they are written "Subject:LABEL" (Nexus style).
    residuals: (T, K) metres, optional (default 0.5 mm where present); ignored where missing.
    unlabeled: (T, G, 3) metres Y up, optional ghost points written after the markers, labels default "*0"...
    first_frame: 0-based number of the first stored frame (the C3D header stores first_frame + 1);
               event times are written as (first_frame + event.frame) / rate_hz (event.time_s is ignored,
               so events exported from a trial with another first frame still land on their frames).
    units, up_axis: the lab conventions of the file ("mm"/"cm"/"m"; "Z", "+Y", ...).
    """
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise UserInputError(f"rate_hz must be > 0, got {rate_hz}")
    unit_key = str(units).strip().lower()
    if unit_key not in ("mm", "cm", "m"):
        raise UserInputError(f"units must be mm, cm or m, got {units!r}")
    if first_frame < 0:
        raise UserInputError(f"first_frame must be >= 0, got {first_frame}")
    up = parse_axis(up_axis)
    labels = [str(x) for x in labels]
    pts = _check_markers(markers, labels, "markers")
    T = pts.shape[0]
    ghost_labels = list(unlabeled_labels)
    if unlabeled is not None:
        ghosts = np.asarray(unlabeled, dtype=np.float64)
        if not ghost_labels:
            ghost_labels = [f"*{i}" for i in range(ghosts.shape[1] if ghosts.ndim == 3 else 0)]
        ghosts = _check_markers(ghosts, ghost_labels, "unlabeled")
        if ghosts.shape[0] != T:
            raise UserInputError(f"unlabeled has {ghosts.shape[0]} frames, markers {T}")
    else:
        ghosts = np.zeros((T, 0, 3))
        ghost_labels = []

    prefix = f"{subject}:" if subject else ""
    all_labels = [prefix + x for x in labels] + ghost_labels
    if len(set(all_labels)) != len(all_labels):
        dup = sorted({x for x in all_labels if all_labels.count(x) > 1})
        raise UserInputError(f"duplicated labels {', '.join(dup)}")
    allpts = np.concatenate([pts, ghosts], axis=1)
    K = allpts.shape[1]
    missing = ~np.isfinite(allpts).all(axis=2)  # (T, K)
    to_unit = UNIT_TO_M[unit_key]

    res = np.full((T, K), 0.5e-3)
    if residuals is not None:
        r = np.asarray(residuals, dtype=np.float64)
        if r.shape != (T, pts.shape[1]):
            raise UserInputError(f"residuals must have shape {(T, pts.shape[1])}, got {r.shape}")
        res[:, : pts.shape[1]] = np.clip(np.nan_to_num(r, nan=0.5e-3), 0.0, None)
    res = res / to_unit
    res[missing] = -1.0

    data = _to_lab(np.where(missing[..., None], 0.0, allpts), up, to_unit)
    data[:3][:, missing.T] = 0.0  # missing: zeros + residual -1 (what Nexus writes)

    import ezc3d  # heavy and can abort the process on bad parameters: only after all checks

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([float(rate_hz)])
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(all_labels)
    c["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = tuple("" for _ in all_labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = [unit_key]
    c["parameters"]["POINT"]["SCALE"]["value"] = np.array([POINT_SCALE])
    c["header"]["points"]["first_frame"] = int(first_frame)
    c["data"]["points"] = data
    c["data"]["meta_points"]["residuals"] = res.T[None, :, :]
    c["data"]["meta_points"]["camera_masks"] = np.zeros((7, K, T), dtype=bool)

    c.add_parameter("TRIAL", "ACTUAL_START_FIELD", [first_frame + 1, 0])
    c.add_parameter("TRIAL", "ACTUAL_END_FIELD", [first_frame + T, 0])
    c.add_parameter("TRIAL", "CAMERA_RATE", [float(rate_hz)])
    c.add_parameter("SUBJECTS", "USED", [1 if subject else 0])
    c.add_parameter("SUBJECTS", "NAMES", [subject or ""])
    c.add_parameter("SUBJECTS", "LABEL_PREFIXES", [prefix])
    c.add_parameter("SUBJECTS", "USES_PREFIXES", [1 if subject else 0])
    c.add_parameter("SUBJECTS", "IS_STATIC", [1 if is_static else 0])
    c.add_parameter("SUBJECTS", "MARKER_SETS", [marker_set])
    c.add_parameter("MANUFACTURER", "COMPANY", [manufacturer])
    c.add_parameter("MANUFACTURER", "SOFTWARE", [software])
    c.add_parameter("MANUFACTURER", "VERSION_LABEL", [version])
    c.add_parameter("SPORTSCAP", "UP_AXIS", [up])  # our own record; readers still detect the axis from data

    events = list(events)
    outside = [e.label for e in events if not 0 <= int(e.frame) < T]
    if outside:
        raise UserInputError(f"events outside the {T} frames: {', '.join(outside[:5])}")
    if events:
        # the frame is the authority (Event.frame indexes the arrays written here); time_s is not used
        times = np.array([(first_frame + e.frame) / rate_hz for e in events], dtype=np.float64)
        minutes = np.floor(times / 60.0)
        c.add_parameter("EVENT", "USED", [len(events)])
        c.add_parameter("EVENT", "TIMES", np.stack([minutes, times - 60.0 * minutes]))
        c.add_parameter("EVENT", "LABELS", [e.label for e in events])
        c.add_parameter("EVENT", "CONTEXTS", [e.context for e in events])
        c.add_parameter("EVENT", "DESCRIPTIONS", ["" for _ in events])
        c.add_parameter("EVENT", "SUBJECTS", [subject or "" for _ in events])
        c.add_parameter("EVENT", "ICON_IDS", [0 for _ in events])
        c.add_parameter("EVENT", "GENERIC_FLAGS", [0 for _ in events])

    path = Path(path)
    with atomic_path(path) as tmp:
        # ezc3d appends ".c3d" to any other name: write to "<tmp>.c3d" and move it onto the temp path.
        named = tmp.with_name(tmp.name + ".c3d")
        try:
            c.write(str(named))
            os.replace(named, tmp)
        finally:
            with contextlib.suppress(FileNotFoundError):
                named.unlink()
    return path
