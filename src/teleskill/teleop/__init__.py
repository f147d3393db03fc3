"""Teleoperation: the pure teleop step (Algorithm 1), action execution, button logic, the session loop."""

from teleskill.teleop.buttons import ButtonConfig, ButtonEvents, ButtonLogic
from teleskill.teleop.execute import ActionExecutor, Command, ExecutorConfig, LimitsOverride
from teleskill.teleop.step import HOLD_REASONS, TeleopConfig, TeleopOutput, TeleopStep

__all__ = [
    "HOLD_REASONS",
    "ActionExecutor",
    "ButtonConfig",
    "ButtonEvents",
    "ButtonLogic",
    "Command",
    "ExecutorConfig",
    "LimitsOverride",
    "TeleopConfig",
    "TeleopOutput",
    "TeleopStep",
]
