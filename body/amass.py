"""AMASS's `.npz` convention, in one place for every writer (`sportscap fit export`, `sportscap infer`).

What AMASS loaders (human_body_prior, smplx users, most motion-generation code) expect:
- a Z-up world. Ours is Y-up: `Y_UP_TO_Z_UP` takes (x, y, z) to (x, -z, y) (x stays, y becomes z, z
  becomes -y), the same rotation `mocap_ingest.axes.y_up_to_lab("+Z")` gives, so an export of a Z-up lab's
  trial is back in the lab's own coordinates;
- `poses` (T, 156), SMPL-H order, axis-angle: 0:3 root orientation, 3:66 the 21 body joints (SMPL's joints
  1..21, same order), 66:111 the 15 left-hand finger joints, 111:156 the 15 right-hand ones (written as
  zeros). SMPL's joints 22/23 (`left_hand`, `right_hand`, rigid hands at the palm) have no SMPL-H slot:
  they are left out of `poses` (loaders that rebuild SMPL's 72 put zeros there) and kept in
  `smpl_hand_pose` (T, 6). A joint's position depends only on its ancestors' rotations, so leaving them
  out moves no joint; it only turns the hand meshes back to their rest pose. `pose_width=72` writes
  SMPL's 72 values instead;
- `trans` (T, 3) m, `betas` (S,), `gender`, `mocap_framerate` (AMASS releases up to 2019) and
  `mocap_frame_rate` (the SMPL-X release), `surface_model_type`.

Rotating the world by R about the origin is not R applied to `trans`: SMPL rotates the body about its root
joint J0(betas), so x = R0 (y - J0) + J0 + trans for every point y of the rest body, and the rotated body
needs root R @ R0 and trans' = R (trans + J0) - J0.
"""
from __future__ import annotations

import logging
import re

import numpy as np

from body.arrays import SMPLArrays
from core.errors import UserInputError

__all__ = ["POSE_WIDTHS", "Y_UP_TO_Z_UP", "amass_arrays", "body_model_family", "body_model_gender",
           "rotate_world"]

log = logging.getLogger(__name__)

POSE_WIDTHS = (156, 72)
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_FAMILY_NAMES = {"smpl": "SMPL", "smplh": "SMPL-H", "smplx": "SMPL-X"}
_GENDER_WORDS = {"f": "female", "female": "female", "m": "male", "male": "male", "neutral": "neutral"}


def body_model_family(arrays: SMPLArrays) -> str | None:
    """"smpl", "smplh" or "smplx" for a model read from that kind of SMPL-family file (SMPL-H/X files are
    reduced to SMPL's 24 joints on loading, their betas are unchanged); None for the built-in default and
    in-memory models, whose betas are not SMPL betas."""
    meta = arrays.meta
    if meta.get("format") not in ("smpl-pkl", "smplx-npz") or "anny_version" in meta:  # the default, by any path
        return None
    family = meta.get("layout")
    return family if family in ("smpl", "smplh", "smplx") else None


def body_model_gender(arrays: SMPLArrays) -> str | None:
    """The gender an SMPL-family model file names (SMPL_FEMALE.pkl, basicModel_m_lbs_...pkl,
    smplh/female/model.npz), or None when its name says none (or several)."""
    if body_model_family(arrays) is None:
        return None
    source = str(arrays.meta.get("source", "")).replace("\\", "/")
    parts = source.rsplit("/", 2)[-2:]                      # parent folder and file name
    words = {w for part in parts for w in re.split(r"[^a-z]+", part.lower().rsplit(".", 1)[0]) if w}
    found = {_GENDER_WORDS[w] for w in words if w in _GENDER_WORDS}
    return found.pop() if len(found) == 1 else None


