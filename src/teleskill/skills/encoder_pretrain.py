"""Keyframe pretraining of the image encoder: teach it *where the gripper will act next* before it is frozen.

A frozen, randomly initialised conv encoder (``encoder_frozen``: features computed once, training at thousands of
samples/s) located the green cup but hardly the pale pouring bottle: the 40-demonstration pouring policy flew to the
bottle's *usual* place and closed 3-4 cm off (docs/results.md). This stage trains the encoder, with a throw-away
linear head, to regress from each frame the TCP position [m, base frame] at the demonstration's next *keyframe*: the
next tick whose gripper command changes sign (a grasp or a release) or that changes configuration (``mode_change``).
Before a grasp that point is the object; before a release or a configuration change it is where the object goes.
The targets come from the demonstration's own recorded states and actions, so the same stage runs on real
teleoperation data (no simulator poses). Afterwards the encoder is frozen as before and its features are cached.

Pure NumPy for the targets (:func:`keyframe_targets`); :func:`pretrain_encoder` is the small training loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from teleskill.spaces import STATE_NAMES

#: state columns of the TCP position [m, base frame]
TCP_XYZ = slice(STATE_NAMES.index("x"), STATE_NAMES.index("z") + 1)
GRIP, MODE_CHANGE = 7, 8  # action columns: gripper command (> 0 closed), configuration change


def keyframe_steps(action: np.ndarray) -> np.ndarray:
    """Indices of the keyframes of one episode's (T, 9) actions: ticks whose gripper command changes sign
    (grasp or release) or that change configuration; the last tick is always one."""
    a = np.asarray(action, np.float64)
    if a.ndim != 2 or a.shape[0] == 0:
        raise ValueError(f"actions must be (T, 9) with T >= 1, got shape {a.shape}")
    closed = a[:, GRIP] > 0.0
    change = np.zeros(len(a), bool)
    change[1:] = closed[1:] != closed[:-1]
    change |= np.abs(a[:, MODE_CHANGE]) > 0.5
    change[-1] = True
    return np.flatnonzero(change)


def keyframe_targets(state: np.ndarray, action: np.ndarray, offset: bool = False) -> np.ndarray:
    """(T, 3) TCP position [m, base frame] at the next keyframe at or after each tick of one episode; with
    ``offset`` that position minus the tick's own TCP position (the displacement still to go, base frame [m]):
    what an eye-in-hand camera can see, where the absolute position also needs the arm's pose."""
    s = np.asarray(state, np.float64)
    if len(s) != len(action):
        raise ValueError(f"{len(s)} states but {len(action)} actions")
    keys = keyframe_steps(action)
    nxt = keys[np.searchsorted(keys, np.arange(len(s)), side="left")]
    target = s[nxt, TCP_XYZ] - (s[:, TCP_XYZ] if offset else 0.0)
    return target.astype(np.float32)


def episode_mode(state: np.ndarray) -> int:
    """The configuration mode an episode ends in (0 forward, 1 downward: the mode its task is done in), from its
    (T, 16) states."""
    from teleskill.spaces import STATE_SLICES

    s = np.asarray(state)
    if s.ndim != 2 or not len(s):
        raise ValueError(f"states must be (T, 16) with T >= 1, got shape {s.shape}")
    return int(np.argmax(s[-1, STATE_SLICES["mode"]]))


@dataclass
class PretrainReport:
    """What the keyframe pretraining reached.

    Attributes:
        steps: optimisation steps run.
        train_frames / val_frames: frames of the training / held-out episodes.
        val_error_m: mean Euclidean error of the predicted keyframe position on held-out frames [m]
            (None without held-out episodes).
        val_error_first_m: the same on each held-out episode's first frame only (before any motion) [m].
        baseline_error_m: the error of always predicting the training frames' mean target [m] (what an encoder
            that sees nothing reaches).
        wall_s: wall time [s].
    """

    steps: int
    train_frames: int
    val_frames: int
    val_error_m: float | None
    val_error_first_m: float | None
    baseline_error_m: float | None
    wall_s: float


def _shift(x: torch.Tensor, pad: int, gen: torch.Generator) -> torch.Tensor:
    """Random translation by up to ``pad`` pixels (replicate padding, then a random crop), one per batch."""
    if pad <= 0:
        return x
    h, w = x.shape[-2:]
    p = nn.functional.pad(x, (pad, pad, pad, pad), mode="replicate")
    dy, dx = (int(v) for v in torch.randint(0, 2 * pad + 1, (2,), generator=gen))
    return p[..., dy:dy + h, dx:dx + w]


