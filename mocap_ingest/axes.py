"""Lab axis conventions: the rotation that takes a lab frame with a given up axis to the project's Y-up frame.

Axes are written as a signed letter ("+Z", "-Y", "Z" = "+Z"). The rotation is proper (det +1), so a
right-handed lab frame stays right-handed; the horizontal axes follow the usual Vicon -> SMPL convention
(Z-up lab: x stays x, lab z becomes y, lab y becomes -z).
"""
from __future__ import annotations

import numpy as np

from core.errors import UserInputError

__all__ = ["AXES", "parse_axis", "lab_to_y_up", "y_up_to_lab", "UNIT_TO_M"]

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
