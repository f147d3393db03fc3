"""Typed configuration of the simulated workcell (units: metres, radians, seconds, kilograms, newtons)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ArmConfig:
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

    kp: float = 4000.0
    kv: float = 150.0
    armature: float = 0.2
    max_tracking_error_rad: float = 0.05
    command_timeout_s: float = 0.5


@dataclass
class GripperConfig:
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

    stroke_m: float = 0.085
    force_n: float = 25.0
    speed_m_s: float = 0.15
    friction: float = 1.5
    pad_drop_m: float = 0.008


@dataclass
class PouringConfig:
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

    n_beads: int = 80
    bead_radius_m: float = 0.005
    bead_mass_kg: float = 0.001
    success_fraction: float = 0.8
    spill_fraction: float = 0.1
    bottle_x: tuple[float, float] = (0.45, 0.49)
    bottle_y: tuple[float, float] = (-0.14, -0.08)
    cup_x: tuple[float, float] = (0.45, 0.50)
    cup_y: tuple[float, float] = (0.01, 0.05)
    settle_s: float = 0.3


@dataclass
class PickPlaceConfig:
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

    fruit_x: tuple[float, float] = (0.25, 0.40)
    fruit_y: tuple[float, float] = (-0.18, -0.02)
    basket_x: tuple[float, float] = (0.28, 0.38)
    basket_y: tuple[float, float] = (0.10, 0.15)
    min_separation_m: float = 0.10
    target: str = "apple"
    distractor_xy: tuple[float, ...] = ()


@dataclass
class DisturbanceConfig:
    """A scripted "hand" that moves an object continuously during the episode (dynamic scenes).

    Attributes:
        enabled: whether the disturbance runs (``make_workcell(..., dynamic=True)`` turns it on).
        start_time_s: range [s] of the time the motion starts (uniform, seeded).
        distance_m: range [m] of the path length (uniform, seeded).
        speed_m_s: speed along the path [m/s] (with smooth start and stop).
        target: ``"target"`` moves the cup/basket, ``"object"`` moves the bottle/fruit.
    """

    enabled: bool = False
    start_time_s: tuple[float, float] = (1.0, 4.0)
    distance_m: tuple[float, float] = (0.04, 0.08)
    speed_m_s: float = 0.03
    target: str = "target"


@dataclass
class SafetyConfig:
    """Safety monitor thresholds.

    Attributes:
        joint_limit_margin_rad: a joint within this distance of its limit is a hit [rad].
        over_speed_factor: measured joint speed above this factor x the UR3 limit is an over-speed.
        estop_on_object_collision: whether an arm/palm contact with an object also stops the arm
            (it is always recorded as an ``object_collision`` event).
    """

    joint_limit_margin_rad: float = 0.01
    over_speed_factor: float = 1.2
    estop_on_object_collision: bool = False


@dataclass
class CameraConfig:
    """Default render settings.

    Attributes:
        width, height: default image size [px].
        shadows: render shadows (slow on the CPU renderer; off by default).
        msaa_samples: multisample anti-aliasing samples (0 = off; 4 halves the CPU render rate).
        mesh_slices: tessellation of spheres, capsules and cylinders (MuJoCo ``numslices``).
    """

    width: int = 128
    height: int = 128
    shadows: bool = False
    msaa_samples: int = 0
    mesh_slices: int = 12


@dataclass
class SimConfig:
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

    control_period_s: float = 1.0 / 30.0
    timestep_s: float = 1.0 / 240.0
    solver: str = "CG"
    solver_iterations: int = 20
    solver_tolerance: float = 1e-5
    tcp_offset_m: float = 0.127
    joint_noise_deg: float = 5.0
    arm: ArmConfig = field(default_factory=ArmConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    pouring: PouringConfig = field(default_factory=PouringConfig)
    pick_place: PickPlaceConfig = field(default_factory=PickPlaceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


def sim_config(overrides: list[str] | tuple[str, ...] = ()) -> SimConfig | None:
    """A :class:`SimConfig` with dotted overrides (e.g. ``["pick_place.fruit_x=[0.3, 0.34]"]``), or None
    (the defaults) when there are none. Lists of strings travel to worker processes; configs are built there."""
    if not overrides:
        return None
    from teleskill.config import apply_overrides

    return apply_overrides(SimConfig(), list(overrides))
