"""Motions in, network inputs out: per-frame SMPL poses -> 90 resampled frames of canonical joints, bones and the
body rotations that the prior projects to alpha.

Readers: a fit (`.h5`, sportscap.fit), an AMASS-style `.npz` (`sportscap fit export`, `sportscap infer`'s
smpl.npz; Z-up, turned back to Y-up with its `world_rotation`), or a simulator ground-truth `.truth.npz`.

Canonical frame (so that the heading of the trial, where it happened and the athlete's size do not matter):
the pelvis of the first frame is the origin, the world is turned about Y so that the first frames' hip axis
(left hip - right hip) points along +X (the athlete faces +Z, as SMPL's rest pose), and lengths are divided by
the athlete's rest height. The pelvis trajectory is kept (not re-centred per frame): a back and a reverse dive
rotate the same way and differ only in where the body travels. Frames the fit marks invalid are filled by
linear interpolation from their valid neighbours before resampling.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from body.arrays import SMPL_PARENTS
from parsing.errors import MissingFileError, ParseInputError

__all__ = ["FRAMES", "Motion", "Features", "read_motion", "motion_features", "fill_invalid", "resample",
           "alpha_features", "bones", "prior_channels"]

FRAMES = 90                      # SportsCap re-samples every clip to 90 frames
PARENTS = np.array(SMPL_PARENTS)


@dataclass(frozen=True, eq=False)
class Motion:
    """One trial: poses (T, 24, 3) rad axis-angle with the root, SMPL order, Y-up; trans (T, 3) m or None
    (monocular inference has no metric translation); betas (S,) or None; valid (T,) bool."""

    poses: np.ndarray
    trans: np.ndarray | None
    betas: np.ndarray | None
    valid: np.ndarray
    rate_hz: float
    source: str
    kind: str                    # fit | amass | infer | truth


@dataclass(frozen=True, eq=False)
class Features:
    """joints (F, 24, 3) canonical, height units; body_poses (F, 23, 3) rad (joints 1..23, what the prior
    encodes); F = FRAMES."""

    joints: np.ndarray
    body_poses: np.ndarray


def _npz(path: Path) -> dict[str, np.ndarray]:
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ParseInputError(f"not a readable .npz ({' '.join(str(exc).split())})", path=path) from None


def read_motion(path: str | Path) -> Motion:
    """A fit `.h5`, an AMASS-style `.npz` (fit export, `sportscap infer`) or a simulator `.truth.npz`."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("motion file not found", path=path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        from fit.fit_io import read_fit

        fit = read_fit(path)
        return _checked(Motion(np.asarray(fit.poses, float), np.asarray(fit.trans, float), np.asarray(fit.betas, float),
                               np.asarray(fit.frame_valid, bool), fit.rate_hz, str(path), "fit"), path)
    if path.suffix.lower() != ".npz":
        raise ParseInputError("not a motion file (expected a fit .h5 or an AMASS/infer .npz)", path=path)
    z = _npz(path)
    if str(z.get("format", "")) == "sportscap.sim-truth":
        T = len(z["poses"])
        return _checked(Motion(z["poses"].astype(float), z["trans"].astype(float), z["betas"].astype(float),
                               np.ones(T, bool), float(z["rate_hz"]), str(path), "truth"), path)
    if "poses" not in z:
        raise ParseInputError("the .npz has no 'poses' (not a fit export or `sportscap infer` output)", path=path)
    flat = np.asarray(z["poses"], float)
    if flat.ndim != 2 or flat.shape[1] not in (156, 72) or len(flat) < 2:
        raise ParseInputError(f"'poses' has shape {flat.shape}, expected (T, 156) or (T, 72) with T >= 2", path=path)
    T = len(flat)
    if flat.shape[1] == 72:
        poses = flat.reshape(T, 24, 3).copy()
    else:
        hands = np.asarray(z.get("smpl_hand_pose", np.zeros((T, 6))), float).reshape(T, 2, 3)
        poses = np.concatenate([flat[:, :66].reshape(T, 22, 3), hands], axis=1)
    R = np.asarray(z.get("world_rotation", np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])), float)
    if R.shape != (3, 3):
        raise ParseInputError(f"'world_rotation' has shape {R.shape}, expected (3, 3)", path=path)
    infer = "joints2d" in z or "cam" in z
    trans = np.asarray(z.get("trans", np.zeros((T, 3))), float)
    betas = np.asarray(z["betas"], float) if "betas" in z else None
    from scipy.spatial.transform import Rotation

    # Back to the Y-up frame: the root rotation only (the trans' turn about J0 cancels in the canonical frame).
    poses[:, 0] = (Rotation.from_matrix(R.T) * Rotation.from_rotvec(poses[:, 0])).as_rotvec()
    trans = None if infer or not np.any(trans) else trans @ R
    rate = float(z.get("mocap_framerate", z.get("mocap_frame_rate", 30.0)))
    valid = np.isfinite(poses).all(axis=(1, 2))
    return _checked(Motion(poses, trans, betas, valid, rate, str(path), "infer" if infer else "amass"), path)


