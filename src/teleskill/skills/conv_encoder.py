"""A small convolutional image encoder for CPU-scale training (the default).

3x3 convolutions with GroupNorm and ReLU (strides 2, 2, 1, 1 by default: a 64x64 image gives 16x16 maps),
then a pooling that keeps *where* things are:

* ``"spatial_softmax"`` (default): a softmax over each channel's map gives its expected image position
  (x, y) in [-1, 1] (learned keypoints, as in robomimic's visuomotor policies), concatenated with the
  channel's global average (what is there);
* ``"avg"``: global average pooling only (appearance, no position; kept for comparison).

A Linear maps the pooled vector to ``feature_dim``. GroupNorm (not BatchNorm) keeps a sample's feature
independent of the rest of its batch, so data-parallel training matches single-process training.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

POOLS = ("spatial_softmax", "avg")


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) maps -> (B, 2C) expected (x, y) per channel, coordinates in [-1, 1] (x right, y down)."""

    def __init__(self) -> None:
        super().__init__()
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        attn = torch.softmax(x.flatten(2) / self.log_temperature.exp(), dim=-1).view(b, c, h, w)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        ex = (attn.sum(2) * xs).sum(-1)
        ey = (attn.sum(3) * ys).sum(-1)
        return torch.cat([ex, ey], dim=1)


class ConvEncoder(nn.Module):
    """(B, 3, h, w) normalised image -> (B, feature_dim) feature."""

    def __init__(self, feature_dim: int = 128, channels: tuple[int, ...] = (32, 64, 64, 64),
                 strides: tuple[int, ...] = (2, 2, 1, 1), pool: str = "spatial_softmax") -> None:
        super().__init__()
        if pool not in POOLS:
            raise ValueError(f"unknown conv encoder pooling {pool!r}; use one of {POOLS}")
        if len(strides) != len(channels):
            raise ValueError(f"conv encoder: {len(channels)} channel sizes but {len(strides)} strides")
        layers: list[nn.Module] = []
        c_in = 3
        for c, s in zip(channels, strides, strict=True):
            layers += [nn.Conv2d(c_in, c, 3, stride=s, padding=1), nn.GroupNorm(8, c), nn.ReLU(inplace=True)]
            c_in = c
        self.net = nn.Sequential(*layers)
        self.pool = pool
        self.keypoints = SpatialSoftmax() if pool == "spatial_softmax" else None
        pooled = 3 * c_in if pool == "spatial_softmax" else c_in
        self.head = nn.Linear(pooled, feature_dim)
        self.out_dim = feature_dim

    def forward(self, x: Tensor) -> Tensor:
        maps = self.net(x)
        avg = torch.flatten(nn.functional.adaptive_avg_pool2d(maps, 1), 1)
        if self.keypoints is None:
            return self.head(avg)
        return self.head(torch.cat([self.keypoints(maps), avg], dim=1))
