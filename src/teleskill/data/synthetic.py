"""Synthetic episodes for tests, benchmarks and demos (no simulator needed).

The motion is a smooth TCP sweep with a grasp in the middle; images are a coloured square that moves
with the TCP over a gradient, so compression and resizing behave like rendered frames.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from teleskill.data.schema import Step
from teleskill.spaces import mode_one_hot, null_action


def synthetic_image(t: int, height: int, width: int, noise: int = 0, rng: np.random.Generator | None = None) -> np.ndarray:
    """A uint8 (height, width, 3) RGB frame for step ``t``; ``noise`` adds uniform 0..noise sensor noise."""
    y, x = np.mgrid[0:height, 0:width]
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = (x * 255 // max(width - 1, 1)).astype(np.uint8)
    img[..., 1] = (y * 255 // max(height - 1, 1)).astype(np.uint8)
    img[..., 2] = 80
    s = max(height // 8, 1)
    cy = (height // 2 + int(height / 4 * np.sin(t / 10))) % (height - s)
    cx = (width // 2 + int(width / 4 * np.cos(t / 10))) % (width - s)
    img[cy:cy + s, cx:cx + s] = (230, 40, 40)
    if noise:
        rng = rng or np.random.default_rng(t)
        img = np.clip(img + rng.integers(0, noise + 1, img.shape), 0, 255).astype(np.uint8)
    return img


def synthetic_steps(
    n: int,
    cameras: tuple[str, ...] = ("rear",),
    height: int = 48,
    width: int = 64,
    hz: float = 30.0,
    actor: str = "operator",
    mode: str = "forward",
    t0: float = 1000.0,
    seed: int = 0,
) -> Iterator[Step]:
    """``n`` steps at ``hz`` (timestamps from ``t0`` [s]); the last is the null action with done=True."""
    rng = np.random.default_rng(seed)
    offset = rng.uniform(-0.02, 0.02, 3)
    for t in range(n):
        state = np.zeros(16)
        state[0:6] = 0.1 * np.sin(t / 20 + np.arange(6))
        state[6:9] = np.array([0.45, 0.0, 0.2]) + offset + 0.05 * np.array([np.sin(t / 15), np.cos(t / 15), 0])
        state[9:13] = (0.0, 0.0, 0.0, 1.0)
        state[13] = 1.0 if t < n // 2 else 0.0
        state[14:16] = mode_one_hot(mode)
        if t == n - 1:
            action = null_action()
            action[7] = 1.0
        else:
            action = np.zeros(9)
            action[0:3] = 0.05 * np.array([np.cos(t / 15), -np.sin(t / 15), 0.01 * t])
            action[3:7] = (0.0, 0.0, np.sin(0.01 * t), np.cos(0.01 * t))
            action[7] = -1.0 if t < n // 2 else 1.0
        yield Step(
            images={c: synthetic_image(t + 7 * i, height, width) for i, c in enumerate(cameras)},
            state=state,
            action=action,
            timestamp=t0 + t / hz,
            done=t == n - 1,
            actor=actor,
        )
