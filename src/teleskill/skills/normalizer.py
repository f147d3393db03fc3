"""State and action normalisation with statistics computed from the data (over real steps only).

Grip and mode-change action dims (7, 8) stay raw (mean 0, std 1): they are +-1 / 0 commands that the
decoder bounds with tanh. Dims with (near) zero variance get std 1, so they map to a constant 0.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from teleskill.spaces import ACTION_DIM, ACTION_SLICES, STATE_DIM

#: a standard deviation below this is treated as a constant dimension (std set to 1).
MIN_STD = 1e-8
RAW_ACTION_DIMS = (ACTION_SLICES["grip"].start, ACTION_SLICES["mode_change"].start)

ArrayLike = np.ndarray | Tensor


def _np(x: ArrayLike) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if isinstance(x, Tensor) else x, dtype=np.float64)


def _fix_std(std: ArrayLike) -> np.ndarray:
    std = _np(std).copy()
    std[~np.isfinite(std) | (std < MIN_STD)] = 1.0
    return std


class Normalizer(nn.Module):
    """Buffers ``state_mean/std`` (state_dim,) and ``action_mean/std`` (action_dim,).

    Every method takes numpy arrays or torch tensors of shape (..., dim) and returns the same kind.
    """

    def __init__(self, state_dim: int = STATE_DIM, action_dim: int = ACTION_DIM) -> None:
        super().__init__()
        self.register_buffer("state_mean", torch.zeros(state_dim))
        self.register_buffer("state_std", torch.ones(state_dim))
        self.register_buffer("action_mean", torch.zeros(action_dim))
        self.register_buffer("action_std", torch.ones(action_dim))

    def set_stats(
        self, state_mean: ArrayLike, state_std: ArrayLike, action_mean: ArrayLike, action_std: ArrayLike
    ) -> None:
        """Set the statistics (array-likes); raw action dims are forced to mean 0, std 1."""
        am = _np(action_mean).copy()
        asd = _fix_std(action_std)
        for d in RAW_ACTION_DIMS:
            if d < am.shape[0]:
                am[d], asd[d] = 0.0, 1.0
        for name, value in (
            ("state_mean", _np(state_mean)),
            ("state_std", _fix_std(state_std)),
            ("action_mean", am),
            ("action_std", asd),
        ):
            buf = getattr(self, name)
            if value.shape != tuple(buf.shape) or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite with shape {tuple(buf.shape)}, got {value}")
            buf.copy_(torch.as_tensor(value, dtype=buf.dtype))

    def stats(self) -> dict[str, list[float]]:
        """The statistics as plain lists (for JSON)."""
        return {k: getattr(self, k).tolist() for k in ("state_mean", "state_std", "action_mean", "action_std")}

    def _affine(self, x: ArrayLike, mean: Tensor, std: Tensor, inverse: bool) -> ArrayLike:
        if isinstance(x, Tensor):
            m, s = mean.to(x.device, x.dtype), std.to(x.device, x.dtype)
            return x * s + m if inverse else (x - m) / s
        m, s = mean.cpu().numpy(), std.cpu().numpy()
        x = np.asarray(x)
        out = x * s + m if inverse else (x - m) / s
        return out.astype(x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64, copy=False)

    def normalize_state(self, s: ArrayLike) -> ArrayLike:
        """(..., 16) raw state -> normalised."""
        return self._affine(s, self.state_mean, self.state_std, False)

    def normalize_actions(self, a: ArrayLike) -> ArrayLike:
        """(..., 9) raw actions -> normalised."""
        return self._affine(a, self.action_mean, self.action_std, False)

    def denormalize_actions(self, a: ArrayLike) -> ArrayLike:
        """(..., 9) normalised actions -> raw (the units of :mod:`teleskill.spaces`)."""
        return self._affine(a, self.action_mean, self.action_std, True)
