"""Typed configuration of the simulated workcell (units: metres, radians, seconds, kilograms, newtons)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from teleskill.config import Config, num
from teleskill.errors import ConfigError


def _ordered(name: str, rng: tuple[float, ...]) -> None:
    if len(rng) != 2 or not rng[0] <= rng[1]:
        raise ConfigError(f"{name} = {list(rng)}: must be [lo, hi] with lo <= hi")


@dataclass
class ArmConfig(Config):
    """Joint servo of the simulated UR3.

    The servo law per joint is ``tau = kp (q_ref - q) + kv (qd_ref - qd) + gravity compensation``, with
    ``q_ref`` integrated from the commanded (acceleration-limited) joint velocity ``qd_ref``.

    Attributes:
        kp: position gain [N m / rad].
        kv: velocity gain [N m s / rad].
        armature: reflected rotor inertia per joint [kg m^2] (stabilises the stiff servo).
        max_tracking_error_rad: ``q_ref`` is kept within this distance of ``q`` [rad], so a blocked
            arm never winds up a huge force.
        command_timeout_s: a ``speed_j`` command older than this (simulation time) decays to zero [s].
    """

    kp: float = num(4000.0, ge=0.0, le=1e7)
    kv: float = num(150.0, ge=0.0, le=1e6)
    armature: float = num(0.2, ge=0.0, le=100.0)
    max_tracking_error_rad: float = num(0.05, gt=0.0, le=3.2)
    command_timeout_s: float = num(0.5, gt=0.0, le=60.0)


@dataclass
class GripperConfig(Config):
    """Two-finger parallel gripper with the Robotiq 2F-85 stroke.

    Attributes:
        stroke_m: full opening between the finger pads [m] (85 mm).
        force_n: maximum squeezing force per finger [N].
        speed_m_s: opening/closing speed of the pad gap [m/s] (2F-85: 20..150 mm/s).
        friction: sliding friction coefficient of the pads.
        pad_drop_m: the pad centres sit this far past the TCP along the approach axis [m]. 8 mm: with the TCP
            at Table I's downward z floor (40 mm + the operator's margin, ~49 mm) the pads span 25..57 mm and
            hold a resting apple (centre 34 mm) at its equator; with the TCP at the pad centre (0) the equator
            met the pads' lower edge and a grasp 1.5 cm high squeezed the apple out (0/8 vs 8/8 scripted).
    """

    stroke_m: float = num(0.085, gt=0.0, le=0.5)
    force_n: float = num(25.0, ge=0.0, le=1000.0)
    speed_m_s: float = num(0.15, gt=0.0, le=10.0)
    friction: float = num(1.5, ge=0.0, le=100.0)
    pad_drop_m: float = num(0.008, ge=-0.1, le=0.1)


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
            _ordered(name, getattr(self, name))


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
            _ordered(name, getattr(self, name))
        if len(self.distractor_xy) not in (0, 2):
            raise ConfigError(f"distractor_xy = {list(self.distractor_xy)}: must be [] or [x, y] [m]")


@dataclass
class DisturbanceConfig(Config):
    """A scripted "hand" that moves an object continuously during the episode (dynamic scenes).

    Attributes:
        enabled: whether the disturbance runs (``make_workcell(..., dynamic=True)`` turns it on).
        start_time_s: range [s] of the time the motion starts (uniform, seeded).
        distance_m: range [m] of the path length (uniform, seeded).
        speed_m_s: speed along the path [m/s] (with smooth start and stop).
        target: ``"target"`` moves the cup/basket, ``"object"`` moves the bottle/fruit.
    """

    enabled: bool = False
    start_time_s: tuple[float, float] = num((1.0, 4.0), ge=0.0, le=3600.0)
    distance_m: tuple[float, float] = num((0.04, 0.08), ge=0.0, le=1.0)
    speed_m_s: float = num(0.03, gt=0.0, le=10.0)
    target: Literal["target", "object"] = "target"

    def check(self) -> None:
        for name in ("start_time_s", "distance_m"):
            _ordered(name, getattr(self, name))


@dataclass
class SafetyConfig(Config):
    """Safety monitor thresholds.

    Attributes:
        joint_limit_margin_rad: a joint within this distance of its limit is a hit [rad].
        over_speed_factor: measured joint speed above this factor x the UR3 limit is an over-speed.
        estop_on_object_collision: whether an arm/palm contact with an object also stops the arm
            (it is always recorded as an ``object_collision`` event).
    """

    joint_limit_margin_rad: float = num(0.01, ge=0.0, le=1.0)
    over_speed_factor: float = num(1.2, gt=0.0, le=100.0)
    estop_on_object_collision: bool = False


@dataclass
class CameraConfig(Config):
    """Default render settings.

    Attributes:
        width, height: default image size [px].
        shadows: render shadows (slow on the CPU renderer; off by default).
        msaa_samples: multisample anti-aliasing samples (0 = off; 4 halves the CPU render rate).
        mesh_slices: tessellation of spheres, capsules and cylinders (MuJoCo ``numslices``).
    """

    width: int = num(128, ge=1, le=8192)
    height: int = num(128, ge=1, le=8192)
    shadows: bool = False
    msaa_samples: int = num(0, ge=0, le=64)
    mesh_slices: int = num(12, ge=3, le=256)


@dataclass
class SimConfig(Config):
    """Everything the simulated workcell needs; all fields have working defaults.

    Attributes:
        control_period_s: period of one :meth:`SimRobot.sync` [s] (30 Hz teleop loop).
        timestep_s: requested physics timestep [s]; the actual one is ``control_period_s / n`` with
            ``n = round(control_period_s / timestep_s)`` so one sync is exactly ``n`` substeps.
        solver: MuJoCo constraint solver (``"CG"`` keeps bead pouring faster than real time).
        solver_iterations: maximum solver iterations per physics step.
        solver_tolerance: solver convergence tolerance.
        tcp_offset_m: TCP distance along the flange z axis [m] (the pad centre of the gripper).
        joint_noise_deg: uniform noise added per joint to the mode's base pose at reset [deg].
    """

    control_period_s: float = num(1.0 / 30.0, gt=0.0, le=1.0)
    timestep_s: float = num(1.0 / 240.0, gt=0.0, le=1.0)
    solver: Literal["CG", "Newton", "PGS"] = "CG"
    solver_iterations: int = num(20, ge=1, le=10000)
    solver_tolerance: float = num(1e-5, ge=0.0, le=1.0)
    tcp_offset_m: float = num(0.127, ge=0.0, le=1.0)
    joint_noise_deg: float = num(5.0, ge=0.0, le=180.0)
    arm: ArmConfig = field(default_factory=ArmConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    pouring: PouringConfig = field(default_factory=PouringConfig)
    pick_place: PickPlaceConfig = field(default_factory=PickPlaceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


def sim_config(overrides: list[str] | tuple[str, ...] = ()) -> SimConfig | None:
    """A :class:`SimConfig` with dotted overrides (e.g. ``["pick_place.fruit_x=[0.3, 0.34]"]``), or None
    (the defaults) when there are none. For callers that still carry overrides as strings; the config
    tree itself holds a typed :class:`SimConfig` (``EvalConfig.sim``, ``CollectConfig.sim``, ...)."""
    if not overrides:
        return None
    from teleskill.config import apply_overrides

    return apply_overrides(SimConfig(), list(overrides))
