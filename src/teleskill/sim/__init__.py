"""Simulated workcell: MuJoCo UR3 + 2F-85-like gripper, rear/front cameras, tasks, safety, gym envs.

Frames and units: world frame = UR3 base frame (origin at the base mount centre, on the table top, so
z = 0 is the table top; x into the workspace, z up); metres, radians, seconds; quaternions xyzw.

API::

    from teleskill.sim import make_workcell, SimConfig
    wc = make_workcell(task, config=None, seed=0, dynamic=False)  # "pouring" | "pick_place" | "multi_skill"
    wc.robot            # SimRobot (teleskill.robots.base.Robot): state(), speed_j(qd, accel), move_j(q),
                        #   set_gripper(0..1), stop(), sync() (= one control period, 1/30 s),
                        #   .estopped, .estop_reason (SafetyEvent | None), .set_mode(mode)
    wc.task_name        # the current episode's task (multi_skill: the drawn sub-task)
    wc.reset(seed)      # new randomised episode; robot at the mode's base pose + U(-5, 5) deg per joint
    wc.render(camera="rear", height=128, width=128) -> uint8 (H, W, 3) RGB   # cameras "rear", "front", "wrist"
    wc.evaluate() -> TaskStatus(success, failure, flags, beads_in_cup, beads_spilled, object_in_target)
    wc.object_poses() -> {name: (pos (3,), quat_xyzw (4,))}   # bottle, cup | fruit, apple, orange, basket
    wc.task_info() -> dict  # object, target, grasp_height [m] (TCP height above the table to grasp at), sizes
    wc.time, wc.safety_events (list[SafetyEvent(kind, time, detail)]), wc.episode_over, wc.close()

Gymnasium ids (registered on ``import teleskill``, :mod:`teleskill.sim.gym_ids`): ``teleskill/Pouring-v0``,
``teleskill/PickPlace-v0``, ``teleskill/MultiSkill-v0``.

Importing this package sets ``MUJOCO_GL`` for headless rendering (see :mod:`teleskill.sim.backend`);
``mujoco`` itself is imported only when the workcell classes are first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from teleskill.sim.backend import ensure_gl_backend
from teleskill.sim.config import SimConfig

ensure_gl_backend()

if TYPE_CHECKING:
    from teleskill.sim.safety import SafetyEvent
    from teleskill.sim.tasks.base import TaskStatus
    from teleskill.sim.workcell import SimWorkcell, make_workcell

__all__ = ["SafetyEvent", "SimConfig", "SimWorkcell", "TaskStatus", "make_workcell"]

_LAZY = {
    "make_workcell": "teleskill.sim.workcell",
    "SimWorkcell": "teleskill.sim.workcell",
    "SafetyEvent": "teleskill.sim.safety",
    "TaskStatus": "teleskill.sim.tasks.base",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'teleskill.sim' has no attribute {name!r}")
