"""One image encoder over several camera views (:mod:`teleskill.cameras.views`): shared weights, features joined.

The input is the views side by side, (B, 3, h, n * w); each (B, 3, h, w) view goes through the same encoder (in one
batch of B * n) and the n features are concatenated, view by view: (B, n * F). Sharing the weights keeps the
parameter count of one camera; keeping the features apart tells the prior which camera saw what (a spatial softmax
over the joined image would let a keypoint wander from one view into the other).
"""

from __future__ import annotations

from torch import Tensor, nn


class MultiViewEncoder(nn.Module):
    """``views`` side-by-side views through one ``encoder`` (anything with ``out_dim``); ``out_dim`` = views * F."""

    def __init__(self, encoder: nn.Module, views: int) -> None:
        super().__init__()
        if views < 2:
            raise ValueError(f"MultiViewEncoder needs at least 2 views, got {views}")
        self.encoder, self.views = encoder, int(views)
        self.out_dim = self.views * int(encoder.out_dim)

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        if w % self.views:
            raise ValueError(f"image width {w} px does not split into {self.views} views")
        v = w // self.views
        parts = x.view(b, c, h, self.views, v).permute(0, 3, 1, 2, 4).reshape(b * self.views, c, h, v)
        return self.encoder(parts).reshape(b, self.out_dim)  # (B * n, F) -> (B, n * F), view by view
