"""Synthetic paired data: the body model rendered off-screen in poses sampled from a prior's sub-motion spaces.

For each sample: a sub-motion class (uniform), a pose from that class's space (`space.sample`), random
shape, a random view (yaw all round, pitch +-30 deg, distance 5-7 m) applied as the root orientation in the
camera frame, random mesh colour, light and background (flat colour + noise). The camera is a pinhole at
(0, 0, D) looking down -Z (x right, y up), vertical field of view 30 deg; 2D keypoints are the exact pinhole
projections of the BODY_25 keypoints as `body.keypoints` makes them (14 from joints, 11 from surface
vertices), like the capture export. Visibility compares each keypoint's depth with the rendered depth
buffer at its pixel: a joint keypoint more than `occlusion_tol` metres (a surface keypoint: `surface_tol`)
behind the visible surface is "labeled but not visible" (1), else visible (2).
Crops: a square around the projected mesh (15 % margin), resized to `size` x `size`.
Body forward runs vectorized over chunks of samples; rendering is one reused plotter, one image at a time.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from pairs.format import PairedData
from trainer.errors import UserInputError
from trainer.prior import GENERAL
from trainer.skeleton import body25_layout

__all__ = ["SceneConfig", "SynthConfig", "make_synthetic", "render_poses"]

log = logging.getLogger(__name__)
_FOV_DEG = 30.0


@dataclass(frozen=True)
class SynthConfig:
    """n samples of size x size pixels. Angles in degrees, distances in metres."""

    n: int = 3000
    size: int = 64
    seed: int = 0
    yaw_range: float = 180.0
    pitch_range: float = 30.0
    distance: tuple[float, float] = (5.0, 7.0)
    beta_std: float = 0.8
    occlusion_tol: float = 0.2    # joint keypoints (inside the body)
    surface_tol: float = 0.03     # surface keypoints (nose, eyes, ears, toes, heels)
    held_out: float = 0.1

    def check(self) -> "SynthConfig":
        if self.n < 1:
            raise UserInputError(f"--n must be at least 1, got {self.n}")
        if not 16 <= self.size <= 1024:
            raise UserInputError(f"--size must lie in 16..1024 pixels, got {self.size}")
        if not (0.0 <= self.yaw_range <= 180.0 and 0.0 <= self.pitch_range <= 90.0):
            raise UserInputError(f"--yaw must lie in [0, 180] and --pitch in [0, 90] degrees, got {self.yaw_range}, "
                                 f"{self.pitch_range}")
        if not 0.0 <= self.held_out < 1.0:
            raise UserInputError(f"held-out fraction must lie in [0, 1), got {self.held_out}")
        return self


def _classes(space) -> list[str]:
    return [str(s) for s in space.submotions if s != GENERAL] or [GENERAL]


def _sample_poses(space, classes: list[str], labels: np.ndarray, seed: int) -> np.ndarray:
    """(N, 72) SMPL poses (root = identity unless the space models it) for the class labels (N,)."""
    n = len(labels)
    poses = np.zeros((n, 72), np.float64)
    rep = str(space.representation)
    for i, name in enumerate(classes):
        idx = np.flatnonzero(labels == i)
        if len(idx) == 0:
            continue
        theta = np.asarray(space.sample(name, len(idx), seed=seed + 7919 * i), np.float64).reshape(len(idx), -1)
        if rep == "smpl_full":
            poses[idx] = theta
        else:
            poses[idx, 3:] = theta
    return poses


def _view_rotations(rng: np.random.Generator, n: int, cfg: SynthConfig):
    from scipy.spatial.transform import Rotation

    yaw = rng.uniform(-cfg.yaw_range, cfg.yaw_range, n)
    pitch = rng.uniform(-cfg.pitch_range, cfg.pitch_range, n)
    return Rotation.from_euler("yx", np.stack([yaw, pitch], 1), degrees=True)  # extrinsic: turn, then camera tilt


def _posed_bodies(body_model, poses: np.ndarray, betas: np.ndarray, chunk: int = 256):
    """Vectorized forward in chunks: vertices (N, V, 3) float32, their unit normals (N, V, 3) and joints
    (N, 24, 3), pelvis at the origin (normals computed here, batched, so the renderer needs no VTK filter)."""
    import torch

    verts, normals, joints = [], [], []
    with torch.no_grad():
        for s in range(0, len(poses), chunk):
            p = torch.as_tensor(poses[s:s + chunk], dtype=body_model.dtype).reshape(-1, 24, 3)
            b = torch.as_tensor(betas[s:s + chunk], dtype=body_model.dtype)
            out = body_model(p, b)
            pelvis = out.joints[:, :1]
            verts.append((out.vertices - pelvis).float().numpy())
            normals.append(body_model.vertex_normals(out.vertices).float().numpy())
            joints.append((out.joints - pelvis).float().numpy())
    return np.concatenate(verts), np.concatenate(normals), np.concatenate(joints)


class _Scene:
    """One reused pyvista plotter: RGB + depth of a mesh seen down -Z by a pinhole camera.

    The camera stays fixed at (0, 0, _EYE) (moving a pyvista camera costs a re-render); a body at distance
    D is shifted by _EYE - D along z instead. Depth comes from the z-buffer (no second render).
    """

    _EYE, _NEAR, _FAR = 10.0, 0.5, 40.0

    def __init__(self, faces: np.ndarray, vertices: np.ndarray, res: int):
        from body.render import ensure_offscreen

        ensure_offscreen()
        import pyvista as pv

        f = np.asarray(faces, np.int64)
        cells = np.hstack([np.full((len(f), 1), 3, np.int64), f]).ravel()
        self.mesh = pv.PolyData(vertices.astype(np.float32), cells)
        self.mesh.point_data["Normals"] = np.zeros_like(vertices, dtype=np.float32)
        self.mesh.point_data.active_normals_name = "Normals"
        self.plotter = p = pv.Plotter(off_screen=True, window_size=[res, res])
        # our own point normals + Gouraud interpolation: smooth shading without pyvista's per-frame normals filter
        self.actor = p.add_mesh(self.mesh, color="tan", smooth_shading=False)
        self.actor.prop.interpolation = "gouraud"
        p.set_background("black")
        p.remove_all_lights()
        self.light = pv.Light(position=(0.0, 2.0, self._EYE + 8.0), focal_point=(0.0, 0.0, 0.0), intensity=1.0)
        p.add_light(self.light)
        p.camera_position = [(0.0, 0.0, self._EYE), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)]
        p.camera.view_angle = _FOV_DEG
        self.res = res

    def render(self, vertices, normals, distance, colour, light_pos, intensity, ambient):
        """vertices (V, 3) camera frame of a camera at distance `distance` -> RGB (res, res, 3) uint8 and
        depth (res, res): distance along the view axis in metres, NaN on the background."""
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkCommonCore import vtkFloatArray

        p = self.plotter
        shift = np.array([0.0, 0.0, self._EYE - distance], np.float32)
        self.mesh.points = np.asarray(vertices, np.float32) + shift
        self.mesh.point_data["Normals"][:] = normals
        self.mesh.point_data["Normals"].Modified() if hasattr(self.mesh.point_data["Normals"], "Modified") else None
        self.mesh.Modified()
        self.actor.prop.color = colour
        self.actor.prop.ambient = ambient
        self.light.position = tuple(np.asarray(light_pos) + shift)
        self.light.intensity = float(intensity)
        p.camera.clipping_range = (self._NEAR, self._FAR)
        p.render()
        rgb = np.asarray(p.screenshot(return_img=True))[..., :3]
        buf = vtkFloatArray()
        p.ren_win.GetZbufferData(0, 0, self.res - 1, self.res - 1, buf)
        z = vtk_to_numpy(buf).reshape(self.res, self.res)[::-1]            # rows bottom-up in OpenGL
        n, f = self._NEAR, self._FAR
        depth = 2.0 * n * f / (f + n - (2.0 * z - 1.0) * (f - n))  # = distance - z of the surface point
        return rgb, np.where(z < 1.0, depth, np.nan)

    def close(self):
        self.plotter.close()


def _project(points: np.ndarray, distance: np.ndarray, res: int) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection. points: (N, P, 3) camera frame; distance: (N,) -> pixels (N, P, 2), depth (N, P)."""
    f = 0.5 * res / np.tan(np.radians(_FOV_DEG) / 2)
    depth = distance[:, None] - points[..., 2]
    uv = np.stack([0.5 * res + f * points[..., 0] / depth, 0.5 * res - f * points[..., 1] / depth], -1)
    return uv, depth


