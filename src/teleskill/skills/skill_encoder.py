"""Skill posterior q(z | a_t .. a_t+H-1): an LSTM over the action chunk, then two Linear layers."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class SkillEncoder(nn.Module):
    """Normalised actions (B, H, action_dim) [+ feature (B, F)] -> mu, log_std (B, nz).

    LSTM(``rnn_hidden``) over the H actions (the feature, when given, is appended to every step), last
    hidden state -> Linear ``rnn_hidden`` -> 128 -> LeakyReLU(0.2) -> Linear 128 -> 2 nz. ``log_std``
    is clamped to ``[log_std_min, log_std_max]``.
    """

    def __init__(
        self,
        action_dim: int,
        nz: int,
        rnn_hidden: int = 256,
        feature_dim: int = 0,
        log_std_min: float = -10.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        self.feature_dim = feature_dim
        self.lstm = nn.LSTM(action_dim + feature_dim, rnn_hidden, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(rnn_hidden, 128), nn.LeakyReLU(0.2), nn.Linear(128, 2 * nz)
        )
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max

    def forward(self, actions: Tensor, feat: Tensor | None = None) -> tuple[Tensor, Tensor]:
        x = actions
        if self.feature_dim:
            if feat is None:
                raise ValueError("this skill encoder is conditioned on the image feature: pass feat (B, F)")
            x = torch.cat([x, feat[:, None, :].expand(-1, x.shape[1], -1)], dim=-1)
        _, (h, _) = self.lstm(x)
        mu, log_std = self.head(h[-1]).chunk(2, dim=-1)
        return mu, log_std.clamp(self.log_std_min, self.log_std_max)
