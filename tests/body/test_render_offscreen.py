"""Off-screen rendering: images of the right size, not blank, the mesh and the points visible."""
from __future__ import annotations

import numpy as np

from body.render import FRONT, SIDE, OffscreenRenderer, PointSet


def _box_mesh():
    v = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (0.0, 1.0) for z in (-0.1, 0.1)], dtype=np.float64)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def test_render_is_sized_and_shows_mesh_and_points():
    v, f = _box_mesh()
    with OffscreenRenderer(f, window_size=(160, 200), background="white") as r:
        img = r.render(v, [PointSet(np.array([[0.0, 0.5, 0.15]]), color="red", size=0.05)], FRONT)
        side = r.render(v + 0.01, [], SIDE)
    assert img.shape == (200, 160, 3) and img.dtype == np.uint8
    non_white = np.any(img < 240, axis=2)
    assert non_white.mean() > 0.02, "mesh pixels missing"
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)
    assert red.sum() > 5, "marker sphere not drawn"
    assert side.std() > 5
