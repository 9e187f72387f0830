"""body.model: BodyModel properties, the vertex-subset path, normals, rest joints and height."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from body import BodyModel, BodyOutput, SMPL_JOINT_NAMES, SMPL_PARENTS
from body.testing import TOY_JOINTS, make_toy_smpl_arrays

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def arrays():
    return make_toy_smpl_arrays(num_betas=4)


def inputs(B, dtype, seed=1):
    g = torch.Generator().manual_seed(seed)
    return (0.6 * torch.randn(B, 24, 3, generator=g).to(dtype), torch.randn(B, 4, generator=g).to(dtype),
            torch.randn(B, 3, generator=g).to(dtype))


def test_identity_properties(arrays):
    m = BodyModel(arrays)
    assert m.joint_names == SMPL_JOINT_NAMES and m.parents == SMPL_PARENTS
    assert m.num_betas == 4 and m.num_joints == 24 and m.num_vertices == arrays.num_vertices
    assert m.model_id == "toy-smpl24" and m.digest == arrays.digest and m.arrays is arrays
    assert m.faces.dtype == torch.int64 and m.faces.shape == arrays.faces.shape
    assert m.dtype == torch.float32 and m.has_pose_blend_shapes
    assert not BodyModel(make_toy_smpl_arrays(with_posedirs=False)).has_pose_blend_shapes
    assert list(m.parameters()) == []
    out = m(*inputs(2, torch.float32))
    assert isinstance(out, BodyOutput) and out.vertices.shape == (2, arrays.num_vertices, 3)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_subset_matches_full_forward(arrays, dtype):
    m = BodyModel(arrays, dtype=dtype)
    rng = np.random.default_rng(3)
    ids = rng.choice(arrays.num_vertices, size=50, replace=False)
    sub = m.subset(ids)
    poses, betas, trans = inputs(8, dtype)
    full, part = m(poses, betas, trans), sub(poses, betas, trans)
    assert part.vertices.shape == (8, 50, 3)
    assert (full.vertices[:, ids] - part.vertices).abs().max() < 1e-6
    assert (full.joints - part.joints).abs().max() < 1e-6
    # gradients agree too (the fitter differentiates the subset)
    w = torch.randn(8, 50, 3, dtype=dtype)
    p1, p2 = poses.clone().requires_grad_(), poses.clone().requires_grad_()
    (g1,) = torch.autograd.grad((m(p1, betas, trans).vertices[:, ids] * w).sum(), p1)
    (g2,) = torch.autograd.grad((sub(p2, betas, trans).vertices * w).sum(), p2)
    assert (g1 - g2).abs().max() < (1e-4 if dtype == torch.float32 else 1e-10)


def test_subset_keeps_the_order_and_rejects_bad_ids(arrays):
    m = BodyModel(arrays, dtype=torch.float64)
    out = m.subset([600, 3, 3])(torch.zeros(1, 24, 3, dtype=torch.float64))
    torch.testing.assert_close(out.vertices[0], m.v_template[[600, 3, 3]])
    for bad in ([], [arrays.num_vertices], [-1]):
        with pytest.raises(ValueError):
            m.subset(bad)


def test_fewer_betas_mean_zeros_for_the_rest(arrays):
    m = BodyModel(arrays, dtype=torch.float64)
    poses, betas, trans = inputs(2, torch.float64)
    betas[:, 2:] = 0
    torch.testing.assert_close(m(poses, betas[:, :2], trans).vertices, m(poses, betas, trans).vertices)
    with pytest.raises(ValueError, match="betas"):
        m(poses, torch.zeros(2, 5, dtype=torch.float64))
    with pytest.raises(ValueError, match="poses"):
        m(torch.zeros(2, 23, 3, dtype=torch.float64))
    with pytest.raises(TypeError, match="float32"):
        m(poses.float())
    with pytest.raises(ValueError, match="trans"):
        m(poses, betas, torch.zeros(3, 3, dtype=torch.float64))


def test_rest_joints_and_height(arrays):
    m = BodyModel(arrays, dtype=torch.float64)
    np.testing.assert_allclose(m.rest_joints(torch.zeros(4, dtype=torch.float64)).numpy(), TOY_JOINTS, atol=1e-12)
    betas = torch.randn(3, 4, dtype=torch.float64)
    ref = torch.einsum("jv,bvk->bjk", m.J_regressor, m.shaped_vertices(betas))
    torch.testing.assert_close(m.rest_joints(betas), ref)
    h0 = float(m.height())
    assert 1.7 < h0 < 1.8
    taller = torch.zeros(4, dtype=torch.float64)
    taller[0] = 1.0                                          # toy beta 0 scales about the floor
    assert float(m.height(taller)) > h0 + 0.05
    assert m.height(betas).shape == (3,)


def test_vertex_normals_are_unit_outward_and_rotate_with_the_body(arrays):
    m = BodyModel(arrays, dtype=torch.float64)
    n = m.vertex_normals(m.v_template[None])[0]
    torch.testing.assert_close(n.norm(dim=-1), torch.ones(m.num_vertices, dtype=torch.float64))
    # outward: on each tube the normal points away from the bone's joint axis; check against body centre
    # for the torso rings, where 'away from the spine' is unambiguous
    torso = (arrays.weights[:, [3, 6, 9]].sum(1) > 0.9)
    radial = m.v_template[torso] - torch.as_tensor(np.c_[np.zeros(torso.sum()), arrays.v_template[torso, 1],
                                                              np.zeros(torso.sum())])
    assert ((n[torso] * radial).sum(-1) > 0).all()
    poses = torch.zeros(1, 24, 3, dtype=torch.float64)
    poses[0, 0] = torch.tensor([0.0, 1.2, 0.0])               # global yaw: normals rotate with the mesh
    out = m(poses)
    R = out.transforms[0, 0, :3, :3]
    torch.testing.assert_close(m.vertex_normals(out.vertices)[0], n @ R.T, atol=1e-12, rtol=0)


def test_to_dtype_moves_every_buffer(arrays):
    m = BodyModel(arrays).to(torch.float64)
    assert m.dtype == torch.float64 and m.joint_shapedirs.dtype == torch.float64 and m.faces.dtype == torch.int64
    out = m(*inputs(1, torch.float64))
    assert out.vertices.dtype == torch.float64


def test_default_model_subset_matches_full_forward():
    from body.loaders import DEFAULT_MODEL_PATH, load_body_model

    if not DEFAULT_MODEL_PATH.is_file():
        pytest.skip("built-in default body model not generated yet")
    m = load_body_model("default", dtype=torch.float32)
    ids = np.random.default_rng(0).choice(m.num_vertices, size=50, replace=False)
    g = torch.Generator().manual_seed(2)
    poses, betas = 0.5 * torch.randn(4, 24, 3, generator=g), torch.randn(4, m.num_betas, generator=g)
    trans = torch.randn(4, 3, generator=g)
    full, part = m(poses, betas, trans), m.subset(ids)(poses, betas, trans)
    assert (full.vertices[:, ids] - part.vertices).abs().max() < 1e-6
    assert 1.6 < float(m.height()) < 1.9


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_subset_with_normals_matches_the_full_mesh_normals(arrays, dtype):
    m = BodyModel(arrays, dtype=dtype)
    ids = [5, 300, 300, 671, 0, 150]                          # a duplicate on purpose
    sub = m.subset(ids, with_normals=True)
    assert sub.v_template.shape[0] < m.num_vertices // 4       # only the one-rings are evaluated
    poses, betas, trans = inputs(3, dtype)
    full, part = m(poses, betas, trans), sub(poses, betas, trans)
    assert part.vertices.shape == part.normals.shape == (3, 6, 3) and full.normals is None
    assert (full.vertices[:, ids] - part.vertices).abs().max() < 1e-6
    assert (m.vertex_normals(full.vertices)[:, ids] - part.normals).abs().max() < (1e-5 if dtype == torch.float32 else 1e-12)
    assert m.subset(ids)(poses, betas, trans).normals is None


def test_digest_is_one_cached_string_property_everywhere(arrays):
    """SMPLArrays, BodyModel and the priors' JointModel all spell the model identity `.digest` (a str)."""
    import dataclasses

    from priors.representations import JointModel
    from priors.space import _digest_of

    assert isinstance(arrays.digest, str) and len(arrays.digest) == 64
    assert arrays.digest is arrays.digest  # computed once
    other = dataclasses.replace(arrays, model_id="other-id", J_regressor=arrays.J_regressor * 1.0)
    assert other.digest == arrays.digest  # same arrays: same identity, not a stale cache of another object
    moved = dataclasses.replace(arrays, v_template=arrays.v_template + 0.001)
    assert moved.digest != arrays.digest
    m = BodyModel(arrays, dtype=torch.float64)
    assert m.digest == JointModel(arrays).digest == arrays.digest
    assert _digest_of(m) == _digest_of(arrays) == _digest_of(arrays.digest) == arrays.digest
