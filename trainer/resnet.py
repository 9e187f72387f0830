"""ResNet encoders (He et al. 2016) in plain torch: 18/34 with BasicBlock, 50/101/152 with Bottleneck.

`width` is the stem's channel count (64 in the paper's ResNets); smaller widths make CPU-sized networks
with the same depth. `ResNet.forward` maps images (B, 3, H, W) to pooled features (B, out_channels).
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from trainer.errors import UserInputError

__all__ = ["BACKBONES", "BasicBlock", "Bottleneck", "ResNet", "make_resnet"]

_LAYERS = {18: ("basic", (2, 2, 2, 2)), 34: ("basic", (3, 4, 6, 3)), 50: ("bottleneck", (3, 4, 6, 3)),
           101: ("bottleneck", (3, 4, 23, 3)), 152: ("bottleneck", (3, 8, 36, 3))}
BACKBONES = tuple(f"resnet{d}" for d in _LAYERS)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.down = _shortcut(cin, planes, stride)

    def forward(self, x: Tensor) -> Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + (x if self.down is None else self.down(x)))


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1):
        super().__init__()
        out = planes * self.expansion
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)  # stride on the 3x3 (ResNet v1.5)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.down = _shortcut(cin, out, stride)

    def forward(self, x: Tensor) -> Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = torch.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return torch.relu(y + (x if self.down is None else self.down(x)))


def _shortcut(cin: int, cout: int, stride: int) -> nn.Module | None:
    if stride == 1 and cin == cout:
        return None
    return nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))


class ResNet(nn.Module):
    """depth in {18, 34, 50, 101, 152}; width: stem channels. Output: (B, out_channels) pooled features."""

    def __init__(self, depth: int = 18, width: int = 64):
        super().__init__()
        if depth not in _LAYERS:
            raise UserInputError(f"ResNet depth must be one of {sorted(_LAYERS)}, got {depth}")
        if width < 8:
            raise UserInputError(f"--width must be at least 8 channels, got {width}")
        kind, counts = _LAYERS[depth]
        block = BasicBlock if kind == "basic" else Bottleneck
        self.depth, self.width = depth, width
        self.stem = nn.Sequential(nn.Conv2d(3, width, 7, 2, 3, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True),
                                  nn.MaxPool2d(3, 2, 1))
        stages, cin = [], width
        for i, count in enumerate(counts):
            planes = width * 2 ** i
            blocks = []
            for b in range(count):
                blocks.append(block(cin, planes, stride=2 if (b == 0 and i > 0) else 1))
                cin = planes * block.expansion
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.Sequential(*stages)
        self.out_channels = cin
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        for m in self.modules():  # zero-init the last BN of each residual branch: blocks start as identities
            if isinstance(m, (BasicBlock, Bottleneck)):
                nn.init.zeros_((m.bn2 if isinstance(m, BasicBlock) else m.bn3).weight)

    def forward(self, x: Tensor) -> Tensor:
        return self.stages(self.stem(x)).mean(dim=(2, 3))


def make_resnet(name: str, width: int = 64) -> ResNet:
    """'resnet18' | 'resnet34' | 'resnet50' | 'resnet101' | 'resnet152' -> ResNet."""
    if name not in BACKBONES:
        raise UserInputError(f"--backbone must be one of {', '.join(BACKBONES)}, got {name!r}")
    return ResNet(int(name[len("resnet"):]), width)
