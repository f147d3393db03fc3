"""A small stand-in for ``teleskill.skills.hsn.HSN`` with the same interface (tests only)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class StubConfig:
    horizon: int = 4
    nz: int = 6
    state_dim: int = 16
    action_dim: int = 9
    image_size: tuple[int, int] = (16, 16)
    feature_dim: int = 8
    prior_hidden: int = 32
    prior_layers: int = 2
    prior_dropout: float = 0.2
    decoder_closed_loop: bool = False
    log_std_min: float = -10.0
    log_std_max: float = 2.0


class StubNormalizer:
    def __init__(self) -> None:
        self.action_mean = torch.zeros(9)
        self.action_std = torch.ones(9)
        self.action_std[:3] = 0.05  # dpos [m/s]

    def normalize_state(self, s: torch.Tensor) -> torch.Tensor:
        return s

    def denormalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        return a * self.action_std + self.action_mean


class StubHSN(nn.Module):
    def __init__(self, cfg: StubConfig | None = None, seed: int = 0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.cfg = cfg or StubConfig()
        c = self.cfg
        self.enc = nn.Sequential(nn.Conv2d(3, 4, 3, stride=2), nn.ReLU(), nn.AdaptiveAvgPool2d(2), nn.Flatten(),
                                 nn.Linear(16, c.feature_dim))
        dims = [c.feature_dim + c.state_dim] + [c.prior_hidden] * c.prior_layers
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True))
        self.head = nn.Linear(c.prior_hidden, 2 * c.nz)
        self.dec = nn.Linear(c.nz, c.horizon * c.action_dim)
        self.normalizer = StubNormalizer()

    def encode_image(self, image: torch.Tensor) -> torch.Tensor:
        x = image.float() / 255.0 if image.dtype == torch.uint8 else image
        return self.enc(x)

    def sample_dropout_masks(self, k: int, b: int, generator: torch.Generator | None = None) -> list[torch.Tensor]:
        p = self.cfg.prior_dropout
        return [(torch.rand(k, b, self.cfg.prior_hidden, generator=generator) >= p).float() / (1 - p)
                for _ in self.hidden]

    def _prior_from(self, h: torch.Tensor, masks: list[torch.Tensor] | None) -> tuple[torch.Tensor, torch.Tensor]:
        for i, lin in enumerate(self.hidden):
            h = nn.functional.leaky_relu(lin(h), 0.2)
            if masks is not None:
                h = h * masks[i]
        mu, log_std = self.head(h).chunk(2, dim=-1)
        return mu, log_std.clamp(self.cfg.log_std_min, self.cfg.log_std_max)

    def prior(self, feat: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        masks = self.sample_dropout_masks(1, feat.shape[0]) if self.training else None
        mu, ls = self._prior_from(torch.cat([feat, state], -1)[None], masks)
        return mu[0], ls[0]

    def prior_mc(self, feat, state, k, masks=None, generator=None):
        b = feat.shape[0]
        if masks is None:
            masks = self.sample_dropout_masks(k, b, generator)
        x = torch.cat([feat, state], -1)[None].expand(k, b, -1)
        return self._prior_from(x, masks)

    def decode(self, z: torch.Tensor, feat: torch.Tensor | None = None) -> torch.Tensor:
        out = self.dec(z).view(z.shape[0], self.cfg.horizon, self.cfg.action_dim)
        return torch.cat([out[..., :7], torch.tanh(out[..., 7:])], -1)
