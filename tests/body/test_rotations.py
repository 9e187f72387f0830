"""body.rotations: round trips, agreement with scipy (XYZW), any batch shape, angles at 0 and near pi, torch twin."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from body.rotations import (canonicalize_rotvecs, interpolate_rotmats, right_jacobian_inv, rotmat_to_rotvec,
                            rotmat_to_unitquat, rotvec_geodesic_angle, rotvec_to_rotmat, rotvec_to_unitquat,
                            unitquat_angle, unitquat_to_rotvec)


def _rotvecs(n, lo=0.0, hi=3.1, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return v * rng.uniform(lo, hi, size=(n, 1)) / np.linalg.norm(v, axis=1, keepdims=True)


def _same_quat(a, b, atol):
    """Equal up to the sign (q and -q are one rotation)."""
    s = np.where(np.einsum("...i,...i->...", a, b) < 0, -1.0, 1.0)[..., None]
    np.testing.assert_allclose(a * s, b, atol=atol)


def test_round_trips_and_right_jacobian():
    v = _rotvecs(500)
    np.testing.assert_allclose(rotmat_to_rotvec(rotvec_to_rotmat(v)), v, atol=1e-9)
    np.testing.assert_allclose(unitquat_to_rotvec(rotvec_to_unitquat(v)), v, atol=1e-12)
    np.testing.assert_allclose(unitquat_to_rotvec(rotmat_to_unitquat(rotvec_to_rotmat(v))), v, atol=1e-9)
    rng = np.random.default_rng(1)
    th, d = rng.normal(size=3) * 0.7, rng.normal(size=3) * 1e-6
    moved = rotmat_to_rotvec(rotvec_to_rotmat(th) @ rotvec_to_rotmat(d)) - th
    np.testing.assert_allclose(moved, right_jacobian_inv(th) @ d, atol=1e-11)


def test_agrees_with_scipy_xyzw():
    v = _rotvecs(300, seed=2)
    ref = Rotation.from_rotvec(v)
    np.testing.assert_allclose(rotvec_to_rotmat(v), ref.as_matrix(), atol=1e-12)
    _same_quat(rotvec_to_unitquat(v), ref.as_quat(), 1e-12)          # scipy's as_quat() is XYZW
    _same_quat(rotmat_to_unitquat(ref.as_matrix()), ref.as_quat(), 1e-12)
    np.testing.assert_allclose(unitquat_to_rotvec(ref.as_quat()), ref.as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(unitquat_to_rotvec(-ref.as_quat()), ref.as_rotvec(), atol=1e-12)  # either sign
    w = _rotvecs(300, seed=3)
    oracle = (ref.inv() * Rotation.from_rotvec(w)).magnitude()
    np.testing.assert_allclose(rotvec_geodesic_angle(v, w), oracle, atol=1e-7)
    np.testing.assert_allclose(unitquat_angle(ref.as_quat(), Rotation.from_rotvec(w).as_quat()), oracle, atol=1e-7)
    half = interpolate_rotmats(ref.as_matrix(), Rotation.from_rotvec(w).as_matrix(), 0.5)
    np.testing.assert_allclose(rotvec_geodesic_angle(rotmat_to_rotvec(half), v), oracle / 2, atol=1e-7)


@pytest.mark.parametrize("shape", [(), (7,), (2, 5), (3, 1, 4)])
def test_any_batch_shape_and_float64_out(shape):
    v = _rotvecs(int(np.prod(shape, dtype=int)), seed=4).reshape(shape + (3,)).astype(np.float32)
    R, q = rotvec_to_rotmat(v), rotvec_to_unitquat(v)
    assert R.shape == shape + (3, 3) and q.shape == shape + (4,) and R.dtype == q.dtype == np.float64
    assert rotmat_to_rotvec(R).shape == shape + (3,) and rotmat_to_unitquat(R).shape == shape + (4,)
    assert unitquat_to_rotvec(q).shape == shape + (3,) and rotvec_geodesic_angle(v, v).shape == shape
    assert right_jacobian_inv(v).shape == shape + (3, 3) and canonicalize_rotvecs(v).dtype == np.float64


def test_angles_at_zero_and_near_pi():
    axis = np.array([0.48, -0.6, 0.64])
    for ang in (0.0, 1e-9, 1e-7, 1e-5, np.pi - 0.05, np.pi - 1e-6, np.pi):
        v = axis * ang
        ref = Rotation.from_rotvec(v)
        np.testing.assert_allclose(rotvec_to_rotmat(v), ref.as_matrix(), atol=1e-12)
        _same_quat(rotvec_to_unitquat(v), ref.as_quat(), 1e-12)
        _same_quat(rotmat_to_unitquat(ref.as_matrix()), ref.as_quat(), 1e-9)
        back = rotmat_to_rotvec(ref.as_matrix())
        np.testing.assert_allclose(rotvec_to_rotmat(back), ref.as_matrix(), atol=1e-9)   # at pi: +-axis both fine
        assert np.linalg.norm(back) <= np.pi + 1e-12
    assert np.all(rotvec_to_unitquat(axis * np.pi)[..., 3] >= -1e-16)
    big = np.array([[0.0, 0.0, 3.5], [0.0, 7.0, 0.0], [4 * np.pi + 0.1, 0.0, 0.0]])
    canon = canonicalize_rotvecs(big)
    assert np.all(np.linalg.norm(canon, axis=-1) <= np.pi)
    np.testing.assert_allclose(rotvec_to_rotmat(canon), rotvec_to_rotmat(big), atol=1e-12)


def test_numpy_equals_the_torch_twin():
    import torch

    from body.lbs import rotvec_to_rotmat as rotvec_to_rotmat_torch

    v = np.concatenate([_rotvecs(200, seed=5), _rotvecs(20, 0.0, 1e-5, seed=6), np.zeros((1, 3))])
    np.testing.assert_allclose(rotvec_to_rotmat_torch(torch.tensor(v)).numpy(), rotvec_to_rotmat(v), atol=1e-12)
