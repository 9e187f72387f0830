"""Lab axis conventions: the rotation that takes a lab frame with a given up axis to the project's Y-up frame.

Axes are written as a signed letter ("+Z", "-Y", "Z" = "+Z"). The rotation is proper (det +1), so a
right-handed lab frame stays right-handed; the horizontal axes follow the usual Vicon -> SMPL convention
(Z-up lab: x stays x, lab z becomes y, lab y becomes -z).
"""
from __future__ import annotations

import numpy as np

from core.errors import UserInputError

__all__ = ["AXES", "UNIT_TO_M", "detect_up_axis", "lab_to_y_up", "parse_axis", "y_up_to_lab"]

AXES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

# R such that v_project = R @ v_lab, for each lab up axis.
_R = {
    "+Y": np.eye(3),
    "-Y": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),
    "+Z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "-Z": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "+X": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),
    "-X": np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], float),
}

# POINT:UNITS as found (lower-cased, stripped) -> metres per unit.
UNIT_TO_M = {"mm": 1e-3, "millimeters": 1e-3, "millimetres": 1e-3, "cm": 1e-2, "m": 1.0, "meters": 1.0, "metres": 1.0}


def parse_axis(axis: str) -> str:
    """Normalize 'z', 'Z', '+z' -> '+Z'; UserInputError for anything else."""
    text = str(axis).strip().upper()
    if len(text) == 1:
        text = "+" + text
    if text not in _R:
        raise UserInputError(f"unknown up axis {axis!r}", hint="use one of X, Y, Z with an optional sign, e.g. +Z")
    return text


def lab_to_y_up(up_axis: str) -> np.ndarray:
    """(3, 3) rotation taking lab coordinates with `up_axis` up to project coordinates (Y up)."""
    return _R[parse_axis(up_axis)].copy()


def y_up_to_lab(up_axis: str) -> np.ndarray:
    """(3, 3) rotation taking project coordinates (Y up) to a lab frame with `up_axis` up."""
    return _R[parse_axis(up_axis)].T.copy()


# Canonical labels that sit high (head, neck) and low (feet) on a standing body: the gravity cue when known.
# Vendor spellings included (Motion Analysis THEA, Xsens pTopOfHead, Shadow Head/LeftFoot, BTS "r heel", ART LFOO).
_HIGH = frozenset({"LFHD", "RFHD", "LBHD", "RBHD", "C7", "HEAD", "HEADEND", "THEA", "FHEA", "RHEA", "LHEA",
                   "TOPHEAD", "PTOPOFHEAD", "PC7SPINALPROCESS", "CV7"})
_LOW = frozenset({"LHEE", "RHEE", "LTOE", "RTOE", "LANK", "RANK", "LMT5", "RMT5", "LMT1", "RMT1", "LTO", "RTO",
                  "PLEFTHEELFOOT", "PRIGHTHEELFOOT", "PLEFTTOE", "PRIGHTTOE", "LEFTFOOT", "RIGHTFOOT", "LEFTTOE",
                  "RIGHTTOE", "LEFTHEEL", "RIGHTHEEL", "LHEEL", "RHEEL", "LMET", "RMET", "LFOO", "RFOO",
                  "LFCC", "RFCC", "LFM1", "RFM1", "LFM5", "RFM5"})


def detect_up_axis(points: np.ndarray, labels: tuple[str, ...] | list[str], *, hint: str | None = None) -> tuple[str, str]:
    """Guess the lab's up axis from marker data; returns (axis like '+Z', how it was found, in words).

    points: (T, K, 3) float, any unit, lab frame, NaN where missing. labels: K canonical labels.
    1. Head markers above foot markers (when the labels say which is which): the axis of the mean
       head - foot vector, with its sign.
    2. Otherwise the axis of largest per-frame body extent (a body is taller than it is wide, whatever
       it travels); when no axis stands out (seated, lying, rolling), the axis of the file's view hint
       (POINT:Y_SCREEN), else the axis along which the lowest marker stays steadiest (floor contact).
       The sign: where the body sits (lab origins are on the floor, so the body is on the + side), else
       the hint's sign (unreliable on its own: Qualisys writes -Z for Z-up labs).
    Falls back to `hint`, then '+Z' (the most common lab convention) when there is no data at all.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[0] > 120:  # the axis does not need every frame; nan-percentiles per frame are slow
        pts = pts[np.linspace(0, pts.shape[0] - 1, 120).round().astype(int)]
    labels = list(labels)
    hi = [i for i, x in enumerate(labels) if x in _HIGH]
    lo = [i for i, x in enumerate(labels) if x in _LOW]
    if hi and lo and pts.size:
        with np.errstate(invalid="ignore"), _quiet():
            diff = np.nanmean(pts[:, hi], axis=1) - np.nanmean(pts[:, lo], axis=1)  # (T, 3)
            d = np.nanmedian(diff, axis=0)
        if np.isfinite(d).all() and np.linalg.norm(d) > 0:
            k = int(np.argmax(np.abs(d)))
            if abs(d[k]) > 0.7 * np.linalg.norm(d):
                return ("+" if d[k] > 0 else "-") + "XYZ"[k], "head markers above foot markers"
    hint_axis = None
    if hint:
        try:
            hint_axis = parse_axis(hint)
        except Exception:  # a malformed hint in the file is no reason to fail
            hint_axis = None
    finite = np.isfinite(pts).all(axis=-1)
    if pts.size and finite.sum() >= 3:
        with np.errstate(invalid="ignore"), _quiet():
            ext = np.nanpercentile(pts, 95, axis=1) - np.nanpercentile(pts, 5, axis=1)  # (T, 3)
            ext = np.nanmedian(ext, axis=0)
            centre = np.nanmedian(pts.reshape(-1, 3), axis=0)
            low = np.nanmin(pts, axis=1)  # (T, 3) lowest marker per frame along each axis
            span = np.nanmax(pts.reshape(-1, 3), axis=0) - np.nanmin(pts.reshape(-1, 3), axis=0)
            floor = (np.nanpercentile(low, 90, axis=0) - np.nanpercentile(low, 10, axis=0)) / np.maximum(span, 1e-12)
        if np.isfinite(ext).all() and ext.max() > 0:
            order = np.argsort(ext)[::-1]
            if ext[order[0]] >= 1.3 * ext[order[1]]:
                k, how = int(order[0]), "largest per-frame body extent"
            elif hint_axis is not None:
                # no axis stands out (seated, lying): the capture software's view axis is the better guess
                k, how = "XYZ".index(hint_axis[1]), "POINT:Y_SCREEN (body extent ambiguous)"
            elif np.isfinite(floor).all():
                # lying, rolling or sitting: the body's lowest point stays on the floor while it moves
                k, how = int(np.argmin(floor)), "steadiest lowest point (floor contact)"
            else:
                k, how = int(order[0]), "largest per-frame body extent (ambiguous)"
            if abs(centre[k]) > 0.05 * max(ext[k], 1e-12):
                # lab origins sit on the floor, so the body is on the + side of the up axis
                return ("+" if centre[k] > 0 else "-") + "XYZ"[k], how
            if hint_axis is not None and "XYZ".index(hint_axis[1]) == k:
                return hint_axis, how + ", sign from POINT:Y_SCREEN"
            return "+" + "XYZ"[k], how
    if hint_axis is not None:
        return hint_axis, "POINT:Y_SCREEN (no usable marker data)"
    return "+Z", "default (no usable marker data)"


class _quiet:
    """Silence numpy's all-NaN-slice RuntimeWarnings inside a block (they are expected for gaps)."""

    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)