def _depth_visibility(depth: np.ndarray, uv: np.ndarray, jdepth: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(25,) 2 = visible, 1 = labelled but hidden: a keypoint behind the depth buffer at its pixel by more than
    `tol` (m) is occluded; depth (res, res) m (inf off the body), uv (25, 2) px, jdepth (25,) m."""
    res = depth.shape[0]
    px = np.clip(np.floor(uv).astype(int), 0, res - 1)
    surface = depth[px[:, 1], px[:, 0]]
    return np.where(np.isfinite(surface) & (jdepth - surface > tol), 1, 2)


def _square_crop(fg: np.ndarray) -> tuple[float, float, float]:
    """(x0, y0, side) px of the square crop around the silhouette `fg` (res, res) bool, 15 % margin."""
    ys, xs = np.nonzero(fg)
    if len(xs) == 0:
        xs, ys = np.array([fg.shape[1] // 2]), np.array([fg.shape[0] // 2])
    cx, cy = 0.5 * (xs.min() + xs.max() + 1), 0.5 * (ys.min() + ys.max() + 1)
    side = 1.15 * max(xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min(), 8)
    return cx - side / 2, cy - side / 2, side


def make_synthetic(space, body_model, cfg: SynthConfig = SynthConfig(),
                   progress: Callable[[int, int], None] | None = None) -> PairedData:
    """Render `cfg.n` synthetic pairs from `space` (a priors.EmbeddingSpace) and `body_model` (body.BodyModel)."""
    import cv2
    from scipy.spatial.transform import Rotation

    cfg.check()
    rng = np.random.default_rng(cfg.seed)
    classes = _classes(space)
    n, size, res = cfg.n, cfg.size, 2 * cfg.size
    labels = rng.integers(0, len(classes), n)
    poses = _sample_poses(space, classes, labels, cfg.seed)
    view = _view_rotations(rng, n, cfg)
    poses[:, :3] = (view * Rotation.from_rotvec(poses[:, :3])).as_rotvec()   # root in the camera frame
    S = min(int(body_model.num_betas), 10)
    betas = (rng.normal(0.0, cfg.beta_std, (n, S))).astype(np.float32)
    distance = rng.uniform(*cfg.distance, n)
    offset = np.concatenate([rng.uniform(-0.3, 0.3, (n, 2)), np.zeros((n, 1))], 1)

    verts, normals, joints = _posed_bodies(body_model, poses, betas)
    verts += offset[:, None].astype(np.float32)
    joints += offset[:, None].astype(np.float32)
    layout = body25_layout(body_model)
    j25 = layout.keypoints(joints, verts)
    uv25, jdepth = _project(j25, distance, res)
    # a joint keypoint lies inside the body, a surface keypoint on it: different depth tolerances
    tol = np.where(layout.vertex_ids >= 0, cfg.surface_tol, cfg.occlusion_tol)

    images = np.empty((n, size, size, 3), np.uint8)
    joints2d = np.empty((n, 25, 2), np.float32)
    vis = np.zeros((n, 25), np.uint8)
    bbox = np.empty((n, 4), np.float32)
    scene = _Scene(body_model.faces.cpu().numpy() if hasattr(body_model.faces, "cpu") else body_model.faces,
                   verts[0], res)
    try:
        for i in range(n):
            colour = rng.uniform(0.25, 0.95, 3)
            light = rng.normal(0.0, 1.0, 3) * np.array([4.0, 4.0, 1.0]) + np.array([0.0, 2.0, 8.0])
            rgb, depth = scene.render(verts[i], normals[i], distance[i], colour, light, rng.uniform(0.6, 1.2), rng.uniform(0.1, 0.4))
            fg = np.isfinite(depth)
            bg = rng.uniform(0, 255, 3) + rng.normal(0, rng.uniform(0, 30), (res, res, 3))
            frame = np.where(fg[..., None], rgb, np.clip(bg, 0, 255)).astype(np.uint8)
            vis[i] = _depth_visibility(depth, uv25[i], jdepth[i], tol)
            x0, y0, side = _square_crop(fg)
            k = size / side
            A = np.array([[k, 0, -k * x0], [0, k, -k * y0]])
            images[i] = cv2.warpAffine(frame, A, (size, size), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REPLICATE)
            joints2d[i] = (uv25[i] - [x0, y0]) * k
            bbox[i] = (x0, y0, side, side)
            if progress is not None:
                progress(i + 1, n)
    finally:
        scene.close()
    split = np.zeros(n, np.uint8)
    split[rng.permutation(n)[: int(round(cfg.held_out * n))]] = 1
    meta = {"generator": "trainer.synthetic", "seed": cfg.seed, "n": n, "size": size, "fov_deg": _FOV_DEG,
            "render_resolution": res, "prior": f"{space.name}@{space.version}", "prior_digest": str(space.digest),
            "body_model_id": str(body_model.model_id), "body_model_digest": str(body_model.digest),
            "occlusion_tol_m": cfg.occlusion_tol, "surface_tol_m": cfg.surface_tol,
            "body25_vertex_ids": [int(v) for v in layout.vertex_ids]}
    return PairedData(images=images, joints2d=joints2d, visibility=vis, bbox=bbox, submotion=labels.astype(np.int16),
                      submotions=tuple(classes), poses=poses.astype(np.float32), betas=betas,
                      joints3d=joints.astype(np.float32), split=split, source="synthetic", meta=meta)


@dataclass(frozen=True)
class SceneConfig:
    """How `render_poses` films given poses. Angles in degrees, lengths in metres.

    yaw_range:  camera azimuth about the athlete, uniform in +-yaw_range.
    distance:   horizontal camera distance; height: camera height above the pelvis (sets the elevation).
    clutter:    random shapes drawn on every background (`trainer.clutter.background`).
    occluder:   probability that a bar hides one limb keypoint (`trainer.clutter.limb_occluder`).
    source_px:  (lo, hi) or None: the crop is first resampled to a side uniform in lo..hi pixels, then to
                `size`: the athlete as filmed at a varying resolution (None: straight to `size`).
    Motion blur comes from the poses: give several sub-frame poses per image (see `render_poses`).
    """

    size: int = 64
    seed: int = 0
    yaw_range: float = 180.0
    distance: tuple[float, float] = (5.0, 8.0)
    height: tuple[float, float] = (-1.0, 3.0)
    clutter: int = 6
    occluder: float = 0.3
    source_px: tuple[int, int] | None = (64, 128)
    occlusion_tol: float = 0.2
    surface_tol: float = 0.03

    def check(self) -> "SceneConfig":
        if not 16 <= self.size <= 1024:
            raise UserInputError(f"crop size must lie in 16..1024 pixels, got {self.size}")
        if not 0.0 <= self.yaw_range <= 180.0:
            raise UserInputError(f"yaw range must lie in [0, 180] degrees, got {self.yaw_range}")
        if not 0.5 <= self.distance[0] <= self.distance[1]:
            raise UserInputError(f"camera distance must be an increasing range >= 0.5 m, got {self.distance}")
        if not self.height[0] <= self.height[1]:
            raise UserInputError(f"camera height must be an increasing range, got {self.height}")
        if not 0.0 <= self.occluder <= 1.0 or self.clutter < 0:
            raise UserInputError(f"occluder probability must lie in [0, 1] and clutter >= 0, got {self.occluder}, "
                                 f"{self.clutter}")
        if self.source_px is not None and not 8 <= self.source_px[0] <= self.source_px[1]:
            raise UserInputError(f"source_px must be an increasing range >= 8 pixels, got {self.source_px}")
        return self


def _camera_views(rng: np.random.Generator, n: int, cfg: SceneConfig):
    """(view rotations (N,), range to the pelvis (N,)): a camera at azimuth yaw, horizontal distance d and
    height h above the pelvis, looking at it, is the body turned by yaw then tilted by the elevation."""
    from scipy.spatial.transform import Rotation

    yaw = rng.uniform(-cfg.yaw_range, cfg.yaw_range, n)
    d = rng.uniform(*cfg.distance, n)
    h = rng.uniform(*cfg.height, n)
    elevation = np.degrees(np.arctan2(h, d))   # camera above: the body's top turns toward it (+Rx)
    return Rotation.from_euler("yx", np.stack([yaw, elevation], 1), degrees=True), np.hypot(d, h)


def render_poses(body_model, poses: np.ndarray, trans: np.ndarray, betas: np.ndarray, submotion: np.ndarray,
                 submotions: tuple[str, ...], cfg: SceneConfig = SceneConfig(), split: np.ndarray | None = None,
                 meta: dict | None = None, progress: Callable[[int, int], None] | None = None) -> PairedData:
    """Film GIVEN poses (e.g. a fit's or the simulator's truth) with `cfg`'s camera and venue -> PairedData.

    poses: (N, 72) or (N, S, 72) SMPL rotvecs, root in the world (Y up); trans: (N, 3) or (N, S, 3) metres;
    betas: (N, B). With S sub-frames per image (poses across the exposure, in time order) the image is the
    mean of the S renders: motion blur at the motion's own speed; labels, depth and the crop come from the
    middle sub-frame. submotion: (N,) int into `submotions` (-1 unknown). Labels as in `make_synthetic`:
    root in the camera frame, joints3d pelvis-relative (plus the lateral offset), 2D exact projections,
    self-occlusion from the depth buffer, and keypoints under an occluder "labeled but not visible".
    """
    import cv2
    from scipy.spatial.transform import Rotation

    from trainer.clutter import background, limb_occluder, occluded_keypoints

    cfg.check()
    poses = np.asarray(poses, np.float64)
    trans = np.asarray(trans, np.float64)
    if poses.ndim == 2:
        poses, trans = poses[:, None], trans[:, None]
    n, S = poses.shape[:2]
    mid = S // 2
    if poses.shape[2:] != (72,) or trans.shape != (n, S, 3) or len(betas) != n or len(submotion) != n:
        raise UserInputError(f"render_poses needs poses (N, [S,] 72), trans (N, [S,] 3), betas (N, B) and "
                             f"submotion (N,); got {poses.shape}, {trans.shape}, {np.shape(betas)}, "
                             f"{np.shape(submotion)}")
    # sub-frames equal to the middle one (a still phase; the caller may repeat the middle pose there) cost no render
    same = (poses == poses[:, mid:mid + 1]).all(-1) & (trans == trans[:, mid:mid + 1]).all(-1)
    rng = np.random.default_rng(cfg.seed)
    size = cfg.size
    res = 2 * max(size, cfg.source_px[1] if cfg.source_px else size)
    view, distance = _camera_views(rng, n, cfg)
    cam = poses.copy()
    for s in range(S):
        cam[:, s, :3] = (view * Rotation.from_rotvec(poses[:, s, :3])).as_rotvec()
    # the pelvis moves with trans (SMPL rotates about the pelvis joint): sub-frames shift by the view-turned delta
    delta = np.stack([view.apply(trans[:, s] - trans[:, mid]) for s in range(S)], 1)        # (N, S, 3)
    B = min(int(body_model.num_betas), np.shape(betas)[1])
    b = np.asarray(betas, np.float32)[:, :B]
    verts, normals, joints = _posed_bodies(body_model, cam.reshape(n * S, 72), np.repeat(b, S, 0))
    V = verts.shape[1]
    verts = verts.reshape(n, S, V, 3) + delta[:, :, None].astype(np.float32)
    normals = normals.reshape(n, S, V, 3)
    joints = joints.reshape(n, S, 24, 3)[:, mid]
    offset = np.concatenate([rng.uniform(-0.3, 0.3, (n, 2)), np.zeros((n, 1))], 1).astype(np.float32)
    verts += offset[:, None, None]
    joints = joints + offset[:, None]
    layout = body25_layout(body_model)
    j25 = layout.keypoints(joints, verts[:, mid])
    uv25, jdepth = _project(j25, distance, res)
    tol = np.where(layout.vertex_ids >= 0, cfg.surface_tol, cfg.occlusion_tol)

    images = np.empty((n, size, size, 3), np.uint8)
    joints2d = np.empty((n, 25, 2), np.float32)
    vis = np.zeros((n, 25), np.uint8)
    bbox = np.empty((n, 4), np.float32)
    scene = _Scene(body_model.faces.cpu().numpy() if hasattr(body_model.faces, "cpu") else body_model.faces,
                   verts[0, 0], res)
    try:
        for i in range(n):
            colour = rng.uniform(0.25, 0.95, 3)
            light = rng.normal(0.0, 1.0, 3) * np.array([4.0, 4.0, 1.0]) + np.array([0.0, 2.0, 8.0])
            intensity, ambient = rng.uniform(0.6, 1.2), rng.uniform(0.1, 0.4)
            bg = background(rng, res, cfg.clutter).astype(np.float32)
            def layer(s):
                rgb, depth_s = scene.render(verts[i, s], normals[i, s], distance[i], colour, light, intensity, ambient)
                return np.where(np.isfinite(depth_s)[..., None], rgb, bg), depth_s

            still, depth = layer(mid)      # the middle sub-frame gives the labels, depth and crop
            acc = still.copy()
            for s in range(S):
                if s != mid:               # a sub-frame equal to the middle one reuses its render
                    acc += still if same[i, s] else layer(s)[0]
            frame = np.clip(acc / S, 0, 255).astype(np.uint8)
            fg = np.isfinite(depth)
            vis[i] = _depth_visibility(depth, uv25[i], jdepth[i], tol)
            if cfg.occluder and rng.random() < cfg.occluder:
                torso = float(np.linalg.norm(uv25[i, 1] - uv25[i, 8]))
                mask, c = limb_occluder(rng, uv25[i], res, max(torso, 4.0))
                frame[mask] = c
                vis[i][occluded_keypoints(mask, uv25[i])] = 1
            x0, y0, side = _square_crop(fg)
            src = size if cfg.source_px is None else int(rng.integers(cfg.source_px[0], cfg.source_px[1] + 1))
            k = src / side
            A = np.array([[k, 0, -k * x0], [0, k, -k * y0]])
            crop = cv2.warpAffine(frame, A, (src, src), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REPLICATE)
            images[i] = crop if src == size else cv2.resize(crop, (size, size), interpolation=cv2.INTER_LINEAR
                                                            if src < size else cv2.INTER_AREA)
            joints2d[i] = (uv25[i] - [x0, y0]) * (size / side)
            bbox[i] = (x0, y0, side, side)
            if progress is not None:
                progress(i + 1, n)
    finally:
        scene.close()
    out_poses = cam[:, mid].astype(np.float32)
    info = {"generator": "trainer.synthetic.render_poses", "seed": cfg.seed, "n": n, "size": size,
            "fov_deg": _FOV_DEG, "render_resolution": res, "subframes": S, "clutter": cfg.clutter,
            "occluder": cfg.occluder, "source_px": list(cfg.source_px) if cfg.source_px else None,
            "body_model_id": str(body_model.model_id), "body_model_digest": str(body_model.digest),
            "occlusion_tol_m": cfg.occlusion_tol, "surface_tol_m": cfg.surface_tol,
            "body25_vertex_ids": [int(v) for v in layout.vertex_ids], **(meta or {})}
    return PairedData(images=images, joints2d=joints2d, visibility=vis, bbox=bbox,
                      submotion=np.asarray(submotion, np.int16), submotions=tuple(submotions), poses=out_poses,
                      betas=b, joints3d=joints.astype(np.float32),
                      split=None if split is None else np.asarray(split, np.uint8), source="synthetic", meta=info)
