"""``make_cell``: the workcell a run drives, by name (``sim``, ``ur3``, or a registered one).

A workcell factory takes ``(cfg, wcfg)`` (the :class:`teleskill.autonomy.config.RunConfig` and the
:class:`teleskill.workcell_config.WorkcellConfig`) and returns a connected
:class:`teleskill.protocols.Workcell`; its ``close()`` releases what it opened. A new workcell is one
class and one line::

    @CELLS.register("toy")
    class ToyCell:              # robot, task_name, safety_events, reset, render, evaluate, close
        def __init__(self, cfg, wcfg): ...

Names in :data:`HARDWARE` drive a real arm: a human must supervise them.
"""

from __future__ import annotations

from typing import Any

from teleskill.protocols import Workcell
from teleskill.registry import Registry

#: workcell name -> factory ``(cfg, wcfg) -> Workcell``.
CELLS: Registry[Workcell] = Registry("robot")

#: workcells that drive a real arm (no simulated supervisor, no evaluator).
HARDWARE: set[str] = {"ur3"}


@CELLS.register("sim")
def _sim(cfg: Any, wcfg: Any) -> Workcell:
    from teleskill.sim import make_workcell

    return make_workcell(cfg.task, config=cfg.sim, seed=cfg.seed, dynamic=cfg.dynamic)


@CELLS.register("ur3")
def _ur3(cfg: Any, wcfg: Any) -> Workcell:
    from teleskill.autonomy.hardware import HardwareCell
    from teleskill.cameras.factory import make_camera
    from teleskill.robots.factory import make_robot

    robot = make_robot("ur3", wcfg)
    robot.connect()
    cell = HardwareCell(robot, {}, cfg.task, wcfg.robot.engage_margin_rad, wcfg.robot.ramp_step_rad)
    try:
        cam = make_camera("realsense", wcfg)
        cam.connect()
        cell.cameras[cfg.rollout.camera] = cam
    except BaseException:
        cell.close()
        raise
    return cell


def make_cell(name: str, cfg: Any, wcfg: Any) -> Workcell:
    """The connected workcell ``name`` for run config ``cfg`` (release it with ``close()``).

    Raises:
        ConfigError: an unknown name; ConnectionLostError: the robot or camera cannot be reached.
    """
    return CELLS.make(name, cfg, wcfg)