def rotate_world(poses: np.ndarray, trans: np.ndarray, root_joint: np.ndarray, R: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The same bodies in a world rotated by R (3, 3): poses (T, J, 3) rad with the root re-oriented,
    trans (T, 3) m; root_joint (3,) m is the rest root joint J0(betas) of the model the poses belong to."""
    from scipy.spatial.transform import Rotation

    poses = np.array(poses, dtype=np.float64)
    trans = np.asarray(trans, dtype=np.float64)
    root = Rotation.from_matrix(R) * Rotation.from_rotvec(poses[:, 0])
    poses[:, 0] = root.as_rotvec()
    return poses, (trans + root_joint) @ R.T - root_joint


def _check_inputs(poses: np.ndarray, pose_width: int) -> None:
    if pose_width not in POSE_WIDTHS:
        raise UserInputError(f"pose width {pose_width} is not one AMASS readers know",
                             hint="use 156 (SMPL-H, AMASS) or 72 (SMPL)")
    if poses.ndim != 3 or poses.shape[1:] != (24, 3):
        raise UserInputError(f"poses must have shape (T, 24, 3) (SMPL's joints), got {poses.shape}")


def amass_arrays(poses: np.ndarray, trans: np.ndarray | None, betas: np.ndarray, model: SMPLArrays, *,
                 rate_hz: float, gender: str = "neutral", pose_width: int = 156,
                 from_frame: str = "sportscap world (Y up)") -> dict[str, np.ndarray]:
    """The AMASS keys for SMPL-24 `poses` (T, 24, 3) rad and `trans` (T, 3) m in a Y-up frame (`from_frame`
    names it), `betas` (S,) of `model`. trans None: there is no metric translation (written as zeros, the
    root re-oriented in place). `gender` is the person's; a model file that names its own gender wins
    (its betas belong to that model; `subject_gender` keeps the person's). Besides AMASS's keys: `smpl_hand_pose`, `up_axis`, `world_rotation`
    (v_file = world_rotation @ v_from_frame), `from_frame`, `body_model_id`, `body_model_digest`, `betas_note`."""
    poses = np.asarray(poses, dtype=np.float64)
    _check_inputs(poses, pose_width)
    betas = np.asarray(betas, dtype=np.float64)
    T = poses.shape[0]
    R = Y_UP_TO_Z_UP
    if trans is None:
        poses, _ = rotate_world(poses, np.zeros((T, 3)), np.zeros(3), R)
        trans_out = np.zeros((T, 3))
    else:
        S = len(betas)
        j0 = model.J_regressor[0] @ (model.v_template + model.shapedirs[:, :, :S] @ betas)
        poses, trans_out = rotate_world(poses, trans, j0, R)
    if pose_width == 156:
        flat = np.concatenate([poses[:, :22].reshape(T, 66), np.zeros((T, 90))], axis=1)
    else:
        flat = poses.reshape(T, 72)
    family = body_model_family(model)
    digest = model.digest
    if family is None:
        note = (f"not SMPL betas: shape coefficients of the body model {model.model_id} (sha256 {digest}); "
                "SMPL, SMPL-H or SMPL-X give another body with them")
    else:
        note = f"{_FAMILY_NAMES[family]} betas of {model.model_id}"
    model_gender = body_model_gender(model)
    if model_gender in ("female", "male") and gender in ("female", "male") and model_gender != gender:
        log.warning("the body model %s is a %s model but the person is %s: gender says %s (the betas belong to "
                    "that model), subject_gender says %s", model.model_id, model_gender, gender, model_gender, gender)
    return {
        "poses": flat, "trans": trans_out, "betas": betas,
        "gender": np.array(model_gender or gender), "subject_gender": np.array(gender),
        "mocap_framerate": np.array(float(rate_hz)), "mocap_frame_rate": np.array(float(rate_hz)),
        "surface_model_type": np.array(family or model.model_id),
        "smpl_hand_pose": poses[:, 22:24].reshape(T, 6),
        "up_axis": np.array("Z"), "world_rotation": R.copy(), "from_frame": np.array(from_frame),
        "body_model_id": np.array(model.model_id), "body_model_digest": np.array(digest),
        "betas_note": np.array(note),
    }

