"""Image-level nuisances of a sports venue for rendered pairs: a cluttered background and a bar occluding a limb.

Both work on one full rendered frame (before the crop) with a seeded generator, so a rendered set is
reproducible. `background` draws a flat colour with noise and `shapes` random rectangles, discs and lines
(boards, banners, spectators' silhouettes: edges the encoder must learn to ignore). `limb_occluder` lays a
bar across one limb keypoint (elbow, wrist, knee or ankle) and returns its mask; the renderer marks every
keypoint under it "labeled but not visible" (1), as an annotator would.
"""
from __future__ import annotations

import numpy as np

__all__ = ["LIMB_KEYPOINTS", "background", "limb_occluder", "occluded_keypoints"]

# BODY_25 indices of the limb keypoints an occluder may hide: RElbow, RWrist, LElbow, LWrist, RKnee, RAnkle,
# LKnee, LAnkle (trainer.skeleton / body.keypoints order).
LIMB_KEYPOINTS = (3, 4, 6, 7, 10, 11, 13, 14)


def background(rng: np.random.Generator, res: int, shapes: int = 0) -> np.ndarray:
    """(res, res, 3) uint8: a random flat colour plus pixel noise, with `shapes` random filled rectangles,
    discs and thick lines on top."""
    import cv2

    bg = rng.uniform(0, 255, 3) + rng.normal(0, rng.uniform(0, 30), (res, res, 3))
    img = np.clip(bg, 0, 255).astype(np.uint8)
    for _ in range(int(shapes)):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        kind = int(rng.integers(0, 3))
        p = rng.uniform(0, res, 2).astype(int)
        if kind == 0:
            q = (p + rng.uniform(0.05, 0.5, 2) * res).astype(int)
            cv2.rectangle(img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), colour, thickness=-1)
        elif kind == 1:
            cv2.circle(img, (int(p[0]), int(p[1])), int(rng.uniform(0.03, 0.2) * res), colour, thickness=-1)
        else:
            q = rng.uniform(0, res, 2).astype(int)
            cv2.line(img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), colour,
                     thickness=max(1, int(rng.uniform(0.005, 0.04) * res)))
    return img


def limb_occluder(rng: np.random.Generator, uv: np.ndarray, res: int, torso_px: float) -> tuple[np.ndarray, np.ndarray]:
    """A bar across one random limb keypoint. uv: (25, 2) keypoint pixels of the frame; torso_px: the
    Neck-MidHip length in pixels (sets the bar's width, 0.3-0.6 of it). Returns (mask (res, res) bool,
    colour (3,) uint8)."""
    import cv2

    k = LIMB_KEYPOINTS[int(rng.integers(0, len(LIMB_KEYPOINTS)))]
    c = uv[k] + rng.normal(0.0, 0.1 * torso_px, 2)
    angle = rng.uniform(0.0, np.pi)
    half_len, half_w = rng.uniform(0.6, 1.5) * torso_px, rng.uniform(0.15, 0.3) * torso_px
    d = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-d[1], d[0]])
    corners = np.stack([c + half_len * d + half_w * n, c - half_len * d + half_w * n,
                        c - half_len * d - half_w * n, c + half_len * d - half_w * n])
    mask = np.zeros((res, res), np.uint8)
    cv2.fillConvexPoly(mask, np.round(corners).astype(np.int32), 1)
    return mask.astype(bool), rng.integers(0, 256, 3).astype(np.uint8)


def occluded_keypoints(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(25,) bool: keypoints whose pixel lies under the occluder mask (outside the frame: not under it)."""
    res = mask.shape[0]
    px = np.floor(uv).astype(int)
    inside = (px >= 0).all(-1) & (px < res).all(-1)
    px = np.clip(px, 0, res - 1)
    return inside & mask[px[:, 1], px[:, 0]]
