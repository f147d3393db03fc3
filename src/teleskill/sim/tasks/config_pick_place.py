"""The pick-and-place task's settings and their defaults (``SimConfig.pick_place``), beside
:mod:`.pick_place`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from teleskill.config import Config, check_pair, num
from teleskill.errors import ConfigError


@dataclass
class PickPlaceConfig(Config):
    """Pick-and-place task: toy fruits on the table and a basket (downward configuration).

    Attributes:
        fruit_x, fruit_y: ranges [m] of the fruit start positions (base frame).
        basket_x, basket_y: ranges [m] of the basket start position (base frame).
        min_separation_m: minimum distance between the two fruits' centres [m].
        target: the fruit to put into the basket: ``apple`` (default; the orange is a distractor),
            ``orange``, or ``random`` (drawn per episode; the camera cannot tell which, so a learned
            policy can then reach at most about half the successes).
        distractor_xy: where the other fruit starts, (x, y) [m]; empty = drawn like the target, at least
            ``min_separation_m`` away from it.
    """

    fruit_x: tuple[float, float] = num((0.25, 0.40), ge=-1.0, le=1.0)
    fruit_y: tuple[float, float] = num((-0.18, -0.02), ge=-1.0, le=1.0)
    basket_x: tuple[float, float] = num((0.28, 0.38), ge=-1.0, le=1.0)
    basket_y: tuple[float, float] = num((0.10, 0.15), ge=-1.0, le=1.0)
    min_separation_m: float = num(0.10, ge=0.0, le=1.0)
    target: Literal["apple", "orange", "random"] = "apple"
    distractor_xy: tuple[float, ...] = num((), ge=-1.0, le=1.0)

    def check(self) -> None:
        for name in ("fruit_x", "fruit_y", "basket_x", "basket_y"):
            check_pair(name, getattr(self, name))
        if len(self.distractor_xy) not in (0, 2):
            raise ConfigError(f"distractor_xy = {list(self.distractor_xy)}: must be [] or [x, y] [m]")
