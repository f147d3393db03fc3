"""The workcell scene as MJCF: table, UR3 + gripper, two cameras, and the objects of one task.

World frame = robot base frame: the origin is the centre of the UR3's base mount, which stands on the
table top, so **z = 0 is the table top**, x points from the robot into the workspace, z up.

Collision bits (``contype``/``conaffinity``): 1 table, 2 robot, 4 objects, 8 beads. Beads touch the
table, the containers and each other, not the robot (the fingers never need to touch a bead).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from mujoco import mju_mulQuat as mujoco_quat_mul

from teleskill.kinematics.ur_params import UR_PARAMS
from teleskill.sim.config import SimConfig
from teleskill.sim.gripper import gripper_xml
from teleskill.sim.ur3_mjcf import arm_xml

TABLE_CT, ROBOT_CT, OBJECT_CT, BEAD_CT = 1, 2, 4, 8
#: contact dimensionality of every bead contact (beads have priority): 1 = frictionless, liquid-like and fast.
BEAD_CONDIM = 1
#: viscous damping of each bead's free joint [N s/m] (stops frictionless beads rolling away on the table).
BEAD_DAMPING = 0.002

#: camera name -> (position [m], look-at point [m], vertical field of view [deg]), base frame.
CAMERAS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], float]] = {
    "rear": ((-0.18, 0.12, 1.0), (0.40, -0.04, 0.0), 48.0),
    # in front of the workspace, so the objects are never behind the arm (the paper's rear view is
    # occluded by the arm in pick-and-place); frames the reachable table area for videos and policies.
    "front": ((0.95, 0.30, 0.55), (0.34, -0.02, 0.05), 42.0),
}

#: eye-in-hand camera fixed to the flange (DH frame 6): position [m], look-at point [m] and image-up reference,
#: all in the flange frame (z = approach axis, x = finger closing axis), vertical field of view [deg]. It sits
#: 7 cm behind the gripper body and looks past the fingertips, like a RealSense D405 on a wrist bracket.
WRIST_CAMERA: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float], float] = (
    (0.0, -0.07, 0.06), (0.0, 0.05, 0.22), (0.0, 0.0, -1.0), 75.0)
#: every camera name, fixed ones first.
CAMERA_NAMES: tuple[str, ...] = (*CAMERAS, "wrist")


def check_camera_names(names: Iterable[str], where: str) -> None:
    """ConfigError naming ``where`` when ``names`` holds a camera the workcell does not have."""
    unknown = sorted(set(names) - set(CAMERA_NAMES))
    if unknown:
        from teleskill.errors import ConfigError

        raise ConfigError(f"{where}: unknown camera(s) {unknown}; use {', '.join(CAMERA_NAMES)}")

#: bottle geometry [m]: outer radius, wall height (to the shoulder), neck radius, neck height.
BOTTLE_RADIUS, BOTTLE_HEIGHT, NECK_RADIUS, NECK_HEIGHT = 0.032, 0.12, 0.019, 0.02
#: half-angle of the conical shoulder from the bottle axis [rad].
SHOULDER_ANGLE = math.radians(35.0)
#: height of the bottle's mouth above its bottom [m].
BOTTLE_TOP = BOTTLE_HEIGHT + (BOTTLE_RADIUS - NECK_RADIUS) / math.tan(SHOULDER_ANGLE) + NECK_HEIGHT
#: cup geometry [m]: outer radius, height, bottom thickness (thick so falling beads cannot tunnel through).
CUP_RADIUS, CUP_HEIGHT, CUP_BOTTOM = 0.055, 0.09, 0.012
#: damping of each fruit's free joint [N s/m, N m s/rad] (rolling resistance of a toy fruit, see _fruits_xml).
FRUIT_DAMPING = 0.0006
#: basket inner half width [m] and wall height [m].
BASKET_HALF, BASKET_HEIGHT = 0.08, 0.06
#: fruit sizes [m]: apple sphere radius, orange ellipsoid half axes.
APPLE_RADIUS, ORANGE_SIZE = 0.035, (0.037, 0.037, 0.034)


@dataclass(frozen=True)
class ObjectSet:
    """Which objects a scene holds.

    Attributes:
        pouring: bottle with beads and cup.
        pick_place: apple, orange and basket.
    """

    pouring: bool = False
    pick_place: bool = False


def _f(*v: float) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def _camera_xml(name: str, pos: tuple[float, ...], target: tuple[float, ...], fovy: float,
                up: tuple[float, ...] = (0.0, 0.0, 1.0)) -> str:
    """A fixed camera at ``pos`` looking at ``target`` with ``up`` toward the image top (parent-body frame)."""
    p, t = np.asarray(pos, float), np.asarray(target, float)
    fwd = (t - p) / np.linalg.norm(t - p)
    x = np.cross(fwd, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    return f'<camera name="{name}" mode="fixed" pos="{_f(*p)}" xyaxes="{_f(*x, *y)}" fovy="{fovy:g}"/>'


def _ring(prefix: str, radius: float, height: float, thick: float, n: int, z0: float, rgba: str, extra: str) -> str:
    """``n`` wall boxes around the z axis: a polygonal tube of outer radius ``radius`` [m]."""
    half_t = radius * math.tan(math.pi / n) * 1.05
    r_c = radius - thick / 2
    out = ""
    for k in range(n):
        th = 2 * math.pi * k / n
        out += (
            f'<geom name="{prefix}{k}" type="box" size="{_f(thick / 2, half_t, height / 2)}" '
            f'pos="{_f(r_c * math.cos(th), r_c * math.sin(th), z0 + height / 2)}" '
            f'euler="0 0 {th:.6g}" rgba="{rgba}" {extra}/>'
        )
    return out


def _obj(extra: str = "") -> str:
    return f'contype="{OBJECT_CT}" conaffinity="{OBJECT_CT | BEAD_CT}" group="2" {extra}'


def _bottle_xml() -> str:
    rgba = "0.70 0.88 0.98 0.35"
    ex = _obj('density="1500" friction="1.0 0.01 0.0001" condim="4"')
    n = 12
    # conical shoulder (half-angle SHOULDER_ANGLE from the axis): beads roll out at a 135 deg tilt
    run = BOTTLE_RADIUS - NECK_RADIUS
    rise = run / math.tan(SHOULDER_ANGLE)
    beta = math.pi / 2 - SHOULDER_ANGLE
    half_len = math.hypot(run, rise) / 2 + 0.001
    half_t = BOTTLE_RADIUS * math.tan(math.pi / n) * 1.05
    r_mid = (BOTTLE_RADIUS + NECK_RADIUS) / 2 - 0.001
    shoulder = ""
    for k in range(n):
        th = 2 * math.pi * k / n
        qz = (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
        qy = (math.cos(beta / 2), 0.0, math.sin(beta / 2), 0.0)
        q = np.empty(4)
        mujoco_quat_mul(q, qz, qy)
        shoulder += (
            f'<geom name="bottle_shoulder{k}" type="box" size="{_f(half_len, half_t * 0.8, 0.002)}" '
            f'pos="{_f(r_mid * math.cos(th), r_mid * math.sin(th), BOTTLE_HEIGHT + rise / 2)}" '
            f'quat="{_f(*q)}" rgba="{rgba}" {ex}/>'
        )
    # the polygonal wall holds the beads; a smooth massless cylinder just around it is what the robot (and the
    # table, the cup) touches, so closing fingers press a round surface, not the polygon's corners
    shell_r = BOTTLE_RADIUS / math.cos(math.pi / n) + 0.0005
    shell = (f'<geom name="bottle_shell" type="cylinder" size="{_f(shell_r, BOTTLE_HEIGHT / 2)}" '
             f'pos="0 0 {BOTTLE_HEIGHT / 2:g}" rgba="{rgba}" mass="0" contype="{OBJECT_CT}" conaffinity="{ROBOT_CT}" '
             'group="2" friction="1.0 0.01 0.0001" condim="4"/>')
    wall_ex = f'contype="0" conaffinity="{BEAD_CT}" group="2" density="1500"'
    return (
        '<body name="bottle" pos="0.47 -0.11 0"><freejoint name="bottle_free"/>'
        + f'<geom name="bottle_bottom" type="cylinder" size="{_f(BOTTLE_RADIUS, 0.004)}" pos="0 0 0.004" '
        f'rgba="{rgba}" {ex}/>'
        + shell
        + _ring("bottle_wall", BOTTLE_RADIUS, BOTTLE_HEIGHT, 0.004, n, 0.0, rgba, wall_ex)
        + shoulder
        + _ring("bottle_neck", NECK_RADIUS, NECK_HEIGHT, 0.003, 8, BOTTLE_HEIGHT + rise, rgba, ex)
        + f'<site name="bottle_top" pos="0 0 {BOTTLE_TOP:.4g}" size="0.003" rgba="1 1 1 0"/>'
        + "</body>"
    )


def _beads_xml(cfg: SimConfig) -> str:
    p = cfg.pouring
    ex = (
        f'contype="{BEAD_CT}" conaffinity="{BEAD_CT}" group="2" friction="0.4 0.005 0.0001" condim="{BEAD_CONDIM}" priority="1" '
        f'mass="{p.bead_mass_kg:g}" rgba="0.85 0.08 0.08 1"'
    )
    return "".join(
        f'<body name="bead{i}" pos="0.47 -0.11 {0.02 + 0.011 * i:.4g}"><joint type="free" damping="{BEAD_DAMPING:g}"/>'
        f'<geom name="bead{i}" type="sphere" size="{p.bead_radius_m:g}" {ex}/></body>'
        for i in range(p.n_beads)
    )


def _cup_xml() -> str:
    rgba = "0.15 0.70 0.25 1"
    ex = _obj('friction="1.0 0.01 0.0001"')
    return (
        '<body name="cup" mocap="true" pos="0.47 0.03 0">'
        + f'<geom name="cup_bottom" type="cylinder" size="{_f(CUP_RADIUS, CUP_BOTTOM / 2)}" pos="0 0 {CUP_BOTTOM / 2:g}" '
        f'rgba="{rgba}" {ex}/>'
        + _ring("cup_wall", CUP_RADIUS, CUP_HEIGHT, 0.004, 12, 0.0, rgba, ex)
        + "</body>"
    )


def _basket_xml() -> str:
    rgba = "0.95 0.95 0.93 1"
    ex = _obj('friction="1.0 0.01 0.0001"')
    t, h, w = 0.003, BASKET_HEIGHT, BASKET_HALF + 0.003
    walls = "".join(
        f'<geom name="basket_wall{k}" type="box" size="{_f(*size)}" pos="{_f(*pos)}" rgba="{rgba}" {ex}/>'
        for k, (size, pos) in enumerate(
            [
                ((t, w, h / 2), (w, 0, h / 2)),
                ((t, w, h / 2), (-w, 0, h / 2)),
                ((w, t, h / 2), (0, w, h / 2)),
                ((w, t, h / 2), (0, -w, h / 2)),
            ]
        )
    )
    return (
        '<body name="basket" mocap="true" pos="0.33 0.12 0">'
        + f'<geom name="basket_bottom" type="box" size="{_f(w, w, 0.005)}" pos="0 0 0.005" rgba="{rgba}" {ex}/>'
        + walls
        + "</body>"
    )


def _fruits_xml() -> str:
    # rolling resistance as angular damping of the free joints (a time constant of ~0.3 s on a rolling apple,
    # negligible on its flight): a toy fruit knocked by the fingers stops within centimetres instead of rolling
    # across the table like a frictionless ball
    ex = _obj('density="600" friction="1.2 0.01 0.0001" condim="4"')
    return (
        f'<body name="apple" pos="0.30 -0.10 0.04"><joint name="apple_free" type="free" damping="{FRUIT_DAMPING:g}"/>'
        f'<geom name="apple" type="sphere" size="{APPLE_RADIUS}" rgba="0.80 0.10 0.12 1" {ex}/>'
        '<geom name="apple_stem" type="capsule" size="0.003 0.008" pos="0 0 0.034" rgba="0.35 0.2 0.05 1" '
        'contype="0" conaffinity="0" group="2"/></body>'
        f'<body name="orange" pos="0.36 -0.02 0.04"><joint name="orange_free" type="free" damping="{FRUIT_DAMPING:g}"/>'
        f'<geom name="orange" type="ellipsoid" size="{_f(*ORANGE_SIZE)}" rgba="1.0 0.55 0.05 1" {ex}/></body>'
    )


def _hand_xml(welded: tuple[str, ...]) -> tuple[str, str]:
    """The disturbance "hand" (a mocap body, visual only) and inactive welds to the movable objects."""
    body = (
        '<body name="hand" mocap="true" pos="2.5 2.5 -0.7">'
        '<geom name="hand" type="capsule" size="0.018 0.04" euler="0 1.2 0" rgba="0.93 0.76 0.62 1" '
        'contype="0" conaffinity="0" group="2"/></body>'
    )
    welds = "".join(f'<weld name="hand_{o}" body1="hand" body2="{o}" active="false"/>' for o in welded)
    return body, welds


def _table_xml() -> str:
    legs = "".join(
        f'<geom type="box" size="0.03 0.03 0.36" pos="{_f(x, y, -0.40)}" rgba="0.45 0.32 0.2 1" '
        f'contype="0" conaffinity="0" group="0"/>'
        for x in (-0.25, 0.85)
        for y in (-0.45, 0.45)
    )
    return (
        '<geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.76" material="floor" '
        f'contype="{TABLE_CT}" conaffinity="{OBJECT_CT | BEAD_CT}"/>'
        f'<geom name="table" type="box" size="0.6 0.5 0.02" pos="0.3 0 -0.02" material="table" '
        f'contype="{TABLE_CT}" conaffinity="{ROBOT_CT | OBJECT_CT | BEAD_CT}" friction="0.8 0.01 0.0001" group="0"/>'
        + legs
    )


def build_scene_xml(cfg: SimConfig, objects: ObjectSet) -> str:
    """The complete MJCF of the workcell with the given objects.

    Args:
        cfg: simulator settings (timestep, solver, gripper, number of beads, ...).
        objects: which task objects to include.

    Returns:
        MJCF text, compile with ``mujoco.MjModel.from_xml_string``.
    """
    n_sub = max(1, round(cfg.control_period_s / cfg.timestep_s))
    dt = cfg.control_period_s / n_sub
    grip_children, grip_act, grip_eq, grip_excl = gripper_xml(cfg.gripper, cfg.tcp_offset_m)
    w_pos, w_target, w_up, w_fovy = WRIST_CAMERA
    grip_children += _camera_xml("wrist", w_pos, w_target, w_fovy, w_up)
    arm_world, arm_act = arm_xml(UR_PARAMS["ur3"], cfg.arm, grip_children)
    objs, welded = "", []
    if objects.pouring:
        objs += _bottle_xml() + _beads_xml(cfg) + _cup_xml()
        welded.append("bottle")
    if objects.pick_place:
        objs += _fruits_xml() + _basket_xml()
        welded += ["apple", "orange"]
    hand, welds = _hand_xml(tuple(welded))
    cams = "".join(_camera_xml(n, *v) for n, v in CAMERAS.items())
    return f"""<mujoco model="teleskill_workcell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt:.9g}" solver="{cfg.solver}" integrator="implicitfast" cone="elliptic"
          iterations="{cfg.solver_iterations}" tolerance="{cfg.solver_tolerance:g}"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="{2048 if cfg.camera.shadows else 0}" offsamples="{cfg.camera.msaa_samples}"
             numslices="{cfg.camera.mesh_slices}" numstacks="{max(4, cfg.camera.mesh_slices // 2)}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.57 0.6" rgb2="0.5 0.52 0.55" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="table" rgba="0.62 0.47 0.32 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0.3 0 1.5" dir="0 0 -1" directional="true" castshadow="{str(cfg.camera.shadows).lower()}"
           diffuse="0.45 0.45 0.45"/>
    {_table_xml()}
    {cams}
    {arm_world}
    {objs}
    {hand}
  </worldbody>
  <contact>{grip_excl}<exclude body1="wrist_1_link" body2="wrist_3_link"/></contact>
  <equality>{grip_eq}{welds}</equality>
  <actuator>{arm_act}{grip_act}</actuator>
</mujoco>
"""
