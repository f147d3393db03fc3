"""A small convolutional image encoder for CPU-scale training (the default).

Four stride-2 3x3 convolutions (32, 64, 128, 128 channels) with GroupNorm and ReLU, global average
pooling and a Linear to ``feature_dim``. GroupNorm (not BatchNorm) keeps a sample's feature independent
of the rest of its batch, so data-parallel training matches single-process training.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class ConvEncoder(nn.Module):
    """(B, 3, h, w) normalised image -> (B, feature_dim) feature."""

    def __init__(self, feature_dim: int = 128, channels: tuple[int, ...] = (32, 64, 128, 128)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.GroupNorm(8, c), nn.ReLU(inplace=True)]
            c_in = c
        self.net = nn.Sequential(*layers)
        self.head = nn.Linear(c_in, feature_dim)
        self.out_dim = feature_dim

    def forward(self, x: Tensor) -> Tensor:
        return self.head(torch.flatten(nn.functional.adaptive_avg_pool2d(self.net(x), 1), 1))
