"""body.lbs: properties of the skinning function against naive oracles, on the toy model."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from body.arrays import SMPL_PARENTS
from body.lbs import forward_kinematics, lbs, rotvec_to_rotmat
from body.model import BodyModel
from body.testing import make_toy_smpl_arrays

torch.set_num_threads(1)
DESCENDANTS = {j: {j} for j in range(24)}
for _j in range(23, 0, -1):                      # parents come before children: walk backwards
    DESCENDANTS[SMPL_PARENTS[_j]] |= DESCENDANTS[_j]


@pytest.fixture(scope="module")
def arrays():
    return make_toy_smpl_arrays(num_betas=4)


@pytest.fixture(scope="module")
def model64(arrays):
    return BodyModel(arrays, dtype=torch.float64)


def random_inputs(B, S=4, scale=0.5, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    poses = scale * torch.randn(B, 24, 3, generator=g, dtype=dtype)
    betas = torch.randn(B, S, generator=g, dtype=dtype)
    trans = torch.randn(B, 3, generator=g, dtype=dtype)
    return poses, betas, trans


def naive_lbs(arrays, poses, betas, trans):
    """Textbook SMPL in numpy, one joint and one vertex at a time, scipy rotations (the oracle)."""
    v_shaped = arrays.v_template + arrays.shapedirs @ betas
    J = arrays.J_regressor @ v_shaped
    R = Rotation.from_rotvec(poses).as_matrix()
    feats = np.concatenate([(R[j] - np.eye(3)).ravel() for j in range(1, 24)])
    v_posed = v_shaped + (arrays.posedirs @ feats if arrays.posedirs is not None else 0)
    G = [None] * 24
    for j in range(24):
        local = np.eye(4)
        local[:3, :3] = R[j]
        local[:3, 3] = J[j] - (J[SMPL_PARENTS[j]] if j else 0)
        G[j] = local if j == 0 else G[SMPL_PARENTS[j]] @ local
    out = np.zeros_like(v_posed)
    for v in range(len(v_posed)):
        T = sum(arrays.weights[v, j] * (G[j] @ np.block([[np.eye(3), -J[j][:, None]], [np.zeros((1, 3)), 1]]))
                for j in range(24))
        out[v] = (T @ np.append(v_posed[v], 1.0))[:3]
    joints = np.array([G[j][:3, 3] for j in range(24)])
    return out + trans, joints + trans


def test_rotvec_to_rotmat_matches_scipy_and_is_a_rotation():
    rv = torch.cat([torch.randn(200, 3, dtype=torch.float64) * 2.0,
                    torch.randn(50, 3, dtype=torch.float64) * 1e-3,   # around the Taylor switch
                    torch.randn(20, 3, dtype=torch.float64) * 1e-9,
                    torch.zeros(1, 3, dtype=torch.float64)])
    R = rotvec_to_rotmat(rv)
    ref = Rotation.from_rotvec(rv.numpy()).as_matrix()
    np.testing.assert_allclose(R.numpy(), ref, atol=1e-14)
    eye = torch.eye(3, dtype=torch.float64)
    torch.testing.assert_close(R @ R.transpose(-1, -2), eye.expand_as(R), atol=1e-13, rtol=0)
    R32 = rotvec_to_rotmat(rv.float())
    np.testing.assert_allclose(R32.numpy(), ref, atol=2e-6)
    assert rotvec_to_rotmat(torch.zeros(2, 5, 3)).shape == (2, 5, 3, 3)    # any leading batch shape


@pytest.mark.parametrize("scale", [1.0, 1e-3, 0.0])
def test_rotvec_to_rotmat_gradcheck_including_zero(scale):
    rv = (scale * torch.randn(6, 3, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(rotvec_to_rotmat, (rv,))
    rotvec_to_rotmat(rv).sum().backward()
    assert torch.isfinite(rv.grad).all()


def test_full_forward_matches_naive_oracle(arrays, model64):
    poses, betas, trans = random_inputs(2)
    out = model64(poses, betas, trans)
    for b in range(2):
        v, j = naive_lbs(arrays, poses[b].numpy(), betas[b].numpy(), trans[b].numpy())
        np.testing.assert_allclose(out.vertices[b].numpy(), v, atol=1e-12)
        np.testing.assert_allclose(out.joints[b].numpy(), j, atol=1e-12)
    # transforms: rotation block orthonormal, translation = the joints
    torch.testing.assert_close(out.transforms[..., :3, 3], out.joints)
    assert torch.equal(out.transforms[..., 3, :], torch.tensor([0, 0, 0, 1.0], dtype=torch.float64).expand(2, 24, 4))


def test_zero_pose_reproduces_the_shaped_template(arrays, model64):
    _, betas, trans = random_inputs(3)
    out = model64(torch.zeros(3, 24, 3, dtype=torch.float64), betas, trans)
    shaped = arrays.v_template + np.einsum("vks,bs->bvk", arrays.shapedirs, betas.numpy())
    np.testing.assert_allclose(out.vertices.numpy(), shaped + trans.numpy()[:, None], atol=1e-12)
    rest = np.einsum("jv,bvk->bjk", arrays.J_regressor, shaped)
    np.testing.assert_allclose(out.joints.numpy(), rest + trans.numpy()[:, None], atol=1e-12)
    np.testing.assert_allclose(model64(torch.zeros(1, 24, 3, dtype=torch.float64)).vertices[0].numpy(),
                               arrays.v_template, atol=1e-14)


@pytest.mark.parametrize("joint", [4, 9, 15, 16, 18, 20, 1])
def test_rotating_one_joint_moves_only_its_descendants(arrays, model64, joint):
    _, betas, _ = random_inputs(1)
    rest = model64(torch.zeros(1, 24, 3, dtype=torch.float64), betas)
    poses = torch.zeros(1, 24, 3, dtype=torch.float64)
    poses[0, joint] = torch.tensor([0.4, -0.7, 0.3])
    moved = model64(poses, betas)
    subtree = sorted(DESCENDANTS[joint])
    untouched = arrays.weights[:, subtree].sum(axis=1) == 0
    on_subtree = arrays.weights[:, subtree].sum(axis=1) > 0.5
    assert untouched.sum() > 100 and on_subtree.sum() > 0
    delta = (moved.vertices - rest.vertices)[0].norm(dim=-1).numpy()
    assert delta[untouched].max() < 1e-12
    assert delta[on_subtree].min() > 1e-4
    others = [j for j in range(24) if j not in subtree or j == joint]     # the joint itself stays put too
    jd = (moved.joints - rest.joints)[0].norm(dim=-1).numpy()
    assert jd[others].max() < 1e-12
    if len(subtree) > 1:
        assert jd[[j for j in subtree if j != joint]].min() > 1e-3


def test_gradients_match_finite_differences(arrays):
    # lbs on 6 vertex rows keeps gradcheck's Jacobian small; the function is the same for any rows.
    ids = [0, 40, 200, 333, 500, 671]
    t = {k: torch.as_tensor(getattr(arrays, k), dtype=torch.float64) for k in ("v_template", "shapedirs", "weights")}
    pd = torch.as_tensor(arrays.posedirs[ids])
    Jr = torch.as_tensor(arrays.J_regressor)
    jt, js = Jr @ t["v_template"], torch.einsum("jv,vks->jks", Jr, t["shapedirs"])
    poses, betas, trans = random_inputs(2, scale=0.4)
    poses[0, 3] = 0.0                                        # exercise the small-angle branch too

    def f(p, b, tr):
        out = lbs(p, b, tr, t["v_template"][ids], t["shapedirs"][ids], pd, jt, js, t["weights"][ids], SMPL_PARENTS)
        return out.vertices, out.joints[:, [0, 5, 20]]

    args = tuple(x.clone().requires_grad_() for x in (poses, betas, trans))
    assert torch.autograd.gradcheck(f, args)


def test_full_model_gradient_is_finite_and_matches_a_directional_difference(model64):
    poses, betas, trans = random_inputs(2)
    poses.requires_grad_()
    w = torch.randn(2, model64.num_vertices, 3, dtype=torch.float64)
    loss = (model64(poses, betas, trans).vertices * w).sum()
    (g,) = torch.autograd.grad(loss, poses)
    d = torch.randn_like(poses)
    eps = 1e-6
    with torch.no_grad():
        fd = ((model64(poses + eps * d, betas, trans).vertices * w).sum()
              - (model64(poses - eps * d, betas, trans).vertices * w).sum()) / (2 * eps)
    assert abs(float((g * d).sum()) - float(fd)) < 1e-6 * max(1.0, abs(float(fd)))


def test_batched_equals_looped(model64):
    poses, betas, trans = random_inputs(5)
    out = model64(poses, betas, trans)
    for b in range(5):
        one = model64(poses[b:b + 1], betas[b:b + 1], trans[b:b + 1])
        torch.testing.assert_close(out.vertices[b:b + 1], one.vertices, atol=1e-13, rtol=0)
        torch.testing.assert_close(out.joints[b:b + 1], one.joints, atol=1e-13, rtol=0)


def test_float32_agrees_with_float64(arrays, model64):
    m32 = BodyModel(arrays, dtype=torch.float32)
    poses, betas, trans = random_inputs(4)
    o64 = model64(poses, betas, trans)
    o32 = m32(poses.float(), betas.float(), trans.float())
    assert o32.vertices.dtype == torch.float32
    assert (o32.vertices.double() - o64.vertices).abs().max() < 2e-6
    assert (o32.joints.double() - o64.joints).abs().max() < 2e-6


def test_forward_kinematics_gives_world_rotations_and_positions(model64):
    poses, betas, _ = random_inputs(3)
    R = rotvec_to_rotmat(poses)
    rest = model64.rest_joints(betas)
    world_R, world_t = forward_kinematics(R, rest, SMPL_PARENTS)
    out = model64(poses, betas)
    torch.testing.assert_close(world_t, out.joints)
    torch.testing.assert_close(world_R, out.transforms[..., :3, :3])
    # world rotation of a child = parent's world rotation @ its local rotation
    torch.testing.assert_close(world_R[:, 18], world_R[:, 16] @ R[:, 18])


def test_device_agnostic_no_hard_coded_cpu(arrays):
    """On the 'meta' device every tensor must follow its inputs; a hard-coded CPU tensor would raise."""
    m = BodyModel(arrays, dtype=torch.float32, device="meta")
    out = m(torch.zeros(2, 24, 3, device="meta"), torch.zeros(2, 4, device="meta"), torch.zeros(2, 3, device="meta"))
    assert out.vertices.device.type == "meta" and out.vertices.shape == (2, arrays.num_vertices, 3)
    assert out.transforms.shape == (2, 24, 4, 4)
