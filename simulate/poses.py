"""Anatomical pose channels -> SMPL axis-angle poses, vectorized over frames.

The motion library keys a move in a small vocabulary of anatomical angles (degrees) instead of raw
axis-angle, so keyframes read like a coach's description ("hips flexed 130, knees 140") and interpolating
the channels with a smooth spline gives smooth joint rotations. This module turns channel curves into SMPL
poses `(T, 24, 3)` (rotvec, radians, local joint frames, SMPL joint order) and a root rotation.

Sign conventions (SMPL rest frame: Y up, body faces +Z, +X = body's left; checked numerically against the
body model's joint positions in tests/simulate/test_simulate_motion.py):
  hip_flex   + thigh forward (knee toward +Z)         rotation about -x at the hip
  knee       + flexion (shin backward)                 +x at the knee
  ankle      + plantar flexion (toes down)             +x at the ankle
  spine_flex + bend forward (head toward +Z)           +x, spread over spine1..3
  spine_bend + lean to the body's left                 -z;   spine_twist + turn to the body's left: +y
  neck_flex  + chin toward chest                       +x, spread over neck and head
  arm_elev   0 = hanging down, 90 = horizontal, 180 = overhead;  arm_fwd: azimuth, 0 = sideways, 90 = forward
  arm_twist  rotation about the upper arm's own axis; elbow + flexion; hip_abd + leg outward
Left-side formulas build both sides; the right side is mirrored through the body's sagittal plane
(x -> -x), which maps a rotation vector (x, y, z) to (x, -y, -z).
Root: pitch + = forward somersault (head toward +Z), twist + = turn to the left about the body's long axis,
roll + = lean to the body's left, heading = yaw of the whole move about world Y.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from body.arrays import SMPL_JOINT_NAMES
from body.mirror import reflect_rotvecs

__all__ = ["JOINT_CHANNELS", "ROOT_CHANNELS", "POSITION_CHANNELS", "CHANNELS", "channels_to_poses",
           "channels_to_root_rotvec", "expand_sides"]

_SIDED = ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle", "arm_elev", "arm_fwd", "arm_twist", "elbow",
          "wrist", "collar")
_CENTRAL = ("spine_flex", "spine_bend", "spine_twist", "neck_flex", "neck_twist")
JOINT_CHANNELS: tuple[str, ...] = _CENTRAL + tuple(f"{c}_{s}" for c in _SIDED for s in ("l", "r"))
ROOT_CHANNELS: tuple[str, ...] = ("pitch", "twist", "roll", "heading")
POSITION_CHANNELS: tuple[str, ...] = ("px", "py", "pz")    # pelvis world position, metres (heading frame)
CHANNELS: tuple[str, ...] = JOINT_CHANNELS + ROOT_CHANNELS + POSITION_CHANNELS

# Neutral value of each channel (degrees): what a key that never mentions a channel means.
NEUTRAL: dict[str, float] = {c: 0.0 for c in CHANNELS}
NEUTRAL.update({"arm_elev_l": 8.0, "arm_elev_r": 8.0, "py": 0.93})

_J = {name: i for i, name in enumerate(SMPL_JOINT_NAMES)}
_SPINE_SHARE = {"spine1": 0.4, "spine2": 0.3, "spine3": 0.3}
_NECK_SHARE = {"neck": 0.55, "head": 0.45}


def expand_sides(values: Mapping[str, float]) -> dict[str, float]:
    """`{"knee": 40}` -> `{"knee_l": 40, "knee_r": 40}`; sided names pass through; unknown names raise."""
    out: dict[str, float] = {}
    for name, v in values.items():
        if name in _SIDED:
            out[f"{name}_l"] = float(v)
            out[f"{name}_r"] = float(v)
        elif name in CHANNELS:
            out[name] = float(v)
        else:
            raise KeyError(f"unknown pose channel {name!r}")
    return out


def _rot(axis: str, deg: np.ndarray) -> Rotation:
    return Rotation.from_euler(axis, np.asarray(deg, dtype=np.float64).reshape(-1, 1), degrees=True)


def _swing(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Shortest rotation taking unit vector a (3,) to unit vectors b (T, 3)."""
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip(b @ a, -1.0, 1.0)
    angle = np.arctan2(s, c)
    # b == -a has no unique shortest rotation; arms never point straight across the body, so any normal works.
    fallback = np.cross(a, [0.0, 0.0, 1.0])
    axis = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], fallback)
    return Rotation.from_rotvec(axis * angle[:, None])


