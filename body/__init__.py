"""Body models in SMPL format (loaders, linear blend skinning, the built-in default) and marker layouts;
what every stage shares about a body: numpy kinematics and the marker rig (`kinematics`), numpy rotations
(`rotations`, XYZW quaternions), mirroring (`mirror`), BODY_25 keypoints (`keypoints`) and their
self-occlusion (`visibility`). The torch steps of linear blend skinning are `body.lbs`'s (import them from there).

Names that need torch (`BodyModel`, `load_body_model`) are imported on first use,
so `import body` stays light for code that only needs the arrays or the marker vocabulary.
"""
from __future__ import annotations

from core.lazy import lazy_getattr

from body.arrays import SMPL_JOINT_NAMES, SMPL_PARENTS, BodyModelFormatError, SMPLArrays

_LAZY = {
    "BodyModel": "body.model", "BodyOutput": "body.model", "SubsetBodyModel": "body.model",
    "vertex_normals": "body.model",
    "load_body_model": "body.loaders", "load_body_arrays": "body.loaders", "DEFAULT_MODEL_PATH": "body.loaders",
    "truncate_betas": "body.loaders",
}

__all__ = ["SMPL_JOINT_NAMES", "SMPL_PARENTS", "BodyModelFormatError", "SMPLArrays", *_LAZY]


__getattr__ = lazy_getattr(__name__, _LAZY)
