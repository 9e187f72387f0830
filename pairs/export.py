"""Paired export: video frames with their mocap fit -> a `sportscap-pairs` v1.0 dataset (pairs.h5).

For each video frame inside the capture whose mocap frame has a fit: the SMPL parameters at that instant
(rotations slerped, translation lerped between the two neighbouring fit frames), the posed body, BODY_25
keypoints (`body.keypoints`), their projection with the calibrated camera (distortion included),
self-occlusion visibility (`body.visibility`), a square crop around the projected mesh, and the
sub-motion label. The format is `pairs.format`'s (spec: docs/paired-dataset-format.md), which reads what
this module writes.
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from capture.align import FrameAlignment, align_session
from body.keypoints import BODY25_NAMES, body25_map, joint_owner_sets
from capture.calibration import CameraModel
from capture.errors import CaptureError
from body.visibility import face_owner_joints, keypoint_visibility
from core.errors import MissingFileError, UserInputError
from pairs.format import PairedData, write_pairs

log = logging.getLogger(__name__)

EXPORTER_VERSION = 1
GL_FROM_CV = np.diag([1.0, -1.0, -1.0])  # OpenCV camera (y down, z forward) -> the dataset's (y up, z toward camera)


@dataclass(frozen=True, eq=False)
class FitArrays:
    """A mocap fit as plain arrays. T fit frames at `rate_hz`; row i is mocap frame `first_mocap_frame + i`
    (in units of the fit's own rate).

    betas: (S,) float; poses: (T, 24, 3) rotvec radians, SMPL order; trans: (T, 3) metres, world Y up;
    valid: (T,) bool (False where the fit failed / NaN), default all finite rows.
    """

    betas: np.ndarray
    poses: np.ndarray
    trans: np.ndarray
    rate_hz: float
    valid: np.ndarray | None = None
    first_mocap_frame: int = 0
    source: str = ""

    def checked(self) -> "FitArrays":
        T = self.poses.shape[0]
        if self.poses.ndim != 3 or self.poses.shape[2] != 3 or self.trans.shape != (T, 3) or self.betas.ndim != 1:
            raise UserInputError(f"fit arrays must be poses (T, J, 3), trans (T, 3), betas (S,); got "
                                 f"{self.poses.shape}, {self.trans.shape}, {self.betas.shape}", path=self.source or None)
        if not self.rate_hz > 0:
            raise UserInputError(f"fit rate must be > 0 Hz, got {self.rate_hz}", path=self.source or None)
        return self

    def valid_rows(self) -> np.ndarray:
        ok = np.isfinite(self.poses).all(axis=(1, 2)) & np.isfinite(self.trans).all(axis=1)
        return ok if self.valid is None else ok & np.asarray(self.valid, dtype=bool)


@dataclass(frozen=True)
class ExportResult:
    path: Path
    n_pairs: int
    n_video_frames: int
    n_outside_capture: int
    n_without_fit: int
    visible_fraction: float   # of labeled keypoints
    body25_derived: bool


def interpolate_fit(fit: FitArrays, t_fit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit parameters at fractional fit frames t_fit (N,): (poses (N, J, 3), trans (N, 3), ok (N,) bool).

    Rotations are slerped per joint between the neighbouring rows, translations lerped; ok is False where
    either neighbour is invalid or t_fit lies outside [0, T - 1].
    """
    from scipy.spatial.transform import Rotation

    T, J = fit.poses.shape[:2]
    valid = fit.valid_rows()
    t = np.asarray(t_fit, dtype=np.float64)
    inside = (t >= -1e-9) & (t <= T - 1 + 1e-9)
    k0 = np.clip(np.floor(t), 0, T - 1).astype(np.int64)
    k1 = np.clip(k0 + 1, 0, T - 1)
    a = np.clip(t - k0, 0.0, 1.0)
    ok = inside & valid[k0] & (valid[k1] | (a < 1e-9))
    p0 = np.where(valid[:, None, None], fit.poses, 0.0)[k0].reshape(-1, 3)
    p1 = np.where(valid[:, None, None], fit.poses, 0.0)[k1].reshape(-1, 3)
    r0 = Rotation.from_rotvec(p0)
    delta = (r0.inv() * Rotation.from_rotvec(p1)).as_rotvec()
    poses = (r0 * Rotation.from_rotvec(delta * np.repeat(a, J)[:, None])).as_rotvec().reshape(-1, J, 3)
    tr = np.where(valid[:, None], fit.trans, 0.0)
    trans = tr[k0] * (1 - a)[:, None] + tr[k1] * a[:, None]
    return poses, trans, ok


def _posed(body_model, poses: np.ndarray, betas: np.ndarray, trans: np.ndarray, chunk: int = 64):
    import torch

    S = min(int(body_model.num_betas), betas.shape[0])
    verts, joints = [], []
    with torch.no_grad():
        for s in range(0, len(poses), chunk):
            n = len(poses[s:s + chunk])
            out = body_model(torch.as_tensor(poses[s:s + chunk], dtype=body_model.dtype),
                             torch.as_tensor(np.tile(betas[:S], (n, 1)), dtype=body_model.dtype),
                             torch.as_tensor(trans[s:s + chunk], dtype=body_model.dtype))
            verts.append(out.vertices.double().numpy())
            joints.append(out.joints.double().numpy())
    return np.concatenate(verts), np.concatenate(joints)


def _crop_box(uv: np.ndarray, margin: float) -> tuple[float, float, float]:
    """Square (x0, y0, side) around pixels uv (M, 2), dataset convention (pixel i spans [i, i + 1))."""
    lo, hi = uv.min(axis=0) + 0.5, uv.max(axis=0) + 0.5
    c = 0.5 * (lo + hi)
    side = max(float(margin * np.max(hi - lo)), 8.0)
    return float(c[0] - side / 2), float(c[1] - side / 2), side


def export_pairs(video: str | Path, alignment: FrameAlignment, camera: CameraModel, fit: FitArrays, body_model,
                 out: str | Path, *, submotion: np.ndarray | None = None, submotions: tuple[str, ...] = (),
                 crop_size: int = 256, margin: float = 1.15, every: int = 1, max_frames: int | None = None,
                 held_out: float = 0.0, overwrite: bool = False, source: str = "",
                 progress: Callable[[int, int], None] | None = None) -> ExportResult:
    """Write DATASET/pairs.h5 for the video frames of `video` that fall on the fit.

    alignment: from `capture.align` (video frame -> fractional mocap frame at the box's pulse rate).
    camera:    calibrated and posed in the mocap world (`CameraModel.has_pose`).
    submotion: (T,) int per fit row, index into `submotions` (-1 unknown); nearest row is used.
    """
    import cv2

    fit = fit.checked()
    if not camera.has_pose:
        raise CaptureError("the camera has no mocap-world pose; solve it first (sportscap capture pose)")
    if not 16 <= crop_size <= 2048:
        raise UserInputError(f"crop size must lie in 16..2048 px, got {crop_size}")
    video = Path(video)
    if not video.is_file():
        raise MissingFileError("video not found", path=video)
    out = Path(out)
    target = out / "pairs.h5"
    if target.exists() and not overwrite:
        raise CaptureError("dataset already exists", path=target, hint="choose a new --out or pass --overwrite")
    # 1. Which video frames, at which fit time.
    mocap_rate = alignment.mocap_rate_hz
    t_fit = alignment.mocap_frame * (fit.rate_hz / mocap_rate) - fit.first_mocap_frame
    poses_all, trans_all, ok = interpolate_fit(fit, t_fit)
    use = alignment.in_capture & ok
    use &= (np.arange(use.size) % max(1, every)) == 0
    idx = np.flatnonzero(use)
    if max_frames is not None:
        idx = idx[:max_frames]
    n_out, n_nofit = int((~alignment.in_capture).sum()), int((alignment.in_capture & ~ok).sum())
    if idx.size == 0:
        raise CaptureError(f"no video frame falls on a valid fit frame ({n_out} outside the capture, "
                           f"{n_nofit} without a fit)", path=video, hint="check the fit's trial and --first-pulse")
    N = idx.size
    vframes = alignment.video_frame[idx]
    poses, trans = poses_all[idx], trans_all[idx]
    betas = np.asarray(fit.betas, dtype=np.float64)
    # 2. Posed bodies, keypoints, camera frame.
    arrays = body_model.arrays
    bmap = body25_map(arrays.v_template, arrays.weights, arrays.weights.shape[1])
    owners = joint_owner_sets(np.asarray(arrays.parents))
    faces = np.asarray(arrays.faces, dtype=np.int64)
    face_joint = face_owner_joints(faces, arrays.weights)
    labeled = np.ones(25, dtype=bool)
    verts, joints = _posed(body_model, poses, betas, trans)
    kp_world = bmap.keypoints(joints, verts)                            # (N, 25, 3)
    R, t = camera.R, camera.t
    # 3. Frames: read sequentially, crop, project, visibility.
    images = np.zeros((N, crop_size, crop_size, 3), np.uint8)
    j2d = np.zeros((N, 25, 2), np.float32)
    j2d_frame = np.zeros((N, 25, 2), np.float32)
    vis = np.zeros((N, 25), np.uint8)
    bbox = np.zeros((N, 4), np.float32)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise CaptureError("cannot open the video", path=video)
    try:
        want = {int(f): i for i, f in enumerate(vframes)}
        fi, done = 0, 0
        while done < N:
            ok_read, frame = cap.read()
            if not ok_read:
                raise CaptureError(f"video ends at frame {fi}, the stamps name frame {int(vframes.max())}",
                                   path=video, hint="frames.csv and the video are from different recordings?")
            i = want.get(fi)
            fi += 1
            if i is None:
                continue
            uv_kp = camera.project(kp_world[i])
            uv_mesh = camera.project(verts[i])
            x0, y0, side = _crop_box(uv_mesh, margin)
            k = crop_size / side
            A = np.array([[k, 0, k * (0.5 - x0) - 0.5], [0, k, k * (0.5 - y0) - 0.5]])
            crop = cv2.warpAffine(frame, A, (crop_size, crop_size), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_CONSTANT)
            images[i] = crop[..., ::-1]
            j2d_frame[i] = uv_kp + 0.5
            j2d[i] = (uv_kp + 0.5 - [x0, y0]) * k
            bbox[i] = (x0, y0, side, side)
            vis[i] = keypoint_visibility(kp_world[i] @ R.T + t, verts[i] @ R.T + t, faces, face_joint, owners, labeled)
            done += 1
            if progress is not None:
                progress(done, N)
    finally:
        cap.release()
    # 4. Parameters in the dataset's camera frame (x right, y up, z toward the camera).
    from scipy.spatial.transform import Rotation

    C = GL_FROM_CV @ R
    poses_cam = poses.copy()
    poses_cam[:, 0] = (Rotation.from_matrix(C) * Rotation.from_rotvec(poses[:, 0])).as_rotvec()
    joints_cam = (joints @ R.T + t) @ GL_FROM_CV.T
    joints_cam_rel = joints_cam - joints_cam[:, :1]
    if submotion is not None:
        rows = np.clip(np.rint(t_fit[idx]).astype(np.int64), 0, len(submotion) - 1)
        sub = np.asarray(submotion, dtype=np.int64)[rows]
        if sub.size and (sub.max() >= len(submotions) or sub.min() < -1):
            raise UserInputError(f"sub-motion labels must lie in -1..{len(submotions) - 1}")
    else:
        sub = np.full(N, -1)
    split = np.zeros(N, np.uint8)
    if held_out > 0:
        split[np.random.default_rng(0).permutation(N)[: int(round(held_out * N))]] = 1
    meta = {
        "exporter": "pairs.export", "exporter_version": EXPORTER_VERSION, "video": str(video),
        "session": str(video.parent),
        "camera": camera.to_dict(), "body_model_id": str(body_model.model_id), "body_model_digest": str(body_model.digest),
        "body25_vertex_ids": bmap.vertex_ids.tolist(), "body25_vertices_derived": bmap.derived,
        "alignment": alignment.summary(), "fit_source": fit.source, "fit_rate_hz": fit.rate_hz,
        "crop_size": crop_size, "crop_margin": margin, "joints3d_frame": "camera, pelvis-centred, x right, y up, z toward camera",
        "pixel_convention": "pixel i spans [i, i+1); centre at i + 0.5",
    }
    data = PairedData(images=images, joints2d=j2d, visibility=vis, bbox=bbox, submotion=sub.astype(np.int16),
                      submotions=tuple(submotions), poses=poses_cam.reshape(N, -1).astype(np.float32),
                      betas=np.tile(betas, (N, 1)).astype(np.float32), joints3d=joints_cam_rel.astype(np.float32),
                      split=split, source=source or "capture", meta=meta)
    # Beyond the trainer's core (readers ignore what they do not know): where each pair came from, and the
    # 2D/3D truth in the video frame and the mocap world.
    extras = {
        "video_frame": vframes.astype(np.int64), "mocap_frame": alignment.mocap_frame[idx],
        "joints2d_frame": j2d_frame, "keypoints3d_world": kp_world.astype(np.float32),
        "joints3d_world": joints.astype(np.float32), "poses_world": poses.reshape(N, -1).astype(np.float32),
        "trans_world": trans.astype(np.float32),
    }
    write_pairs(target, data, extras=extras, attrs={"body25_names": json.dumps(list(BODY25_NAMES))},
                overwrite=overwrite)
    lab = vis > 0
    return ExportResult(target, N, int(alignment.video_frame.size), n_out, n_nofit,
                        float((vis[lab] == 2).mean()) if lab.any() else 0.0, bmap.derived)


def submotion_labels(num_frames: int, intervals) -> tuple[np.ndarray, tuple[str, ...]]:
    """Per-fit-frame labels from intervals [(start, end, label)] in fit frames, end INCLUSIVE (the
    project's annotation convention, `mocap_ingest.annotation`) -> (labels (T,) int64, -1 outside
    every interval; names in order of first appearance)."""
    labels = np.full(num_frames, -1, dtype=np.int64)
    names: list[str] = []
    for start, end, label in intervals:
        if label not in names:
            names.append(label)
        labels[max(0, int(start)):max(0, min(int(end) + 1, num_frames))] = names.index(label)
    return labels, tuple(names)


def export_session(session: str | Path, camera: CameraModel | str | Path, fit: FitArrays, body_model,
                   out: str | Path, *, first_pulse: int = 1, mocap_frames_per_pulse: int = 1, **kwargs) -> ExportResult:
    """`export_pairs` for a recorded session folder (video.avi|mp4 + frames.csv + sync.jsonl)."""
    session = Path(session)
    videos = [p for p in (session / "video.avi", session / "video.mp4") if p.exists()]
    if not videos:
        raise MissingFileError("no video.avi or video.mp4 in the session", path=session,
                               hint="record one with `sportscap capture record`")
    cam = camera if isinstance(camera, CameraModel) else CameraModel.load(camera)
    al = align_session(session, first_pulse=first_pulse, mocap_frames_per_pulse=mocap_frames_per_pulse)
    return export_pairs(videos[0], al, cam, fit, body_model, out, **kwargs)


__all__ = ["ExportResult", "FitArrays", "export_pairs", "export_session", "interpolate_fit", "submotion_labels"]
