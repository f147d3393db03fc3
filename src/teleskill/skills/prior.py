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


class PriorEnsemble(nn.Module):
    """``heads`` independently initialised :class:`SkillPrior` members on the same input.

    Training sees every member (:meth:`forward` gives (M, ..., nz)), each fitted to the posterior on its own.
    K Monte-Carlo passes (:meth:`forward` with ``masks``, inputs (K, B, in_dim)) are shared out round-robin, pass k
    to member k mod M, so one batched call returns (K, B, nz) as a single prior does: the passes then spread by
    dropout *and* by how far the members disagree (the epistemic part), and their mean is the ensemble's mean.
    A single prior trained twice on the same data lands on different closed-loop success (docs/results.md);
    averaging members is the usual cure for that seed variance (deep ensembles).

    With ``groups`` = G > 1 the members split into G contiguous groups of M / G, and every sample runs (and trains)
    only the members of its own group, given per sample as ``group`` (for example its configuration mode): one
    ensemble per group, each fitted to that group's samples alone.
    """

    def __init__(self, heads: int, *args, groups: int = 1, **kwargs) -> None:
        super().__init__()
        if heads < 2:
            raise ValueError(f"an ensemble needs at least 2 heads, got {heads}")
        if groups < 1 or heads % groups:
            raise ValueError(f"{heads} heads do not split into {groups} equal groups")
        self.members = nn.ModuleList(SkillPrior(*args, **kwargs) for _ in range(heads))
        self.p, self.width = self.members[0].p, self.members[0].width
        self.groups = groups

    @property
    def heads(self) -> int:
        return len(self.members)

    def sample_masks(
        self, shape: tuple[int, ...], generator: torch.Generator | None = None, device: torch.device | None = None
    ) -> list[Tensor]:
        """As :meth:`SkillPrior.sample_masks` (members share the layer widths)."""
        return self.members[0].sample_masks(shape, generator=generator, device=device)

    def forward(self, x: Tensor, masks: list[Tensor] | None = None,
                group: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Without ``masks``: every member on ``x`` (..., in_dim) -> mu, log_std (M, ..., nz) (dropout follows
        ``self.training``). With ``masks`` (each (K, ..., width)) and ``x`` (K, ..., in_dim): pass k through member
        k mod M -> (K, ..., nz). With groups, ``group`` (long, ``x.shape[:-1]``, values in [0, G)) is required and
        each sample sees only its group's M / G members: (M / G, ..., nz) without masks, pass k through the
        group's member k mod (M / G) with them."""
        if self.groups == 1:
            return self._forward(self.members, x, masks)
        if group is None or tuple(group.shape) != tuple(x.shape[:-1]):
            raise ValueError(f"a grouped ensemble needs group of shape {tuple(x.shape[:-1])}, got "
                             f"{None if group is None else tuple(group.shape)}")
        if group.numel() and (int(group.min()) < 0 or int(group.max()) >= self.groups):
            raise ValueError(f"group values must lie in [0, {self.groups}), got {group.unique().tolist()}")
        size = self.heads // self.groups
        outs = [self._forward(self.members[g * size:(g + 1) * size], x, masks) for g in range(self.groups)]
        pick = group.unsqueeze(-1) if masks is not None else group.unsqueeze(0).unsqueeze(-1)
        mu, log_std = outs[0]
        for g in range(1, self.groups):
            mu = torch.where(pick == g, outs[g][0], mu)
            log_std = torch.where(pick == g, outs[g][1], log_std)
        return mu, log_std

    @staticmethod
    def _forward(members: nn.ModuleList, x: Tensor, masks: list[Tensor] | None) -> tuple[Tensor, Tensor]:
        """:meth:`forward` of the ungrouped ensemble ``members``."""
        if masks is None:
            outs = [m(x) for m in members]
            return torch.stack([o[0] for o in outs]), torch.stack([o[1] for o in outs])
        k, heads = x.shape[0], len(members)
        mu = x.new_empty((*x.shape[:-1], members[0].out.out_features // 2))
        log_std = torch.empty_like(mu)
        for i, member in enumerate(members[:k]):  # K < M passes: the first K members
            idx = torch.arange(i, k, heads, device=x.device)
            mu[idx], log_std[idx] = member(x[idx], [m[idx] for m in masks])
        return mu, log_std
