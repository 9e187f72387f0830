"""The arrays of an SMPL-format body model, as every loader produces them and every consumer reads them.

This is the contract between the loaders (official SMPL `.pkl`, smplx-style `.npz`, the built-in default)
and the code that evaluates the model (`body.lbs`, the fitter's kernels). Conventions, stated once:
metres, Y up, +Z forward (the body faces +Z at zero pose), +X is the body's left; zero pose is SMPL's T-pose.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from core.errors import SportscapError

SMPL_JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)
SMPL_PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)


class BodyModelFormatError(SportscapError):
    """A body-model file is damaged, incomplete or not in SMPL format."""


@dataclass(frozen=True, eq=False)
class SMPLArrays:
    """One SMPL-format body model. V vertices, J joints, S shape coefficients, F faces.

    v_template:  (V, 3) float64, metres: rest (zero-pose, zero-shape) vertices.
    shapedirs:   (V, 3, S) float64, metres per unit beta: linear shape blend shapes.
    posedirs:    (V, 3, 9*(J-1)) float64 or None: pose blend shapes over (R_j - I) of joints 1..J-1, flattened
                 row-major per joint, as in SMPL.
    J_regressor: (J, V) float64: rest joint positions = J_regressor @ shaped vertices.
    weights:     (V, J) float64: skinning weights, rows sum to 1.
    parents:     (J,) int64: parent joint index, -1 for the root (index 0); parents come before children.
    faces:       (F, 3) int64: triangles, counter-clockwise seen from outside.
    joint_names: J names; the first 24 follow SMPL order when the model is SMPL-like.
    model_id:    short human name, e.g. "default-anny-smpl24" or "smpl-neutral".
    meta:        provenance and licence text (str -> JSON-able values).
    """

    v_template: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray | None
    J_regressor: np.ndarray
    weights: np.ndarray
    parents: np.ndarray
    faces: np.ndarray
    joint_names: tuple[str, ...]
    model_id: str
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.parents.shape[0])

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    def validate(self, source: str = "<memory>") -> "SMPLArrays":
        """Check shapes, finiteness, the kinematic tree and the weights; raise BodyModelFormatError naming `source`."""
        V, J = self.num_vertices, self.num_joints

        def fail(msg: str) -> None:
            raise BodyModelFormatError(f"not a valid SMPL-format body model: {msg}", path=source)

        checks = [
            (self.v_template.shape == (V, 3), f"v_template has shape {self.v_template.shape}, expected (V, 3)"),
            (self.shapedirs.ndim == 3 and self.shapedirs.shape[:2] == (V, 3),
             f"shapedirs has shape {self.shapedirs.shape}, expected ({V}, 3, S)"),
            (self.J_regressor.shape == (J, V), f"J_regressor has shape {self.J_regressor.shape}, expected ({J}, {V})"),
            (self.weights.shape == (V, J), f"weights has shape {self.weights.shape}, expected ({V}, {J})"),
            (self.faces.ndim == 2 and self.faces.shape[1] == 3, f"faces has shape {self.faces.shape}, expected (F, 3)"),
            (len(self.joint_names) == J, f"{len(self.joint_names)} joint names for {J} joints"),
        ]
        if self.posedirs is not None:
            checks.append((self.posedirs.shape == (V, 3, 9 * (J - 1)),
                           f"posedirs has shape {self.posedirs.shape}, expected ({V}, 3, {9 * (J - 1)})"))
        for ok, msg in checks:
            if not ok:
                fail(msg)
        for name in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights"):
            arr = getattr(self, name)
            if arr is not None and not np.all(np.isfinite(arr)):
                fail(f"{name} contains NaN or infinite values")
        if self.parents[0] != -1 or np.any(self.parents[1:] < 0) or np.any(self.parents[1:] >= np.arange(1, J)):
            fail("parents must list -1 for joint 0 and an earlier joint for every other joint")
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= V):
            fail(f"faces index vertices outside 0..{V - 1}")
        sums = self.weights.sum(axis=1)
        if not np.allclose(sums, 1.0, atol=1e-4):
            worst = int(np.argmax(np.abs(sums - 1.0)))
            fail(f"skinning weights of vertex {worst} sum to {sums[worst]:.6f}, not 1")
        return self

    @cached_property
    def digest(self) -> str:
        """sha256 over the canonical arrays (float64/int64, C order) and joint names: the model's identity.

        Computed once per object (the arrays are never mutated; `dataclasses.replace` makes a new object)."""
        h = hashlib.sha256()
        for name in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "parents", "faces"):
            arr = getattr(self, name)
            h.update(name.encode())
            if arr is None:
                h.update(b"none")
                continue
            arr = np.ascontiguousarray(arr, dtype=np.int64 if arr.dtype.kind in "iu" else np.float64)
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
        h.update("\n".join(self.joint_names).encode())
        return h.hexdigest()
