"""Joint layouts the trainer speaks: SMPL's 24 joints (3D) and OpenPose BODY_25 (2D, SMART's annotation format).

BODY_25 keypoints come from the body model as `body.keypoints` defines them (14 from SMPL joints, 11 from
surface vertices: nose, eyes, ears, toes, heels), the same map the capture export uses.
Left/right are the person's own sides (SMPL: +X is the body's left); mirroring is `body.mirror`'s.
"""
from __future__ import annotations

import numpy as np

from body.keypoints import BODY25_NAMES, Body25Map, body25_map

__all__ = ["BODY25_EDGES", "BODY25_NAMES", "MIDHIP", "NECK", "body25_layout"]

NECK, MIDHIP = 1, 8  # the torso used by torso-normalized PCK
# OpenPose's BODY_25 limbs, for drawing.
BODY25_EDGES = ((1, 0), (0, 15), (15, 17), (0, 16), (16, 18), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7),
                (1, 8), (8, 9), (9, 10), (10, 11), (11, 22), (22, 23), (11, 24), (8, 12), (12, 13), (13, 14),
                (14, 19), (19, 20), (14, 21))


def body25_layout(body_model) -> Body25Map:
    """How BODY_25 comes from `body_model` (a body.BodyModel): capture's map, 14 keypoints from joints and
    11 from surface vertices, so that synthetic sets, capture exports and the network agree."""
    a = body_model.arrays
    return body25_map(np.asarray(a.v_template), np.asarray(a.weights), len(a.parents))
