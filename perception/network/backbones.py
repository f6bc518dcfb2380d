"""Backbones written here from basic blocks / bottlenecks (no torchvision).

Each backbone is split as FCGN splits ResNet-50 (paper: layers 1-40 / 41-50):
  * ``features``: input (B, 3, S, S) -> shared feature map at stride 16 (``feature_channels``);
  * ``head``: ROI features (N, feature_channels, R, R) -> (N, ``head_channels``, R/2, R/2), the
    remaining stage (stride 2); the detector pools or flattens it.
"""

from __future__ import annotations

import torch
from torch import nn


def _conv_bn(cin: int, cout: int, k: int, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False),
                               nn.BatchNorm2d(cout)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convolutions with an identity/projection shortcut."""

    expansion = 1

    def __init__(self, cin: int, width: int, stride: int = 1) -> None:
        super().__init__()
        cout = width * self.expansion
        self.body = nn.Sequential(_conv_bn(cin, width, 3, stride),
                                  _conv_bn(width, cout, 3, relu=False))
        self.short = (nn.Identity() if stride == 1 and cin == cout
                      else _conv_bn(cin, cout, 1, stride, relu=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.short(x))


class Bottleneck(nn.Module):
    """ResNet bottleneck: 1x1 reduce, 3x3 (strided), 1x1 expand (x4), with shortcut."""

    expansion = 4

    def __init__(self, cin: int, width: int, stride: int = 1) -> None:
        super().__init__()
        cout = width * self.expansion
        self.body = nn.Sequential(_conv_bn(cin, width, 1), _conv_bn(width, width, 3, stride),
                                  _conv_bn(width, cout, 1, relu=False))
        self.short = (nn.Identity() if stride == 1 and cin == cout
                      else _conv_bn(cin, cout, 1, stride, relu=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.short(x))


def _stage(block: type, cin: int, width: int, blocks: int, stride: int) -> tuple[nn.Sequential,
                                                                                   int]:
    layers = []
    for i in range(blocks):
        layers.append(block(cin, width, stride if i == 0 else 1))
        cin = width * block.expansion
    return nn.Sequential(*layers), cin


class Backbone(nn.Module):
    """Generic ResNet-style backbone: stem (stride 4), stages at strides 4, 8, 16 | 32."""

    def __init__(self, block: type, widths: tuple[int, ...], blocks: tuple[int, ...],
                 stem: int = 64) -> None:
        super().__init__()
        self.stem = nn.Sequential(_conv_bn(3, stem, 7, 2), nn.MaxPool2d(3, 2, 1))
        stages, cin = [], stem
        for i, (width, n) in enumerate(zip(widths[:-1], blocks[:-1], strict=True)):
            stage, cin = _stage(block, cin, width, n, 1 if i == 0 else 2)
            stages.append(stage)
        self.body = nn.Sequential(*stages)
        self.feature_channels = cin
        self.top, self.head_channels = _stage(block, cin, widths[-1], blocks[-1], 2)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Shared feature map at stride 16."""
        return self.body(self.stem(x))

    def head(self, rois: torch.Tensor) -> torch.Tensor:
        """Per-ROI maps from the last stage (stride 2)."""
        return self.top(rois)


def resnet50() -> Backbone:
    """ResNet-50 (bottlenecks 3-4-6-3): 1024-channel features, 2048-channel head."""
    return Backbone(Bottleneck, (64, 128, 256, 512), (3, 4, 6, 3))


def resnet18() -> Backbone:
    """ResNet-18 (basic blocks 2-2-2-2): 256-channel features, 512-channel head."""
    return Backbone(BasicBlock, (64, 128, 256, 512), (2, 2, 2, 2))


def small() -> Backbone:
    """A narrow ResNet (basic blocks 1-1-2-1, widths 16..128) that trains on a 2-core CPU."""
    return Backbone(BasicBlock, (16, 32, 64, 128), (1, 1, 2, 1), stem=16)


BACKBONES = {"resnet50": resnet50, "resnet18": resnet18, "small": small}


def build_backbone(name: str) -> Backbone:
    """Backbone by name (``resnet50`` | ``resnet18`` | ``small``)."""
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; choose from {sorted(BACKBONES)}")
    return BACKBONES[name]()
