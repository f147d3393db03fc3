"""Skill decoder p_d(a | z): an MLP from the skill embedding to an H x action_dim action chunk."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from teleskill.spaces import ACTION_SLICES


class SkillDecoder(nn.Module):
    """z (B, nz) [+ feature (B, F)] -> normalised actions (B, H, action_dim).

    ``layers`` hidden Linear(``hidden``) + LeakyReLU(0.2), then a Linear to H x action_dim. The grip and
    mode-change dims (raw, not normalised) are bounded to [-1, 1] by tanh.
    """

    def __init__(
        self, nz: int, horizon: int, action_dim: int, hidden: int = 256, layers: int = 3, feature_dim: int = 0
    ) -> None:
        super().__init__()
        self.horizon, self.action_dim, self.feature_dim = horizon, action_dim, feature_dim
        mods: list[nn.Module] = []
        d = nz + feature_dim
        for _ in range(layers):
            mods += [nn.Linear(d, hidden), nn.LeakyReLU(0.2)]
            d = hidden
        mods.append(nn.Linear(d, horizon * action_dim))
        self.net = nn.Sequential(*mods)
        bounded = torch.zeros(action_dim, dtype=torch.bool)
        bounded[ACTION_SLICES["grip"]] = True
        bounded[ACTION_SLICES["mode_change"]] = True
        self.register_buffer("bounded", bounded, persistent=False)

    def forward(self, z: Tensor, feat: Tensor | None = None) -> Tensor:
        x = z
        if self.feature_dim:
            if feat is None:
                raise ValueError("this decoder is closed-loop (decoder_closed_loop=True): pass feat (B, F)")
            x = torch.cat([z, feat], dim=-1)
        out = self.net(x).view(-1, self.horizon, self.action_dim)
        return torch.where(self.bounded, torch.tanh(out), out)
