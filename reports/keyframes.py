"""Which frames a trial report shows, and from where: the frames that matter, seen from the body's own front.

Evenly spaced frames miss what a technician must see (a limb flipping over a few frames, the body upside
down, the worst fit), so the contact sheet takes, in this order: the worst residual, the fastest rotation of
any joint or of the whole body, the head lowest against the pelvis (inverted / bent over), the trial's
events, then frames spread over the trial for the rest. Frames closer than a tenth of a second share one picture;
rotations and head drops too small to matter (a standing trial) pick nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from body.arrays import SMPLArrays

ROTATION_WINDOW_S = 0.1  # rotation speed is the angle turned over this window (one noisy frame pair is not a flip)
MERGE_S = 0.1            # picks closer than this show as one frame
# below these a trial has nothing worth a picture of its own: a standing body, an arm moving at walking pace
BODY_TURN_DEG_S = 90.0
JOINT_TURN_DEG_S = 180.0
HEAD_DROP_M = 0.15       # the head this much lower against the pelvis than its median over the trial


@dataclass(frozen=True)
class KeyFrame:
    frame: int
    reasons: tuple[str, ...]  # why it was picked ("worst residual 23 mm", "event Foot Strike", ...)


@dataclass(frozen=True)
class BodyTrack:
    """Per frame (NaN where the fit is invalid): world joints (T, J, 3) m, local rotations (T, J, 3, 3), and
    the body's front (T, 3): horizontal, perpendicular to the pelvis' left-right axis."""

    joints: np.ndarray
    rotations: np.ndarray
    front: np.ndarray


def body_track(fit, model: SMPLArrays) -> BodyTrack:
    """Forward kinematics of every valid frame (vectorized; no mesh), and where the body faces."""
    from body.kinematics import BodyShape, chain_transforms
    from body.rotations import rotvec_to_rotmat

    T, J = fit.poses.shape[:2]
    v = np.asarray(fit.frame_valid, dtype=bool)
    shape = BodyShape.from_model(model, len(fit.betas))
    rest = shape.rest_joints(np.asarray(fit.betas, dtype=np.float64))
    R = np.full((T, J, 3, 3), np.nan)
    joints = np.full((T, J, 3), np.nan)
    front = np.full((T, 3), np.nan)
    if v.any():
        R[v] = rotvec_to_rotmat(fit.poses[v])
        Rw, pw = chain_transforms(R[v], np.asarray(model.parents), rest)
        joints[v] = pw + fit.trans[v][:, None, :]
        front[v] = _front(Rw[:, 0], rest, model)
    return BodyTrack(joints, R, front)


def _front(root_world: np.ndarray, rest: np.ndarray, model: SMPLArrays) -> np.ndarray:
    """(B, 3) unit horizontal front of a body whose pelvis has world rotations root_world (B, 3, 3).

    The left-right axis (right hip to left hip, in the rest pose) stays horizontal through somersaults, so
    its horizontal normal is the way the body faces upright and does not swing while it turns over; where
    that axis stands vertical (a cartwheel) the pelvis' forward axis is used instead."""
    names = list(model.joint_names)
    li, ri = (names.index("left_hip"), names.index("right_hip")) if {"left_hip", "right_hip"} <= set(names) else (1, 2)
    lat = rest[li] - rest[ri]
    lat = lat / np.linalg.norm(lat)
    up = np.array([0.0, 1.0, 0.0])
    fwd_rest = np.cross(lat, up)
    fwd_rest /= np.linalg.norm(fwd_rest)
    f = np.cross(root_world @ lat, up)
    alt = root_world @ fwd_rest
    alt[:, 1] = 0.0
    weak = np.linalg.norm(f, axis=1) < 0.3
    f[weak] = alt[weak]
    n = np.linalg.norm(f, axis=1, keepdims=True)
    f = np.where(n > 1e-6, f / np.maximum(n, 1e-12), [0.0, 0.0, 1.0])
    return f


def event_name(ev) -> str:
    """'Left Foot Strike'; the C3D default context 'General' is left out."""
    return " ".join(x for x in (ev.context if ev.context.lower() != "general" else "", ev.label) if x) or "(unnamed)"


