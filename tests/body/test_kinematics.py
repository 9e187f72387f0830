"""The numpy kinematics (body.kinematics) against the torch oracle (body.lbs / body.model): marker rig, joints,
normals; and the priors' JointModel, a thin view of it."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from body.kinematics import BodyShape, build_marker_rig, chain_transforms, vertex_normals
from body.model import BodyModel
from body.model import vertex_normals as vertex_normals_torch
from body.rotations import rotvec_to_rotmat
from body.testing import make_toy_smpl_arrays


@pytest.fixture(scope="module")
def toy():
    return make_toy_smpl_arrays(num_betas=4)


def _pose(model, T=6, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 0.5, (T, len(model.parents), 3)), rng.normal(0, 0.8, model.num_betas),
            rng.normal(0, 0.3, (T, 3)))


def _rig_vs_lbs(model, ids, **kw):
    """Max |numpy rig - body.lbs| (m) at vertices `ids`, and max |chain_transforms - lbs| over the joints."""
    poses, betas, trans = _pose(model)
    shape = BodyShape.from_model(model)
    rig = build_marker_rig(shape, betas, ids, shape.rest_vertices(betas, ids), **kw)
    x = rig.forward(rotvec_to_rotmat(poses), trans)
    _, pw = chain_transforms(rotvec_to_rotmat(poses), model.parents, shape.rest_joints(betas))
    with torch.no_grad():
        out = BodyModel(model, dtype=torch.float64)(torch.tensor(poses), torch.tensor(np.tile(betas, (len(poses), 1))),
                                                    torch.tensor(trans))
    return (np.abs(x - out.vertices.numpy()[:, ids]).max(),
            np.abs(pw + trans[:, None] - out.joints.numpy()).max())


def test_numpy_rig_equals_lbs_at_the_marker_vertices_on_the_toy_model(toy):
    ids = np.random.default_rng(1).choice(toy.num_vertices, 40, replace=False)
    rig_err, joint_err = _rig_vs_lbs(toy, ids)
    assert rig_err < 1e-10 and joint_err < 1e-10


def test_numpy_rig_on_the_default_model():
    """The default model has skinning weights under the rig's cutoff (dropped, the rest renormalised): the rig is
    within 0.1 mm of lbs; without the cutoff only the weight rows' own rounding (sum 1 +- 5e-8) remains."""
    from body.loaders import load_body_arrays

    model = load_body_arrays()
    ids = np.random.default_rng(2).choice(model.num_vertices, 60, replace=False)
    rig_err, joint_err = _rig_vs_lbs(model, ids)
    assert rig_err < 1e-4 and joint_err < 1e-10
    assert _rig_vs_lbs(model, ids, weight_cutoff=0.0)[0] < 1e-6


def test_vertex_normals_numpy_equals_torch(toy):
    shape = BodyShape.from_model(toy)
    betas = np.random.default_rng(3).normal(size=toy.num_betas)
    v = shape.rest_vertices(betas)
    n_np = vertex_normals(v, toy.faces)
    n_t = vertex_normals_torch(torch.tensor(v)[None], torch.as_tensor(np.asarray(toy.faces)))[0].numpy()
    np.testing.assert_allclose(n_np, n_t, atol=1e-12)
    np.testing.assert_array_equal(shape.vertex_normals(betas), n_np)


def test_height_equals_the_torch_model(toy):
    betas = np.random.default_rng(4).normal(size=toy.num_betas)
    want = float(BodyModel(toy, dtype=torch.float64).height(torch.tensor(betas)[None]).reshape(-1)[0])
    assert BodyShape.from_model(toy).height(betas) == pytest.approx(want, abs=1e-12)


def test_joint_model_is_lbs_without_root_orientation_and_pelvis_at_zero(toy):
    from priors.representations import JointModel

    poses, betas, _ = _pose(toy, seed=5)
    jm = JointModel(toy, betas)
    j = jm.joints(poses)
    p0 = poses.copy()
    p0[:, 0] = 0.0
    with torch.no_grad():
        out = BodyModel(toy, dtype=torch.float64)(torch.tensor(p0), torch.tensor(np.tile(betas, (len(p0), 1))))
    want = out.joints.numpy()[:, :24]
    np.testing.assert_allclose(j, want - want[:, :1], atol=1e-12)
    assert np.all(j[:, 0] == 0.0)
