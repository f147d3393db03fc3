"""Resizing camera frames to the size a model or a recording wants (PIL, no torch)."""

from __future__ import annotations

import numpy as np


def resize_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize uint8 RGB frames (T, H, W, 3) to (T, h, w, 3) with bilinear filtering; ``size`` = (h, w) [px]."""
    from PIL import Image

    h, w = size
    if frames.shape[1:3] == (h, w):
        return np.ascontiguousarray(frames)
    out = np.empty((len(frames), h, w, 3), np.uint8)
    for i, f in enumerate(frames):
        out[i] = np.asarray(Image.fromarray(f).resize((w, h), Image.Resampling.BILINEAR))
    return out
