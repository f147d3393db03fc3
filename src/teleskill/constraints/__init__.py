"""Pose constraints of the two configuration modes: Table I limits, box clip, plane-projected angles."""

from teleskill.constraints.limits import (
    FORWARD_YAW_CODE_LIMITS_DEG,
    MODE_BASE_JOINTS_DEG,
    MODE_LIMITS,
    ModeLimits,
    mode_base_joints,
    mode_limits,
)
from teleskill.constraints.position import clip_position
from teleskill.constraints.rotation import CLIP_NAMES, constrain_pose, constrain_pose_with_status, pose_angles

__all__ = [
    "CLIP_NAMES",
    "FORWARD_YAW_CODE_LIMITS_DEG",
    "MODE_BASE_JOINTS_DEG",
    "MODE_LIMITS",
    "ModeLimits",
    "clip_position",
    "constrain_pose",
    "constrain_pose_with_status",
    "mode_base_joints",
    "mode_limits",
    "pose_angles",
]
