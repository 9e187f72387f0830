"""Synthetic calibration views: a ChArUco board seen by a KNOWN camera, for tests without a lab.

Rendering follows the OpenCV camera model, distortion included: every output pixel is undistorted
(fixed-point inverse of the distortion polynomial), cast as a ray, intersected with the board
plane, and looked up in the board's printed image (`cv2.remap`). It is done at `supersample` x the output
resolution and area-averaged down, then blurred and given Gaussian noise, like a real sensor.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from capture.calibration import BoardSpec, undistort_normalized


@dataclass(frozen=True)
class BoardView:
    image: np.ndarray        # (H, W) uint8
    corners: np.ndarray      # (N, 2) float64 true pixel positions of every ChArUco corner (by id)
    in_view: np.ndarray      # (N,) bool: the corner projects inside the image, in front of the camera
    rvec: np.ndarray         # (3,) board -> camera rotation (axis-angle)
    tvec: np.ndarray         # (3,) metres


@functools.lru_cache(maxsize=8)
def board_image(spec: BoardSpec, px_per_m: float, margin_px: int) -> np.ndarray:
    """The printed board (uint8, white margin): pixel (u, v) shows board point ((u - margin)/px_per_m, ...)."""
    w = int(round(spec.cols * spec.square_m * px_per_m)) + 2 * margin_px
    h = int(round(spec.rows * spec.square_m * px_per_m)) + 2 * margin_px
    return spec.board().generateImage((w, h), marginSize=margin_px, borderBits=1)


def camera_rays(K: np.ndarray, dist: np.ndarray, image_size: tuple[int, int], supersample: int = 2) -> np.ndarray:
    """(H*s, W*s, 2) float32 ideal normalized coordinates (x/z, y/z) of the supersampled pixel centres.

    Solving the undistortion is the costly step of rendering: compute this once per camera and pass it
    to every `render_board_view` of that camera.
    """
    W, H = image_size
    us = (np.arange(W * supersample) + 0.5) / supersample - 0.5
    vs = (np.arange(H * supersample) + 0.5) / supersample - 0.5
    if not np.any(np.asarray(dist)):  # no distortion: separable
        x = ((us - K[0, 2]) / K[0, 0]).astype(np.float32)
        y = ((vs - K[1, 2]) / K[1, 1]).astype(np.float32)
        return np.stack(np.broadcast_arrays(x[None, :], y[:, None]), axis=-1)
    # The lens map is smooth: solve it on a grid every 2 output pixels and interpolate bicubically
    # (error < 1e-4 px for ordinary lenses; 16x fewer points through the fixed-point solve).
    from scipy.ndimage import map_coordinates

    step = 2.0
    gu = np.arange(-3 * step, W + 3 * step, step)
    gv = np.arange(-3 * step, H + 3 * step, step)
    grid = undistort_normalized(np.stack(np.meshgrid(gu, gv), axis=-1), K, dist)
    cu = np.broadcast_to(((us - gu[0]) / step)[None, :], (vs.size, us.size))
    cv = np.broadcast_to(((vs - gv[0]) / step)[:, None], (vs.size, us.size))
    out = [map_coordinates(grid[..., k], [cv, cu], order=3, mode="nearest") for k in range(2)]
    return np.stack(out, axis=-1).astype(np.float32)


def render_board_view(spec: BoardSpec, K: np.ndarray, dist: np.ndarray, image_size: tuple[int, int],
                      rvec: np.ndarray, tvec: np.ndarray, *, rng: np.random.Generator | None = None,
                      noise_sigma: float = 1.5, blur_sigma: float = 0.6, supersample: int = 2,
                      background: int = 110, rays: np.ndarray | None = None) -> BoardView:
    """Render the board at pose (rvec, tvec) (board -> camera, metres) through camera (K, dist).

    rays: `camera_rays(K, dist, image_size, supersample)`, to share between views of one camera.
    """
    import cv2

    rng = rng if rng is not None else np.random.default_rng(0)
    W, H = image_size
    s = supersample
    R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    t = np.asarray(tvec, dtype=np.float64).ravel()
    xy = camera_rays(K, dist, image_size, s) if rays is None else rays
    x, y = xy[..., 0], xy[..., 1]
    # Ray (x, y, 1) meets the board plane at lam (x, y, 1) with lam = (n . t) / (n . d), n = R[:, 2]; in
    # board coordinates the hit is R^T (lam d - t), so only d . R[:, k] = x R0k + y R1k + R2k is needed.
    Rf = R.astype(np.float32)
    rt = R.T @ t
    a0 = x * Rf[0, 0] + y * Rf[1, 0] + Rf[2, 0]
    a1 = x * Rf[0, 1] + y * Rf[1, 1] + Rf[2, 1]
    a2 = x * Rf[0, 2] + y * Rf[1, 2] + Rf[2, 2]
    lam = np.float32(rt[2]) / np.where(np.abs(a2) > 1e-12, a2, np.float32(1e-12))
    margin = 40
    px_per_m = 2400.0
    img = board_image(spec, px_per_m, margin)
    mapx = (lam * a0 - np.float32(rt[0])) * np.float32(px_per_m) + np.float32(margin - 0.5)
    mapy = (lam * a1 - np.float32(rt[1])) * np.float32(px_per_m) + np.float32(margin - 0.5)
    mapx[lam <= 0] = -1e4
    tex = rng.normal(background, 12, size=(H * s // 8 + 1, W * s // 8 + 1)).clip(0, 255).astype(np.uint8)
    bg = cv2.resize(tex, (W * s, H * s), interpolation=cv2.INTER_CUBIC)
    hi = cv2.remap(img, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    inside = cv2.remap(np.ones_like(img, dtype=np.uint8), mapx, mapy, cv2.INTER_NEAREST,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    hi = np.where(inside, hi, bg).astype(np.float32)
    lo = cv2.resize(hi, (W, H), interpolation=cv2.INTER_AREA)
    if blur_sigma > 0:
        lo = cv2.GaussianBlur(lo, (0, 0), blur_sigma)
    lo = lo + rng.normal(0, noise_sigma, lo.shape)
    out = np.clip(np.rint(lo), 0, 255).astype(np.uint8)
    P = spec.corner_points()
    corners = cv2.projectPoints(P, np.asarray(rvec, np.float64), t, K, dist)[0].reshape(-1, 2)
    z = (P @ R.T + t)[:, 2]
    in_view = (z > 0) & (corners[:, 0] >= 0) & (corners[:, 0] <= W - 1) & (corners[:, 1] >= 0) & (corners[:, 1] <= H - 1)
    return BoardView(out, corners, in_view, np.asarray(rvec, np.float64).ravel(), t)


def random_board_poses(spec: BoardSpec, K: np.ndarray, image_size: tuple[int, int], n: int,
                       rng: np.random.Generator, *, distance_m: tuple[float, float] = (0.35, 0.8),
                       max_tilt_deg: float = 40.0, min_in_view: float = 0.7) -> list[tuple[np.ndarray, np.ndarray]]:
    """`n` board poses (rvec, tvec), board -> camera, tilted up to `max_tilt_deg`, spread over the whole
    image (corners and edges too, where distortion is largest) with >= `min_in_view` of the corners inside."""
    import cv2

    W, H = image_size
    P = spec.corner_points()
    centre = np.array([spec.cols * spec.square_m / 2, spec.rows * spec.square_m / 2, 0.0])
    poses = []
    while len(poses) < n:
        tilt = np.deg2rad(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        spin = np.deg2rad(rng.uniform(-25, 25))
        Rm = cv2.Rodrigues(np.array([tilt[0], tilt[1], 0.0]))[0] @ cv2.Rodrigues(np.array([0, 0, spin]))[0]
        z = rng.uniform(*distance_m)
        # Aim the board centre at a random pixel anywhere in the image.
        u, v = rng.uniform(0.1, 0.9) * W, rng.uniform(0.1, 0.9) * H
        off = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
        tvec = off - Rm @ centre
        rvec = cv2.Rodrigues(Rm)[0].ravel()
        uv = cv2.projectPoints(P, rvec, tvec, K, np.zeros(5))[0].reshape(-1, 2)
        inside = (uv[:, 0] > 4) & (uv[:, 0] < W - 5) & (uv[:, 1] > 4) & (uv[:, 1] < H - 5)
        if inside.mean() >= min_in_view:
            poses.append((rvec, tvec))
    return poses


__all__ = ["BoardView", "board_image", "camera_rays", "random_board_poses", "render_board_view", "undistort_normalized"]