def pretrain_encoder(model: nn.Module, images: Sequence[np.ndarray], targets: Sequence[np.ndarray],
                     is_val: Sequence[bool], steps: int, batch_size: int = 64, lr: float = 1e-3, shift_px: int = 3,
                     seed: int = 0, progress: bool = False, groups: Sequence[int] | None = None) -> PretrainReport:
    """Train ``model.image_encoder`` (and a throw-away Linear head) to regress keyframe positions.

    Args:
        model: an :class:`teleskill.skills.hsn.HSN` that sees images (its ``preprocess``, ``img_mean``/``img_std``,
            ``image_encoder`` and, for the held-out error, ``encode_image`` are used; nothing else changes).
        images: per episode, (T, H, W, 3) uint8 frames.
        targets: per episode, (T, 3) keyframe positions [m] (:func:`keyframe_targets`).
        is_val: per episode, whether it is held out (reported, never trained on).
        steps: optimisation steps.
        batch_size: frames per step.
        lr: RAdam learning rate.
        shift_px: random image translation during training [px] (0: none).
        seed: sampling and augmentation seed.
        progress: a progress bar.
        groups: per episode, a group label (e.g. :func:`episode_mode`); frames are then drawn so that every group
            gets the same share of each batch in expectation (a minority task is not drowned by the majority's
            frames). None: frames uniformly.
    """
    import time

    t0 = time.perf_counter()
    if not (len(images) == len(targets) == len(is_val)):
        raise ValueError("images, targets and is_val need one entry per episode")
    tr = [i for i, v in enumerate(is_val) if not v]
    va = [i for i, v in enumerate(is_val) if v]
    if not tr:
        raise ValueError("keyframe pretraining needs at least one training episode")
    x_tr = np.concatenate([images[i] for i in tr])
    y_tr = np.concatenate([targets[i] for i in tr]).astype(np.float32)
    mean, std = y_tr.mean(0), np.maximum(y_tr.std(0), 1e-3)
    enc = model.image_encoder
    device = model.img_mean.device
    head = nn.Linear(enc.out_dim, 3).to(device)
    params = [*enc.parameters(), *head.parameters()]
    was_grad = [p.requires_grad for p in enc.parameters()]
    for p in enc.parameters():
        p.requires_grad_(True)
    opt = torch.optim.RAdam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    y_t = torch.from_numpy((y_tr - mean) / std).to(device)
    x_t = torch.from_numpy(x_tr)
    probs = None
    if groups is not None:
        if len(groups) != len(images):
            raise ValueError("groups needs one entry per episode")
        g_tr = np.concatenate([np.full(len(images[i]), groups[i]) for i in tr])
        _, inv, counts = np.unique(g_tr, return_inverse=True, return_counts=True)
        probs = torch.from_numpy(1.0 / counts[inv])

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc="encoder keyframe pretraining", unit="step")
    enc.train()
    head.train()
    for _ in range(steps):
        idx = (torch.randint(0, len(x_t), (batch_size,), generator=gen) if probs is None
               else torch.multinomial(probs, batch_size, replacement=True, generator=gen))
        frames = x_t[idx]
        x = model.preprocess(frames.permute(0, 3, 1, 2).contiguous())
        x = _shift(x, shift_px, gen)
        loss = nn.functional.mse_loss(head(model.run_image_encoder((x - model.img_mean) / model.img_std)),
                                      y_t[idx.to(device)])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.3f}")
    if bar is not None:
        bar.close()
    enc.eval()
    for p, g in zip(enc.parameters(), was_grad, strict=True):
        p.requires_grad_(g)

    def error(eps: list[int], first_only: bool) -> float | None:
        if not eps:
            return None
        errs = []
        with torch.no_grad():
            for i in eps:
                frames = images[i][:1] if first_only else images[i]
                for j in range(0, len(frames), 256):
                    chw = torch.from_numpy(np.ascontiguousarray(frames[j:j + 256].transpose(0, 3, 1, 2)))
                    pred = head(model.encode_image(chw)).cpu().numpy()
                    true = targets[i][:1] if first_only else targets[i][j:j + 256]
                    errs.append(np.linalg.norm(pred * std + mean - true, axis=1))
        return float(np.concatenate(errs).mean())

    y_va = np.concatenate([targets[i] for i in va]) if va else np.zeros((0, 3), np.float32)
    baseline = float(np.linalg.norm(y_va - mean, axis=1).mean()) if va else None
    return PretrainReport(steps=steps, train_frames=len(x_tr), val_frames=len(y_va),
                          val_error_m=error(va, False), val_error_first_m=error(va, True),
                          baseline_error_m=baseline, wall_s=time.perf_counter() - t0)
