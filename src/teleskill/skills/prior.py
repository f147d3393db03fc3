"""Skill prior p_a(z | o_t, s_t) with Monte-Carlo dropout.

Dropout masks are explicit tensors so that K MC passes can run as ONE batched forward, be reproduced
exactly (given masks), and be compared with K sequential passes. A mask holds 0 or 1 / (1 - p).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class SkillPrior(nn.Module):
    """[image feature (B, F), normalised state (B, S)] -> mu, log_std (B, nz).

    ``layers`` x (Linear(``hidden``) -> LeakyReLU(0.2) -> dropout(p)), then Linear -> 2 nz; ``log_std``
    clamped to ``[log_std_min, log_std_max]``.
    """

    def __init__(
        self,
        in_dim: int,
        nz: int,
        hidden: int = 256,
        layers: int = 3,
        dropout: float = 0.2,
        log_std_min: float = -10.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"prior dropout must be in [0, 1), got {dropout}")
        self.hidden = nn.ModuleList(nn.Linear(in_dim if i == 0 else hidden, hidden) for i in range(layers))
        self.out = nn.Linear(hidden, 2 * nz)
        self.p = dropout
        self.width = hidden
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def sample_masks(
        self, shape: tuple[int, ...], generator: torch.Generator | None = None, device: torch.device | None = None
    ) -> list[Tensor]:
        """One dropout mask per hidden layer, each of shape ``shape + (width,)``, values 0 or 1/(1-p)."""
        device = device or self.out.weight.device
        keep = 1.0 - self.p
        masks = []
        for _ in self.hidden:
            u = torch.rand((*shape, self.width), generator=generator, device=device)
            masks.append((u < keep).to(self.out.weight.dtype) / keep)
        return masks

    def forward(self, x: Tensor, masks: list[Tensor] | None = None) -> tuple[Tensor, Tensor]:
        """x (..., in_dim) -> mu, log_std (..., nz). ``masks`` (each (..., width)) are applied when given;
        otherwise dropout follows ``self.training``."""
        if masks is None and self.training and self.p > 0:
            masks = self.sample_masks(tuple(x.shape[:-1]), device=x.device)
        if masks is not None and len(masks) != len(self.hidden):
            raise ValueError(f"expected {len(self.hidden)} dropout masks, got {len(masks)}")
        h = x
        for i, layer in enumerate(self.hidden):
            h = nn.functional.leaky_relu(layer(h), 0.2)
            if masks is not None:
                h = h * masks[i]
        mu, log_std = self.out(h).chunk(2, dim=-1)
        return mu, log_std.clamp(self.log_std_min, self.log_std_max)
