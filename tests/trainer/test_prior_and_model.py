"""Prior tables agree with EmbeddingSpace; decoded poses always lie in their sub-motion's span."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from trainer.errors import TrainerError
from trainer.prior import PriorTables
from trainer.training import TrainConfig, build_model


def _net(tables, body_model):
    return build_model(tables, body_model, TrainConfig(prior="p", data="d", out="o", width=8, hidden=32))


def test_tables_decode_like_the_space(space):
    t = PriorTables.from_space(space)
    assert t.classes == tuple(space.submotions) and t.digest == space.digest
    rng = np.random.default_rng(0)
    for i, m in enumerate(t.classes):
        k = space.num_components(m)
        alpha = rng.normal(size=(5, k))
        theta = alpha @ t.components[i, :k] + t.means[i]
        np.testing.assert_allclose(theta, space.decode(alpha, m), atol=1e-5)
        np.testing.assert_allclose(t.weights[i, :k], space.prior_weights(m), rtol=1e-6)


def test_general_mode_uses_the_general_space_for_every_class(space):
    t = PriorTables.from_space(space, "general")
    for i in range(len(t.classes)):
        np.testing.assert_allclose(t.means[i], space.mean("general"), atol=1e-6)


def test_general_mode_needs_a_general_space(space):
    class NoGeneral:
        name, version, digest, representation = "x", "1.0.0", "d", "smpl_body"
        submotions = spaces = ("a",)

    with pytest.raises(TrainerError, match="no 'general' space"):
        PriorTables.from_space(NoGeneral(), "general")


def test_predicted_poses_lie_inside_the_span(space, body_model):
    torch.manual_seed(0)
    t = PriorTables.from_space(space)
    net = _net(t, body_model)
    with torch.no_grad():  # large random head weights: predictions far from the mean
        net.pose_head.weight.normal_(0.0, 1.0)
        p = net(torch.randn(6, 3, 32, 32))
    m = p.submotion
    offset = p.theta - net.means[m]
    C = net.components[m]                                    # (B, K, D), orthonormal rows (padded with 0)
    projected = torch.einsum("bk,bkd->bd", torch.einsum("bd,bkd->bk", offset, C), C)
    assert offset.abs().max() > 0.1
    torch.testing.assert_close(projected, offset, atol=1e-5, rtol=0)
    # the decoded theta is the space's own decode of the predicted alpha
    for b in range(6):
        name = t.classes[int(m[b])]
        k = space.num_components(name)
        np.testing.assert_allclose(p.theta[b].numpy(), space.decode(p.alpha[b, :k].double().numpy(), name), atol=1e-4)
    assert p.joints2d.shape == (6, 25, 2) and p.poses.shape == (6, 24, 3)


def test_gradients_flow_through_decode_to_the_encoder(space, body_model):
    t = PriorTables.from_space(space)
    net = _net(t, body_model)
    p = net(torch.randn(2, 3, 32, 32), torch.tensor([0, 2]))
    p.joints2d.square().sum().backward()
    assert net.pose_head.weight.grad.abs().sum() > 0
    assert net.encoder.stem[0].weight.grad.abs().sum() > 0
