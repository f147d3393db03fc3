"""Random network distillation (RND) novelty of [image feature, state], trained post hoc on the demonstrations.

A fixed, randomly initialised *target* MLP maps the standardised input ``x = [feature, normalised state]``
to an embedding; a *predictor* MLP is trained to match it on the demonstrations' (image, state) pairs.
On states like the training data the predictor has learnt the target and the squared error is small;
on novel ones it is not (FIPER, FAIL-Detect). The feature is the *frozen* policy's image feature
(``HSN.encode_image``), so the policy's weights and ``skills/train.py`` are untouched.

Files beside the checkpoint: ``rnd.safetensors`` (both MLPs and the input statistics) and ``rnd.json``
(sizes, training facts and the sha256 of the policy weights it was trained for; loading refuses other
weights). ``teleskill novelty --policy CKPT --repo DIR`` trains and writes them.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from teleskill.config import Config, num

RND_WEIGHTS = "rnd.safetensors"
RND_META = "rnd.json"


def _mlp(d_in: int, hidden: int, d_out: int, layers: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    d = d_in
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.LeakyReLU(0.2)]
        d = hidden
    mods.append(nn.Linear(d, d_out))
    return nn.Sequential(*mods)


@dataclass
class RNDConfig(Config):
    """Sizes and training of the novelty model.

    Attributes:
        hidden: hidden width of both MLPs.
        embed_dim: output size of the target embedding.
        steps: predictor training steps (Adam).
        batch: samples per step.
        lr: learning rate.
        n_samples: (image, state) pairs drawn from the repository's human-controlled steps.
        seed: seed of the target's initialisation, the draw and the batches.
    """

    hidden: int = num(128, ge=1, le=65536)
    embed_dim: int = num(32, ge=1, le=65536)
    steps: int = num(1500, ge=1, le=10_000_000)
    batch: int = num(256, ge=1, le=1_000_000)
    lr: float = num(1e-3, gt=0.0, le=10.0)
    n_samples: int = num(4000, ge=1, le=10_000_000)
    seed: int = num(0, ge=0)


class RND(nn.Module):
    """Target and predictor MLPs over standardised inputs; :meth:`score` is the novelty per row.

    Args:
        in_dim: feature size F + state size.
        cfg: sizes.
    """

    def __init__(self, in_dim: int, cfg: RNDConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or RNDConfig()
        self.in_dim = int(in_dim)
        gen_state = torch.random.get_rng_state()
        torch.manual_seed(cfg.seed)
        self.target = _mlp(in_dim, cfg.hidden, cfg.embed_dim, 2)
        self.predictor = _mlp(in_dim, cfg.hidden, cfg.embed_dim, 3)
        torch.random.set_rng_state(gen_state)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.register_buffer("x_mean", torch.zeros(in_dim))
        self.register_buffer("x_std", torch.ones(in_dim))

    def inputs(self, feat: Tensor, state_norm: Tensor) -> Tensor:
        """Standardised ``[feature (B, F), normalised state (B, 16)]`` (B, in_dim)."""
        return (torch.cat([feat, state_norm], dim=-1) - self.x_mean) / self.x_std

    def score(self, feat: Tensor, state_norm: Tensor) -> Tensor:
        """Novelty per row: mean squared predictor error (B,)."""
        x = self.inputs(feat, state_norm)
        return ((self.predictor(x) - self.target(x)) ** 2).mean(-1)


def policy_inputs(model: Any, images: list[np.ndarray], states: np.ndarray, batch: int = 64,
                  prev_actions: np.ndarray | None = None) -> tuple[Tensor, Tensor]:
    """The frozen policy's image features (N, F) and prior state inputs (N, 16 [+ 9], ``HSN.prior_state``)
    of raw samples (``prev_actions`` (N, 9): the history of a prior with ``prior_history``)."""
    feats, sts = [], []
    model.eval()
    with torch.no_grad():
        for i in range(0, len(images), batch):
            imgs = torch.stack([torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1) for im in images[i : i + batch]])
            feats.append(model.encode_image(imgs))
            pa = None if prev_actions is None else torch.as_tensor(prev_actions[i : i + batch], dtype=torch.float32)
            sts.append(model.prior_state(torch.as_tensor(states[i : i + batch], dtype=torch.float32), pa))
    return torch.cat(feats), torch.cat(sts)


def fit_rnd(feat: Tensor, state_norm: Tensor, cfg: RNDConfig | None = None, progress: bool = False) -> tuple[RND, dict]:
    """Train an RND predictor on the given features and normalised states.

    Returns:
        The model (eval mode) and facts: ``loss_first``, ``loss_last`` (mean over the last 50 steps),
        ``n_samples``, ``wall_s``.
    """
    from tqdm import tqdm

    cfg = cfg or RNDConfig()
    t0 = time.perf_counter()
    x = torch.cat([feat, state_norm], dim=-1).float()
    rnd = RND(x.shape[1], cfg)
    rnd.x_mean.copy_(x.mean(0))
    rnd.x_std.copy_(x.std(0).clamp_min(1e-6))
    opt = torch.optim.Adam(rnd.predictor.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    losses: list[float] = []
    for _ in tqdm(range(cfg.steps), desc="rnd", unit="step", disable=not progress):
        idx = torch.randint(0, x.shape[0], (min(cfg.batch, x.shape[0]),), generator=gen)
        loss = rnd.score(feat[idx], state_norm[idx]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    rnd.eval()
    return rnd, {"loss_first": losses[0], "loss_last": float(np.mean(losses[-50:])), "n_samples": int(x.shape[0]),
                 "wall_s": time.perf_counter() - t0}


def save_rnd(ckpt_dir: str | Path, rnd: RND, cfg: RNDConfig, facts: dict, weights_sha256: str) -> Path:
    """Write ``rnd.safetensors`` and ``rnd.json`` beside the checkpoint; returns the JSON path."""
    from teleskill.inference.beside import save_beside

    return save_beside(ckpt_dir, RND_META, RND_WEIGHTS, rnd.state_dict(),
                       {"in_dim": rnd.in_dim, "config": asdict(cfg), "facts": facts, "policy_sha256": weights_sha256})


def load_rnd(ckpt_dir: str | Path, policy_sha256: str = "") -> RND | None:
    """The novelty model beside a checkpoint, or None when there is none.

    Raises:
        CheckpointError: the files are corrupt, or were trained for other policy weights.
    """
    def build(meta: dict, tensors: dict) -> RND:
        rnd = RND(int(meta["in_dim"]), RNDConfig(**meta["config"]))
        rnd.load_state_dict(tensors)
        return rnd.eval()

    from teleskill.inference.beside import load_beside

    return load_beside(ckpt_dir, RND_META, RND_WEIGHTS, build, policy_sha256, "novelty model")


def train_novelty(ckpt_dir: str | Path, repo_root: str | Path, cfg: RNDConfig | None = None, camera: str = "",
                  task: str | None = None, progress: bool = True) -> tuple[Path, dict]:
    """Draw demonstration frames (of the episodes the policy was trained on, where its checkpoint names them), train
    RND on the frozen policy's features and save it beside the checkpoint;
    the state kNN (:mod:`teleskill.inference.state_novelty`, measure ``state_knn``) is written beside it from the
    same repository (its facts under ``facts["state_knn"]``)."""
    from teleskill.inference.calibrate import sample_frames
    from teleskill.inference.state_novelty import fit_state_knn
    from teleskill.skills.checkpoint import load_checkpoint, trained_on

    cfg = cfg or RNDConfig()
    model, meta = load_checkpoint(ckpt_dir)
    images, states, prev = sample_frames(repo_root, cfg.n_samples, cfg.seed, camera, task, trained_on(meta))
    feat, st = policy_inputs(model, images, states, prev_actions=prev)
    rnd, facts = fit_rnd(feat, st, cfg, progress)
    _, facts["state_knn"] = fit_state_knn(ckpt_dir, repo_root, task=task)
    return save_rnd(ckpt_dir, rnd, cfg, facts, str(meta.get("sha256", ""))), facts
