"""MJCF of a two-finger parallel gripper with the Robotiq 2F-85's 85 mm stroke and 127 mm TCP.

Frame: the flange frame (DH frame 6, z out of the flange). The fingers slide along the flange x axis,
symmetric about the flange z axis (coupled by an equality constraint, like the 2F-85's linkage); the pad
centres lie on the z axis at the TCP (``tcp_offset_m``), so a grasped object is centred on the TCP.
"""

from __future__ import annotations

from teleskill.sim.config import GripperConfig
from teleskill.sim.ur3_mjcf import ROBOT_CONAFFINITY, ROBOT_CONTYPE

#: finger body names (geoms of these bodies may touch objects without a safety event).
FINGER_BODIES: tuple[str, str] = ("left_finger", "right_finger")
#: the finger slide joints (opening of one finger from the centre line [m], 0 .. stroke/2).
FINGER_JOINTS: tuple[str, str] = ("left_finger_joint", "right_finger_joint")
#: one drive per finger, both given the same target (the equality keeps them symmetric).
GRIPPER_ACTUATORS: tuple[str, str] = ("left_finger_drive", "right_finger_drive")
TCP_SITE = "tcp"

_BODY_RGBA = "0.15 0.15 0.17 1"
_PAD_RGBA = "0.05 0.05 0.05 1"
#: pad half sizes (closing direction, width, length along the approach axis) [m].
PAD_HALF = (0.004, 0.011, 0.016)
#: distance of the palm (the gripper body's face) from the flange [m].
PALM_Z = 0.085


def _g(name: str, kind: str, size: str, pos: str, rgba: str, extra: str = "") -> str:
    return (
        f'<geom name="{name}" type="{kind}" size="{size}" pos="{pos}" rgba="{rgba}" '
        f'contype="{ROBOT_CONTYPE}" conaffinity="{ROBOT_CONAFFINITY}" group="1" {extra}/>'
    )


def gripper_xml(cfg: GripperConfig, tcp_offset_m: float) -> tuple[str, str, str, str]:
    """The gripper as MJCF fragments.

    Args:
        cfg: stroke, force, friction.
        tcp_offset_m: TCP distance from the flange along its z axis [m] (the pad centres are
            ``cfg.pad_drop_m`` further out).

    Returns:
        ``(flange_children, actuator_xml, equality_xml, contact_exclude_xml)``. Each actuator's control
        is the opening of one finger from the centre line [m] (0 = closed, ``stroke/2`` = open).
    """
    half_stroke = cfg.stroke_m / 2
    px, py, pz = PAD_HALF
    pad_extra = f'friction="{cfg.friction:g} 0.01 0.0001" condim="4" solimp="0.95 0.99 0.001"'
    pad_z = tcp_offset_m + cfg.pad_drop_m
    link_len = (pad_z - pz - PALM_Z) / 2
    fingers = ""
    for name, joint, sign in (("left_finger", FINGER_JOINTS[0], -1), ("right_finger", FINGER_JOINTS[1], 1)):
        fingers += (
            f'<body name="{name}" gravcomp="1">'
            f'<joint name="{joint}" type="slide" axis="{sign} 0 0" range="0 {half_stroke:.6g}" '
            f'armature="0.2" damping="5"/>'
            + _g(f"{name}_link", "box", f"{px} {py} {link_len:.6g}", f"{sign * px} 0 {PALM_Z + link_len:.6g}", _BODY_RGBA)
            + _g(f"{name}_pad", "box", f"{px} {py} {pz}", f"{sign * px} 0 {pad_z:.6g}", _PAD_RGBA, pad_extra)
            + "</body>"
        )
    children = (
        _g("gripper_coupling", "cylinder", "0.032 0.01", "0 0 0.01", _BODY_RGBA)
        + _g("gripper_body", "box", f"0.045 0.022 {(PALM_Z - 0.02) / 2:.6g}", f"0 0 {(PALM_Z + 0.02) / 2:.6g}", _BODY_RGBA)
        + fingers
        + f'<site name="{TCP_SITE}" pos="0 0 {tcp_offset_m:.6g}" size="0.004" rgba="1 0 1 0"/>'
    )
    kp = 4.0 * cfg.force_n / half_stroke  # full force once the fingers lag 1/4 stroke behind the target
    actuator = "".join(
        f'<position name="{name}" joint="{joint}" kp="{kp:.6g}" kv="{0.05 * kp:.6g}" '
        f'ctrlrange="0 {half_stroke:.6g}" forcelimited="true" forcerange="{-cfg.force_n:g} {cfg.force_n:g}"/>'
        for name, joint in zip(GRIPPER_ACTUATORS, FINGER_JOINTS, strict=True)
    )
    equality = (
        f'<joint joint1="{FINGER_JOINTS[0]}" joint2="{FINGER_JOINTS[1]}" polycoef="0 1 0 0 0" solref="0.01 1"/>'
    )
    exclude = '<exclude body1="left_finger" body2="right_finger"/>'
    return children, actuator, equality, exclude
