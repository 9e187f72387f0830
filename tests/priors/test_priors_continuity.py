"""Continuity fix before PCA, quaternion mean, geodesic error."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from body.rotations import canonicalize_rotvecs, rotvec_geodesic_angle
from priors.continuity import accumulate_quat_scatter, make_continuous, mean_rotvec_from_scatter


def test_continuity_removes_the_flip_at_pi_and_keeps_rotations():
    angles = np.linspace(2.8, 3.5, 50)  # crosses pi: canonical rotvecs jump from +x*pi to -x*(2pi - a)
    raw = canonicalize_rotvecs(np.stack([angles, 0 * angles, 0 * angles], -1))[:, None, :]
    assert np.abs(np.diff(raw[:, 0, 0])).max() > 5.0
    scatter = accumulate_quat_scatter(raw)
    ref = mean_rotvec_from_scatter(scatter)
    fixed = make_continuous(raw, ref)
    assert np.abs(np.diff(fixed[:, 0, 0])).max() < 0.05
    np.testing.assert_allclose(Rotation.from_rotvec(fixed[:, 0]).as_matrix(),
                               Rotation.from_rotvec(raw[:, 0]).as_matrix(), atol=1e-12)


def test_quaternion_mean_and_geodesic():
    rng = np.random.default_rng(0)
    center = np.array([0.3, -0.2, 0.5])
    noise = Rotation.from_rotvec(rng.normal(0, 0.05, (500, 3)))
    rots = (Rotation.from_rotvec(center) * noise).as_rotvec()[:, None, :]
    ref = mean_rotvec_from_scatter(accumulate_quat_scatter(rots))
    assert rotvec_geodesic_angle(ref[0], center) < 0.01
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    oracle = (Rotation.from_rotvec(a).inv() * Rotation.from_rotvec(b)).magnitude()
    np.testing.assert_allclose(rotvec_geodesic_angle(a, b), oracle, atol=1e-9)
    np.testing.assert_allclose(rotvec_geodesic_angle(a, a + 0.0), 0.0, atol=1e-7)


def test_torch_continuity_matches_numpy():
    import torch

    from priors.continuity import make_continuous_torch

    rng = np.random.default_rng(2)
    r = rng.normal(0, 2.0, (40, 5, 3))
    ref = canonicalize_rotvecs(rng.normal(0, 1.5, (5, 3)))
    out = make_continuous_torch(torch.tensor(r), ref).numpy()
    np.testing.assert_allclose(out, make_continuous(r, ref), atol=1e-12)
