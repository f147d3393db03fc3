"""Held-out validation episodes (no torch needed)."""

from __future__ import annotations

import numpy as np

from teleskill.errors import DataError


def split_episodes(ids: list[int], val_fraction: float, seed: int = 0) -> tuple[list[int], list[int]]:
    """Split episode ids into (train, validation), at least one of each when there are two or more."""
    if not 0.0 <= val_fraction < 1.0:
        raise DataError(f"val_fraction must be in [0, 1), got {val_fraction}")
    ids = sorted(ids)
    order = np.random.default_rng(seed).permutation(len(ids))
    n_val = int(round(val_fraction * len(ids)))
    if val_fraction > 0 and len(ids) >= 2:
        n_val = min(max(n_val, 1), len(ids) - 1)
    val = sorted(ids[i] for i in order[:n_val])
    train = sorted(ids[i] for i in order[n_val:])
    return train, val
