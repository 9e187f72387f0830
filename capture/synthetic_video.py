"""Synthetic reference-camera video: a posed body rendered off-screen (pyvista/VTK over EGL) by a KNOWN camera.

The VTK camera is set from the OpenCV model: centre C = -R^T t, looking along R^T z, up = -R^T y,
vertical view angle 2 atan(H / 2 fy). VTK's principal point is the image centre and it has no lens
distortion, so the camera must have fx == fy, cx = W/2 - 1/2, cy = H/2 - 1/2 (OpenCV pixel centres)
and zero distortion; `render_body_frames` refuses others.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from capture.calibration import CameraModel
from capture.errors import CameraError


def vtk_camera(camera: CameraModel) -> tuple[tuple, tuple, tuple, float]:
    """(position, focal point, view up, vertical view angle in degrees) for a posed pinhole camera."""
    W, H = camera.image_size
    K = camera.K
    if (abs(K[0, 0] - K[1, 1]) > 1e-6 * K[0, 0] or abs(K[0, 2] - (W / 2 - 0.5)) > 1e-6
            or abs(K[1, 2] - (H / 2 - 0.5)) > 1e-6 or np.any(np.abs(camera.dist) > 0)):
        raise ValueError("VTK renders only a centred, square-pixel, distortion-free pinhole camera")
    if not camera.has_pose:
        raise ValueError("camera has no pose")
    Rt = camera.R.T
    C = -Rt @ camera.t
    return tuple(C), tuple(C + Rt[:, 2]), tuple(-Rt[:, 1]), float(np.degrees(2 * np.arctan(H / 2 / K[1, 1])))


def render_body_frames(camera: CameraModel, faces: np.ndarray, vertices: np.ndarray, *,
                       color: str = "#d9b99b", background: str = "#303030", lighting: bool = True) -> Iterator[np.ndarray]:
    """Yield (H, W, 3) uint8 BGR frames of the mesh posed as vertices (N, V, 3), metres world Y up.

    lighting=False renders a flat silhouette (for checking the camera model against projections).
    """
    from body.render import ensure_offscreen

    ensure_offscreen()
    import pyvista as pv

    pos, focal, up, angle = vtk_camera(camera)
    W, H = camera.image_size
    f = np.asarray(faces, np.int64)
    mesh = pv.PolyData(np.asarray(vertices[0], np.float32), np.hstack([np.full((len(f), 1), 3), f]).ravel())
    plotter = pv.Plotter(off_screen=True, window_size=[W, H])
    try:
        plotter.add_mesh(mesh, color=color, smooth_shading=lighting, lighting=lighting)
        plotter.set_background(background)
        for v in vertices:
            mesh.points = np.asarray(v, np.float32)
            plotter.camera_position = [pos, focal, up]
            plotter.camera.view_angle = angle
            plotter.reset_camera_clipping_range()
            plotter.render()
            img = np.asarray(plotter.screenshot(return_img=True))[..., :3]
            if img.shape[:2] != (H, W):
                raise CameraError(f"renderer returned {img.shape[1]}x{img.shape[0]}, asked {W}x{H}")
            yield np.ascontiguousarray(img[..., ::-1])
    finally:
        plotter.close()


def write_video(path: str | Path, frames: Iterator[np.ndarray], fps: float, codec: str = "MJPG") -> int:
    """Write BGR frames to `path` (temp name with the same extension, renamed when complete); returns the count."""
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    writer, n = None, 0
    try:
        for img in frames:
            if writer is None:
                writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*codec), float(fps), (img.shape[1], img.shape[0]))
                if not writer.isOpened():
                    raise CameraError(f"OpenCV cannot write {codec} video", path=path)
            writer.write(img)
            n += 1
        if writer is not None:
            writer.release()
            writer = None
        os.replace(tmp, path)
    finally:
        if writer is not None:
            writer.release()
        if os.path.exists(tmp):
            os.unlink(tmp)
    return n


__all__ = ["render_body_frames", "vtk_camera", "write_video"]
