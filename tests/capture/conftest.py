"""Shared, expensive fixtures of the capture tests (rendered once per session)."""
from __future__ import annotations

import numpy as np
import pytest

from capture.calibration import BoardSpec
from capture.synthetic import camera_rays, random_board_poses, render_board_view

PINHOLE_SIZE = (640, 480)
# Centred, square pixels, no distortion: the camera VTK can render, so the same one films the "day".
PINHOLE_K = np.array([[600.0, 0, PINHOLE_SIZE[0] / 2 - 0.5], [0, 600.0, PINHOLE_SIZE[1] / 2 - 0.5], [0, 0, 1]])
BOARD = "7x5:0.04:0.03:DICT_5X5_100"


@pytest.fixture(scope="session")
def pinhole_board_views():
    """(BoardSpec, K, [12 grey uint8 views of the board]) through the pinhole camera."""
    spec = BoardSpec.parse(BOARD)
    rng = np.random.default_rng(11)
    rays = camera_rays(PINHOLE_K, np.zeros(5), PINHOLE_SIZE, 2)
    views = [render_board_view(spec, PINHOLE_K, np.zeros(5), PINHOLE_SIZE, r, t, rng=rng, rays=rays).image
             for r, t in random_board_poses(spec, PINHOLE_K, PINHOLE_SIZE, 12, rng)]
    return spec, PINHOLE_K, views
