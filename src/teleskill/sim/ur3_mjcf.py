"""MJCF of a UR3 arm built from its standard DH parameters, so the simulated TCP equals DH forward kinematics.

Body ``link_i`` (joint ``i``, hinge about its local z) sits in DH frame ``i-1``; its child frame ``i`` is
``Tz(d_i) Tx(a_i) Rx(alpha_i)`` relative to it, i.e. ``pos = (a_i, 0, d_i)``, ``quat = Rx(alpha_i)``. The
world frame is the robot base frame (the UR controller's base frame; its origin is the centre of the base
mount on the table top, z up). Geometry is primitive capsules and cylinders along the DH segments.
"""

from __future__ import annotations

import math

from teleskill.kinematics.ur_params import URParams
from teleskill.sim.config import ArmConfig

#: joint names, base to wrist.
JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: link (body) names carrying those joints.
LINK_NAMES: tuple[str, ...] = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
#: body name of the flange frame (DH frame 6), where the gripper is attached.
FLANGE_BODY = "flange"

_LINK_RGBA = "0.78 0.80 0.82 1"
_CAP_RGBA = "0.25 0.45 0.65 1"
#: (housing radius, housing half-length, segment radius) per link [m].
_SIZES = (
    (0.045, 0.045, 0.045),
    (0.045, 0.065, 0.040),
    (0.038, 0.055, 0.033),
    (0.032, 0.040, 0.030),
    (0.032, 0.040, 0.030),
    (0.032, 0.025, 0.030),
)
#: joint torque limits [N m] (UR3: base joints 56, wrists 12; the servo may exceed these briefly).
_TORQUE_LIMITS = (150.0, 150.0, 150.0, 60.0, 60.0, 60.0)
#: robot geoms collide with the table (bit 0 affinity set there), each other and objects.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 2 | 4


def _fmt(*v: float) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _rx_quat(alpha: float) -> str:
    """MuJoCo ``quat`` (w x y z) of a rotation by ``alpha`` [rad] about x."""
    return _fmt(math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0)


def _geom(name: str, kind: str, rgba: str, **attrs: str) -> str:
    extra = " ".join(f'{k}="{v}"' for k, v in attrs.items())
    return (
        f'<geom name="{name}" type="{kind}" rgba="{rgba}" contype="{ROBOT_CONTYPE}" '
        f'conaffinity="{ROBOT_CONAFFINITY}" group="1" {extra}/>'
    )


def _link_geoms(i: int, a: float, d: float) -> list[str]:
    """Housing of joint ``i`` (along local z) and the DH segments to the next frame."""
    r_h, half, r_s = _SIZES[i]
    name = LINK_NAMES[i]
    out: list[str] = []
    if i > 0:  # joint 1's housing is the fixed base mount in the world body
        out.append(_geom(f"{name}_housing", "cylinder", _CAP_RGBA, size=_fmt(r_h, half)))
    z0 = 0.06 if i == 0 else 0.0  # keep the shoulder column clear of the base mount
    if abs(d) > 1e-9:
        out.append(_geom(f"{name}_d", "capsule", _LINK_RGBA, size=_fmt(r_s), fromto=_fmt(0, 0, z0, 0, 0, d)))
    if abs(a) > 1e-9:
        out.append(_geom(f"{name}_a", "capsule", _LINK_RGBA, size=_fmt(r_s), fromto=_fmt(0, 0, d, a, 0, d)))
    return out


def arm_xml(params: URParams, cfg: ArmConfig, flange_children: str) -> tuple[str, str]:
    """The arm's body tree and actuators as MJCF fragments.

    Args:
        params: DH parameters (``teleskill.kinematics.ur_params.UR_PARAMS["ur3"]``).
        cfg: servo gains and armature.
        flange_children: MJCF placed inside the flange body (DH frame 6), e.g. the gripper.

    Returns:
        ``(worldbody_xml, actuator_xml)``. Actuator ``i`` is a ``general`` actuator with
        ``force = kp * ctrl - kp * q - kv * qd``; set ``ctrl = q_ref + kv / kp * qd_ref``.
    """
    a, d, alpha = params.arrays()
    mount = (
        f'<geom name="base_mount" type="cylinder" size="0.06 0.03" pos="0 0 0.03" rgba="{_CAP_RGBA}" '
        f'contype="0" conaffinity="0" group="1"/>'
    )
    inner = f'<body name="{FLANGE_BODY}" pos="{_fmt(a[5], 0, d[5])}" quat="{_rx_quat(alpha[5])}">{flange_children}</body>'
    for i in reversed(range(6)):
        geoms = "".join(_link_geoms(i, a[i], d[i]))
        joint = (
            f'<joint name="{JOINT_NAMES[i]}" type="hinge" axis="0 0 1" '
            f'range="{_fmt(params.q_min[i], params.q_max[i])}" armature="{cfg.armature:g}"/>'
        )
        place = "" if i == 0 else f'pos="{_fmt(a[i - 1], 0, d[i - 1])}" quat="{_rx_quat(alpha[i - 1])}"'
        inner = f'<body name="{LINK_NAMES[i]}" {place} gravcomp="1">{joint}{geoms}{inner}</body>'
    world = mount + inner
    acts = "".join(
        f'<general name="{JOINT_NAMES[i]}_servo" joint="{JOINT_NAMES[i]}" gaintype="fixed" '
        f'gainprm="{cfg.kp:g}" biastype="affine" biasprm="0 {-cfg.kp:g} {-cfg.kv:g}" '
        f'forcelimited="true" forcerange="{_fmt(-_TORQUE_LIMITS[i], _TORQUE_LIMITS[i])}"/>'
        for i in range(6)
    )
    return world, acts