def _checked(m: Motion, path: Path) -> Motion:
    if m.poses.ndim != 3 or m.poses.shape[1:] != (24, 3):
        raise ParseInputError(f"poses have shape {m.poses.shape}, expected (T, 24, 3)", path=path)
    if int(m.valid.sum()) < 2:
        raise ParseInputError(f"only {int(m.valid.sum())} valid frames of {len(m.valid)}: nothing to parse", path=path)
    bad = m.valid & ~np.isfinite(m.poses).all(axis=(1, 2))
    if m.trans is not None:
        bad |= m.valid & ~np.isfinite(m.trans).all(axis=1)
    if bad.any():
        raise ParseInputError(f"NaN or infinite values in {int(bad.sum())} frames marked valid", path=path)
    return m


def fill_invalid(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, ...) with the rows where `valid` is False replaced by linear interpolation over time (held at the ends)."""
    if valid.all():
        return x
    idx = np.flatnonzero(valid)
    t = np.arange(len(x))
    flat = x.reshape(len(x), -1)
    out = np.empty_like(flat)
    for c in range(flat.shape[1]):           # columns, not frames: a few hundred np.interp calls
        out[:, c] = np.interp(t, idx, flat[idx, c])
    return out.reshape(x.shape)


def resample(x: np.ndarray, frames: int = FRAMES) -> np.ndarray:
    """(T, ...) -> (frames, ...) by linear interpolation over the whole clip."""
    T = len(x)
    pos = np.linspace(0.0, T - 1, frames)
    i0 = np.clip(np.floor(pos).astype(int), 0, T - 2) if T > 1 else np.zeros(frames, int)
    w = (pos - i0).reshape(-1, *([1] * (x.ndim - 1)))
    if T == 1:
        return np.repeat(x, frames, axis=0)
    return x[i0] * (1 - w) + x[i0 + 1] * w


def _shape(betas: np.ndarray | None):
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays

    shape = _SHAPE.get("default")
    if shape is None:
        shape = _SHAPE.setdefault("default", BodyShape.from_model(load_body_arrays("default")))
    b = np.zeros(shape.num_betas)
    if betas is not None and len(betas):
        n = min(len(betas), shape.num_betas)
        b[:n] = betas[:n]
    return shape, b


_SHAPE: dict = {}


def canonical_joints(joints: np.ndarray, height: float) -> np.ndarray:
    """World joints (F, 24, 3) -> the canonical frame of the module docstring."""
    n0 = max(1, len(joints) // 20)
    hip = (joints[:n0, 1] - joints[:n0, 2]).mean(axis=0)
    ang = np.arctan2(hip[2], hip[0])                  # turn about Y taking the hip axis to +X
    c, s = np.cos(ang), np.sin(ang)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return ((joints - joints[0, 0]) @ R.T) / height


def motion_features(m: Motion, frames: int = FRAMES) -> Features:
    """Canonical joints and body rotations of `m`, `frames` frames (forward kinematics on the default body
    model with the motion's betas, or the mean shape when it has none)."""
    from body.kinematics import chain_transforms
    from body.rotations import rotvec_to_rotmat

    poses = fill_invalid(np.asarray(m.poses, float), m.valid)
    shape, b = _shape(m.betas)
    rest = shape.rest_joints(b)
    _, pj = chain_transforms(rotvec_to_rotmat(poses), PARENTS, rest)
    if m.trans is not None:
        pj = pj + fill_invalid(np.asarray(m.trans, float), m.valid)[:, None]
    height = float(rest[:, 1].max() - rest[:, 1].min())
    joints = canonical_joints(resample(pj, frames), height)
    return Features(joints.astype(np.float32), resample(poses[:, 1:], frames).astype(np.float32))


def bones(joints: np.ndarray) -> np.ndarray:
    """(..., 24, 3) joints -> bone vectors joint - parent, assigned to the child joint (the root's is zero)."""
    out = joints - joints[..., np.maximum(PARENTS, 0), :]
    out[..., 0, :] = 0.0
    return out


def prior_channels(space) -> list[tuple[str, int]]:
    """(space key, components) per space of the prior the P-stream reads: every sub-motion space, and the
    general one when the prior has it."""
    return [(k, space.num_components(k)) for k in space.spaces]


def alpha_features(space, body_poses: np.ndarray) -> np.ndarray:
    """(..., F, 23, 3) body rotations -> (..., F, K) alpha: the pose projected into every space of the prior,
    concatenated (the sub-motion is not known before parsing, so each frame is read in every sub-motion's
    space and the network learns which one speaks)."""
    from priors.representations import REPRESENTATIONS

    rep = REPRESENTATIONS.get(space.representation)
    if rep is None or rep.name != "smpl_body":
        raise ParseInputError(f"prior {space.name}@{space.version} is a {space.representation} space; the P-stream "
                              "needs an SMPL body-pose (smpl_body) prior")
    x = np.asarray(body_poses, float).reshape(*body_poses.shape[:-2], -1)
    return np.concatenate([space.encode(x, k) for k, _ in prior_channels(space)], axis=-1).astype(np.float32)
