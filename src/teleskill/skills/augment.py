"""Training-time image augmentation: random crop (pad-and-crop or crop-and-resize), down-sizing
(low-resolution blur) and additive Gaussian noise, batched on the training device."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional as F

from teleskill.errors import ConfigError
from teleskill.skills.config import AugmentConfig

CROPS = ("shift", "resize", "none")


class Augmenter:
    """Random augmentation of a float image batch (B, 3, h, w) in [0, 1]; output has the same shape.

    Each sample gets its own random crop (an affine resampling with border padding), with probability
    ``lowres_prob`` a down-size by ``lowres_factor`` and back, and additive noise; output clamped to [0, 1].
    """

    def __init__(self, cfg: AugmentConfig) -> None:
        if cfg.crop not in CROPS:
            raise ConfigError(f"augment.crop={cfg.crop!r}: choose one of {CROPS}")
        if not 0.0 < cfg.crop_scale <= 1.0 or cfg.max_shift < 0 or cfg.noise_std < 0 or cfg.lowres_factor < 1:
            raise ConfigError(
                "augment: need 0 < crop_scale <= 1, max_shift >= 0, noise_std >= 0, lowres_factor >= 1"
            )
        self.cfg = cfg

    def __call__(self, img: Tensor, generator: torch.Generator | None = None) -> Tensor:
        cfg = self.cfg
        if not cfg.enabled:
            return img
        b, _, h, w = img.shape
        dev, dt = img.device, img.dtype

        def rand(*shape: int) -> Tensor:
            return torch.rand(shape, generator=generator, device=dev, dtype=dt)

        if cfg.crop != "none":
            theta = torch.zeros(b, 2, 3, device=dev, dtype=dt)
            if cfg.crop == "shift":
                scale = torch.ones(b, device=dev, dtype=dt)
                shift = (rand(b, 2) * 2 - 1) * 2 * cfg.max_shift
            else:
                scale = cfg.crop_scale + (1 - cfg.crop_scale) * rand(b)
                shift = (rand(b, 2) * 2 - 1) * (1 - scale)[:, None]
            theta[:, 0, 0] = scale
            theta[:, 1, 1] = scale
            theta[:, :, 2] = shift
            grid = F.affine_grid(theta, [b, 3, h, w], align_corners=False)
            img = F.grid_sample(img, grid, mode="bilinear", padding_mode="border", align_corners=False)
        if cfg.lowres_prob > 0 and cfg.lowres_factor > 1:
            small = F.interpolate(
                img, size=(max(1, h // cfg.lowres_factor), max(1, w // cfg.lowres_factor)),
                mode="bilinear", antialias=True, align_corners=False,
            )
            low = F.interpolate(small, size=(h, w), mode="bilinear", align_corners=False)
            pick = (rand(b) < cfg.lowres_prob)[:, None, None, None]
            img = torch.where(pick, low, img)
        if cfg.noise_std > 0:
            img = img + cfg.noise_std * torch.randn(img.shape, generator=generator, device=dev, dtype=dt)
        return img.clamp(0.0, 1.0)
