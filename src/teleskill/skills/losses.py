"""Per-sample loss terms of the HSN (SPiRL objective), each of shape (B,).

Per-sample terms are averaged with the sample weights as ``mean_i(w_i * l_i)`` (not a weight-normalised
mean), so a batch split over data-parallel ranks gives exactly the mean of the ranks' losses.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

LOG_2PI = math.log(2 * math.pi)


def masked_recon(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean squared error over real steps: pred/target (B, H, D), mask (B, H) 1 = real -> (B,)."""
    err = ((pred - target) ** 2).mean(dim=-1) * mask
    return err.sum(dim=-1) / mask.sum(dim=-1).clamp_min(1.0)


def kl_standard_normal(mu: Tensor, log_std: Tensor) -> Tensor:
    """KL(N(mu, diag exp(2 log_std)) || N(0, I)), summed over the last dim -> (B,)."""
    return 0.5 * (mu**2 + torch.exp(2 * log_std) - 1.0 - 2 * log_std).sum(dim=-1)


def kl_gaussians(mu_q: Tensor, log_std_q: Tensor, mu_p: Tensor, log_std_p: Tensor) -> Tensor:
    """KL(q || p) of diagonal Gaussians, summed over the last dim -> (B,)."""
    var_q, var_p = torch.exp(2 * log_std_q), torch.exp(2 * log_std_p)
    return (log_std_p - log_std_q + (var_q + (mu_q - mu_p) ** 2) / (2 * var_p) - 0.5).sum(dim=-1)


def gaussian_nll(z: Tensor, mu: Tensor, log_std: Tensor) -> Tensor:
    """-log N(z; mu, diag exp(2 log_std)), summed over the last dim -> (B,)."""
    return (0.5 * ((z - mu) * torch.exp(-log_std)) ** 2 + log_std + 0.5 * LOG_2PI).sum(dim=-1)


def weighted_mean(per_sample: Tensor, weight: Tensor) -> Tensor:
    """``mean_i(w_i * l_i)`` of (B,) terms -> scalar."""
    return (per_sample * weight).mean()