def _angles(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between rotation matrices Ra and Rb (..., 3, 3)."""
    tr = np.einsum("...ij,...ij->...", Ra, Rb)  # trace(Ra^T Rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def _fastest_step(R: np.ndarray, valid: np.ndarray, start: int, w: int) -> int:
    """Within the window start..start+w of one joint's rotations (T, 3, 3), the frame after its largest one-frame
    turn: where the flip is, not the window's middle."""
    t = np.arange(start, start + w)
    ok = valid[t] & valid[t + 1]
    if not ok.any():
        return start + w // 2
    step = np.where(ok, _angles(np.nan_to_num(R[t]), np.nan_to_num(R[t + 1])), -1.0)
    return int(t[np.argmax(step)] + 1)


def pick_key_frames(fit, track: BodyTrack, n: int, joint_names=()) -> list[KeyFrame]:
    """Up to n frames (valid ones, in time order) with the reasons each was picked."""
    valid = np.asarray(fit.frame_valid, dtype=bool)
    idx = np.flatnonzero(valid)
    if len(idx) == 0 or n <= 0:
        return []
    T = fit.num_frames
    rate = float(fit.rate_hz)
    picks: list[tuple[int, str]] = []

    res = np.where(valid[:, None] & ~fit.outlier, fit.marker_residual_mm, np.nan)
    cnt = np.isfinite(res).sum(1)
    per_frame = np.where(cnt > 0, np.nansum(res, 1) / np.maximum(cnt, 1), -np.inf)
    if np.isfinite(per_frame).any():
        t = int(np.argmax(per_frame))
        picks.append((t, f"worst residual ({per_frame[t]:.0f} mm mean)"))

    w = max(1, int(round(ROTATION_WINDOW_S * rate)))
    if T > w:
        a, b = np.arange(T - w), np.arange(w, T)
        ok = valid[a] & valid[b]
        if ok.any():
            ang = _angles(track.rotations[a[ok]], track.rotations[b[ok]]) / (w / rate)  # (K, J) rad/s, local
            # the whole body: the root's world rotation is its local one
            jt = np.unravel_index(np.argmax(ang[:, 1:]), ang[:, 1:].shape) if ang.shape[1] > 1 else None
            if jt is not None and np.degrees(ang[jt[0], jt[1] + 1]) > JOINT_TURN_DEG_S:
                t = _fastest_step(track.rotations[:, jt[1] + 1], valid, int(a[ok][jt[0]]), w)
                name = joint_names[jt[1] + 1] if len(joint_names) > jt[1] + 1 else f"joint {jt[1] + 1}"
                picks.append((t, f"fastest joint rotation ({name.replace('_', ' ')}, "
                                 f"{np.degrees(ang[jt[0], jt[1] + 1]):.0f} deg/s)"))
            k = int(np.argmax(ang[:, 0]))
            if np.degrees(ang[k, 0]) > BODY_TURN_DEG_S:
                picks.append((_fastest_step(track.rotations[:, 0], valid, int(a[ok][k]), w),
                              f"fastest body rotation ({np.degrees(ang[k, 0]):.0f} deg/s)"))

    names = list(joint_names)
    head = names.index("head") if "head" in names else (15 if track.joints.shape[1] > 15 else None)
    if head is not None:
        rel = track.joints[:, head, 1] - track.joints[:, 0, 1]
        t = int(idx[np.argmin(rel[idx])])
        if rel[t] < np.median(rel[idx]) - HEAD_DROP_M:
            picks.append((t, f"head lowest ({rel[t] * 100:+.0f} cm vs pelvis)"))

    for ev in getattr(fit, "events", ()) or ():
        t = int(ev.frame)
        if 0 <= t < T:
            t = int(idx[np.argmin(np.abs(idx - t))])  # the nearest fitted frame
            picks.append((t, f"event {event_name(ev)}"))

    out: list[list] = []
    gap = max(1, int(round(MERGE_S * rate)))
    for t, why in picks:
        near = next((p for p in out if abs(p[0] - t) <= gap), None)
        if near is not None:  # shown in a neighbouring frame's picture: say where it really is
            near[1].append(why if near[0] == t else f"{why} at frame {t}")
        elif len(out) < n:
            out.append([t, [why]])
    # the rest spread over the fitted frames: each time the frame farthest from every frame already shown
    # (with no picks: the first, the last, the middle, ...)
    taken = [p[0] for p in out]
    while len(out) < min(n, len(idx)):
        if taken:
            dist = np.abs(idx[:, None] - np.asarray(taken)[None, :]).min(axis=1)
            if dist.max() == 0:
                break
            t = int(idx[np.argmax(dist)])
        else:
            t = int(idx[0])
        out.append([t, []])
        taken.append(t)
    return [KeyFrame(int(t), tuple(r)) for t, r in sorted(out)]
