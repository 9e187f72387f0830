"""EmbeddingSpace: encode/decode inverses on the span, numpy and torch (autograd, dtypes), sampling, compatibility."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from priors.errors import IncompatibleBodyModelError, PriorError
from priors.space import EmbeddingSpace


@pytest.fixture(scope="module")
def space(built):
    return EmbeddingSpace(built.artifact)


def test_encode_decode_are_inverse_on_the_span(space):
    rng = np.random.default_rng(0)
    for m in space.spaces:
        alpha = rng.normal(size=(5, 7, space.num_components(m))) * np.sqrt(space.eigenvalues(m))
        theta = space.decode(alpha, m)
        assert theta.shape == (5, 7, 69)
        np.testing.assert_allclose(space.encode(theta, m), alpha, atol=1e-10)
        np.testing.assert_allclose(space.decode(space.encode(theta, m), m), theta, atol=1e-10)
    assert space.submotions == ("take-off", "somersault", "twist", "entry") and space.spaces[-1] == "general"


def test_full_and_jointwise_poses_encode_alike(space, sequences):
    p = sequences[0].poses[:10]
    a = space.encode(p, "twist")
    np.testing.assert_allclose(space.encode(p[:, 1:], "twist"), a)
    np.testing.assert_allclose(space.encode(p[:, 1:].reshape(10, 69), "twist"), a)
    with pytest.raises(PriorError, match="does not hold 69-D"):
        space.encode(np.zeros((3, 10)), "twist")


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_torch_matches_numpy_and_keeps_autograd(space, dtype):
    K = space.num_components("somersault")
    alpha = torch.randn(4, K, dtype=dtype, requires_grad=True)
    theta = space.decode(alpha, "somersault")
    assert theta.dtype == dtype and theta.device == alpha.device
    np.testing.assert_allclose(theta.detach().numpy(), space.decode(alpha.detach().numpy(), "somersault"),
                               atol=1e-5 if dtype == torch.float32 else 1e-12)
    (theta ** 2).sum().backward()
    expected = 2 * theta.detach() @ torch.as_tensor(space.components("somersault").T, dtype=dtype)
    torch.testing.assert_close(alpha.grad, expected)
    back = space.encode(theta, "somersault")
    torch.testing.assert_close(back, alpha.detach(), atol=1e-4 if dtype == torch.float32 else 1e-10, rtol=0)
    assert back.requires_grad


def test_decode_gradcheck(space):
    alpha = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: space.decode(a, "entry"), (alpha,))
    theta = space.decode(alpha, "entry").detach().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: space.encode(t, "entry"), (theta,))


def test_sample_and_weights(space):
    s = space.sample("twist", 4000, seed=0)
    assert s.shape == (4000, 69)
    np.testing.assert_allclose(s.mean(0), space.mean("twist"), atol=0.05)
    a = space.encode(s, "twist")
    np.testing.assert_allclose(a.var(0), space.eigenvalues("twist"), rtol=0.1)
    np.testing.assert_array_equal(space.sample("twist", 3, seed=5), space.sample("twist", 3, seed=5))
    w = space.prior_weights("general")
    assert w.shape == (space.num_components("general"),) and np.all(np.diff(w) >= 0)


def test_check_compatible(built, toy_body, tmp_path):
    space = EmbeddingSpace(built.artifact)
    space.check_compatible(toy_body, representation="smpl_body")
    space.check_compatible(toy_body.digest)
    other = dataclasses.replace(toy_body, v_template=toy_body.v_template * 1.01)
    with pytest.raises(IncompatibleBodyModelError, match="was built for body model"):
        space.check_compatible(other)
    with pytest.raises(IncompatibleBodyModelError, match="smpl_body space, not joints3d"):
        space.check_compatible(toy_body, representation="joints3d")
