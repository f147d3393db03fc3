"""Box constraint on the TCP position (the paper's delta function, eqs. 3-5)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from teleskill.constraints.limits import ModeLimits


def clip_scalar(x: float, lo: float, hi: float) -> float:
    """The paper's delta function ``max(min(x, hi), lo)``."""
    return max(min(x, hi), lo)


def clip_position(p: ArrayLike, limits: ModeLimits) -> tuple[np.ndarray, np.ndarray]:
    """Clip a TCP position to the mode's box.

    Args:
        p: TCP position [m] (3,), base frame.
        limits: the mode's limits.

    Returns:
        ``(p_clipped, clipped)``: the position inside the box [m] (3,) (each component exactly a bound
        when clipped, bit-identical otherwise) and a bool array (3,) telling which of x, y, z was clipped.
    """
    vals = np.asarray(p, dtype=float).tolist()
    out = np.empty(3)
    flags = np.zeros(3, dtype=bool)
    for i, (v, (lo, hi)) in enumerate(zip(vals, limits.box(), strict=True)):
        c = clip_scalar(v, lo, hi)
        out[i] = c
        flags[i] = c != v
    return out, flags
