"""The pouring task's settings and their defaults (``SimConfig.pouring``), beside :mod:`.pouring`."""

from __future__ import annotations

from dataclasses import dataclass

from teleskill.config import Config, check_pair, num


@dataclass
class PouringConfig(Config):
    """Pouring task: a bottle of beads on the table and a cup beside it (forward configuration).

    Attributes:
        n_beads: number of bead spheres in the bottle.
        bead_radius_m: bead radius [m].
        bead_mass_kg: mass of one bead [kg].
        success_fraction: fraction of the beads that must lie in the cup for success.
        spill_fraction: fraction of the beads on the table outside the cup that flags ``beads_spilled``.
        bottle_x, bottle_y: ranges [m] of the bottle start position (base frame).
        cup_x, cup_y: ranges [m] of the cup start position (base frame).
        settle_s: physics time run at reset so the beads come to rest [s].
    """

    n_beads: int = num(80, ge=0, le=2000)
    bead_radius_m: float = num(0.005, gt=0.0, le=0.05)
    bead_mass_kg: float = num(0.001, gt=0.0, le=1.0)
    success_fraction: float = num(0.8, ge=0.0, le=1.0)
    spill_fraction: float = num(0.1, ge=0.0, le=1.0)
    bottle_x: tuple[float, float] = num((0.45, 0.49), ge=-1.0, le=1.0)
    bottle_y: tuple[float, float] = num((-0.14, -0.08), ge=-1.0, le=1.0)
    cup_x: tuple[float, float] = num((0.45, 0.50), ge=-1.0, le=1.0)
    cup_y: tuple[float, float] = num((0.01, 0.05), ge=-1.0, le=1.0)
    settle_s: float = num(0.3, ge=0.0, le=60.0)

    def check(self) -> None:
        for name in ("bottle_x", "bottle_y", "cup_x", "cup_y"):
            check_pair(name, getattr(self, name))
