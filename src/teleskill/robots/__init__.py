"""Robots behind one small interface (:class:`teleskill.robots.base.Robot`): the simulated UR3
(:mod:`teleskill.sim`) and the real UR3 over ur_rtde (:mod:`teleskill.robots.ur_rtde_robot`)."""

from teleskill.robots.base import Robot, RobotState

__all__ = ["Robot", "RobotState"]
