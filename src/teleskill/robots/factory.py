"""``make_robot``: the robot driver named in a config (``ur3``, or a registered one).

A robot factory takes the workcell config (host, gripper, TCP offset, ...) and returns an unconnected
:class:`teleskill.robots.base.Robot`. The simulated arm comes with its workcell
(:func:`teleskill.sim.make_workcell`), not from here.
"""

from __future__ import annotations

from teleskill.registry import Registry
from teleskill.robots.base import Robot
from teleskill.workcell_config import WorkcellConfig

#: robot name -> factory ``(wcfg) -> Robot``.
ROBOTS: Registry[Robot] = Registry("robot")


@ROBOTS.register("ur3")
def _ur3(wcfg: WorkcellConfig) -> Robot:
    from teleskill.robots.ur_rtde_robot import UR3Robot

    return UR3Robot(wcfg.robot, wcfg.gripper)


def make_robot(name: str, wcfg: WorkcellConfig | None = None) -> Robot:
    """The (unconnected) robot ``name`` configured by ``wcfg`` (defaults when None).

    Raises:
        ConfigError: an unknown name (the message lists the registered ones).
    """
    return ROBOTS.make(name, wcfg or WorkcellConfig())
