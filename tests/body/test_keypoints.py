"""BODY_25 keypoints on the body (body.keypoints) and their self-occlusion visibility (body.visibility)."""
from __future__ import annotations

import numpy as np

import body
from body.keypoints import derive_vertex_ids
from body.visibility import first_hits


def test_visibility_ray_casting_oracle():
    tri = np.array([[[-1.0, -1, 2], [1, -1, 2], [0, 1, 2]]])  # a triangle at z = 2 facing the camera
    s, face = first_hits(np.array([[0.0, 0, 4], [0, 0, 1], [5, 5, 4]]), tri)
    assert np.isclose(s[0], 0.5) and face[0] == 0   # behind the triangle: hit half-way
    assert np.isclose(s[1], 2.0)                    # in front of it: the hit is past the point (s > 1)
    assert face[2] == -1 and np.isinf(s[2])


def test_body25_vertices_on_the_default_model():
    m = body.load_body_model("default")
    a = m.arrays
    ids = derive_vertex_ids(a.v_template, a.weights)
    v = a.v_template
    nose, leye, reye, lheel, lbig = (v[ids[k]] for k in (0, 16, 15, 21, 19))
    assert leye[0] > nose[0] > reye[0] and leye[1] > nose[1]   # eyes above the nose, left is +x
    assert lbig[2] - lheel[2] > 0.15                           # toe in front of the heel