def _left_leg(ch: Mapping[str, np.ndarray], s: str) -> dict[str, np.ndarray]:
    hip = _rot("x", -ch[f"hip_flex_{s}"]) * _rot("z", ch[f"hip_abd_{s}"]) * _rot("y", ch[f"hip_rot_{s}"])
    return {"hip": hip.as_rotvec(), "knee": _rot("x", ch[f"knee_{s}"]).as_rotvec(),
            "ankle": _rot("x", ch[f"ankle_{s}"]).as_rotvec()}


def _left_arm(ch: Mapping[str, np.ndarray], s: str) -> dict[str, np.ndarray]:
    e = np.radians(ch[f"arm_elev_{s}"])
    a = np.radians(ch[f"arm_fwd_{s}"])
    # Shoulder elevation beyond horizontal is shared with the collar (scapular rotation), as in a real body.
    collar_deg = ch[f"collar_{s}"] + 0.3 * np.clip(np.degrees(e) - 90.0, 0.0, None)
    collar = _rot("z", collar_deg)
    target = np.stack([np.sin(e) * np.cos(a), -np.cos(e), np.sin(e) * np.sin(a)], axis=-1)
    # The collar already turned the arm; the shoulder swings the rest of the way (in the collar's frame).
    local_target = collar.inv().apply(target)
    shoulder = _swing(np.array([1.0, 0.0, 0.0]), local_target) * _rot("x", ch[f"arm_twist_{s}"])
    return {"collar": collar.as_rotvec(), "shoulder": shoulder.as_rotvec(),
            "elbow": _rot("y", -ch[f"elbow_{s}"]).as_rotvec(), "wrist": _rot("z", -ch[f"wrist_{s}"]).as_rotvec()}


def channels_to_poses(ch: Mapping[str, np.ndarray]) -> np.ndarray:
    """Channel curves (name -> (T,) degrees; missing names = neutral) -> poses (T, 24, 3) rotvec, radians.

    The root (joint 0) is left at zero; see `channels_to_root_rotvec`.
    """
    T = len(next(iter(ch.values())))
    full = {c: np.broadcast_to(np.asarray(ch.get(c, NEUTRAL[c]), dtype=np.float64), (T,)) for c in JOINT_CHANNELS}
    poses = np.zeros((T, 24, 3))
    spine = _rot("x", full["spine_flex"]) * _rot("z", -full["spine_bend"]) * _rot("y", full["spine_twist"])
    spine_rv = spine.as_rotvec()
    for name, share in _SPINE_SHARE.items():
        poses[:, _J[name]] = spine_rv * share          # small angles: splitting the vector splits the rotation
    neck_rv = (_rot("x", full["neck_flex"]) * _rot("y", full["neck_twist"])).as_rotvec()
    for name, share in _NECK_SHARE.items():
        poses[:, _J[name]] = neck_rv * share
    for s, side in (("l", "left"), ("r", "right")):
        parts = {**_left_leg(full, s), **_left_arm(full, s)}
        for part, rv in parts.items():
            poses[:, _J[f"{side}_{part}"]] = rv if s == "l" else reflect_rotvecs(rv)
    return poses


def channels_to_root_rotvec(ch: Mapping[str, np.ndarray]) -> np.ndarray:
    """Root rotation (T, 3) rotvec, radians: heading about world Y, then pitch, roll, twist in the body frame.

    Pitch and twist can run to many turns (a 2.5-somersault dive is pitch 900); the composition is evaluated
    per frame, so no interpolation ever sees the wrap.
    """
    T = len(next(iter(ch.values())))
    g = {c: np.broadcast_to(np.asarray(ch.get(c, NEUTRAL[c]), dtype=np.float64), (T,)) for c in ROOT_CHANNELS}
    R = _rot("y", g["heading"]) * _rot("x", g["pitch"]) * _rot("z", -g["roll"]) * _rot("y", g["twist"])
    return R.as_rotvec()
