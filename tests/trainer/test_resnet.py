"""ResNet encoders: output shapes for every depth; parameter counts equal torchvision's (fc excluded)."""
from __future__ import annotations

import pytest
import torch

from core.errors import UserInputError
from trainer.resnet import ResNet, make_resnet

# torchvision parameter counts minus their 1000-class fc layer (weights + biases).
TORCHVISION = {18: 11_689_512 - 513_000, 50: 25_557_032 - 2_049_000, 101: 44_549_160 - 2_049_000,
               152: 60_192_808 - 2_049_000}


@pytest.mark.parametrize("depth", [18, 50, 101, 152])
def test_parameter_counts_match_torchvision(depth):
    with torch.device("meta"):  # shapes only: no memory, no init cost
        net = ResNet(depth)
    assert sum(p.numel() for p in net.parameters()) == TORCHVISION[depth]
    assert net.out_channels == (512 if depth == 18 else 2048)


@pytest.mark.parametrize("name,channels", [("resnet18", 64), ("resnet34", 64), ("resnet50", 256),
                                           ("resnet101", 256), ("resnet152", 256)])
def test_forward_shapes_at_small_width(name, channels):
    net = make_resnet(name, width=8).eval()
    with torch.no_grad():
        y = net(torch.randn(2, 3, 32, 32))
    assert y.shape == (2, channels) and net.out_channels == channels
    assert torch.isfinite(y).all()


def test_unknown_backbone_is_a_user_error():
    with pytest.raises(UserInputError, match="resnet18"):
        make_resnet("resnet19")
