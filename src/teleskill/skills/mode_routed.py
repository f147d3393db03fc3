"""One copy of a module per configuration mode: each row of a batch runs through its own mode's copy.

A multi-skill policy learns pouring (forward configuration) and pick-and-place (downward) side by side.
:class:`ModeRouted` gives each mode its own skill encoder and decoder (``model.skills_by_mode``), while the image
encoder, the mode head and everything around them stay shared, so the two tasks share no skill space. On the
multi-skill tuning seeds it did not help over a prior split per mode alone (docs/results.md, seventeenth session).
"""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor, nn


class ModeRouted(nn.Module):
    """``copies`` independently initialised modules from ``make``; :meth:`forward` routes row b to copy
    ``group[b]``. Every positional input is a batch (B, ...) or None; the output is a tensor or a tuple of
    tensors, each (B, ...), in the rows' order."""

    def __init__(self, make: Callable[[], nn.Module], copies: int) -> None:
        super().__init__()
        if copies < 2:
            raise ValueError(f"routing needs at least 2 copies, got {copies}")
        self.copies = nn.ModuleList(make() for _ in range(copies))

    def forward(self, *inputs: Tensor | None, group: Tensor | None = None) -> Tensor | tuple[Tensor, ...]:
        first = next(x for x in inputs if x is not None)
        b = first.shape[0]
        if group is None or tuple(group.shape) != (b,):
            raise ValueError(f"a mode-routed module needs group of shape ({b},) (each row's mode), got "
                             f"{None if group is None else tuple(group.shape)}")
        if b and (int(group.min()) < 0 or int(group.max()) >= len(self.copies)):
            raise ValueError(f"group values must lie in [0, {len(self.copies)}), got {group.unique().tolist()}")
        outs: list[Tensor] | None = None
        for g, module in enumerate(self.copies):
            rows = (group == g).nonzero(as_tuple=True)[0]
            if rows.numel() == 0 and (outs is not None or g < len(self.copies) - 1):
                continue  # no row of this mode (an empty batch still runs the last copy, for the shapes)
            y = module(*(None if x is None else x[rows] for x in inputs))
            ys = (y,) if isinstance(y, Tensor) else tuple(y)
            if outs is None:
                outs = [v.new_zeros((b, *v.shape[1:])) for v in ys]
            outs = [o.index_copy(0, rows, v) for o, v in zip(outs, ys, strict=True)]
        assert outs is not None
        return outs[0] if len(outs) == 1 else tuple(outs)
