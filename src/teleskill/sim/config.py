"""Typed configuration of the simulated workcell (units: metres, radians, seconds, kilograms, newtons)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from teleskill.config import Config, check_pair, num
from teleskill.sim.tasks.config_pick_place import PickPlaceConfig
from teleskill.sim.tasks.config_pouring import PouringConfig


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
            check_pair(name, getattr(self, name))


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
        pouring, pick_place: each task's own settings and defaults, declared beside the task
            (:mod:`teleskill.sim.tasks.config_pouring`, :mod:`teleskill.sim.tasks.config_pick_place`).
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
