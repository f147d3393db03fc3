"""The task registry, the one list of task names: ``pouring``, ``pick_place`` and ``multi_skill`` (a
per-episode choice of the other two).

Cheap to import (no MuJoCo): the CLI, the evaluation configs and the Gymnasium ids read the names from
here; a task's class (and MuJoCo) is imported only when a workcell builds it (:func:`make_task`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from teleskill.errors import ConfigError
from teleskill.sim.config import SimConfig

if TYPE_CHECKING:
    from teleskill.sim.tasks.base import Task

#: single-scene task name -> ``module:Class`` of its :class:`teleskill.sim.tasks.base.Task`.
SCENE_TASKS: dict[str, str] = {
    "pouring": "teleskill.sim.tasks.pouring:PouringTask",
    "pick_place": "teleskill.sim.tasks.pick_place:PickPlaceTask",
}
#: every task name ``make_workcell`` accepts: the single-scene tasks, then ``multi_skill`` (one of them per episode).
TASK_NAMES: tuple[str, ...] = (*SCENE_TASKS, "multi_skill")


def check_task_name(name: str, choices: tuple[str, ...] = TASK_NAMES) -> str:
    """Return ``name`` if it is one of ``choices`` (default: every task); ConfigError naming them otherwise."""
    if name not in choices:
        raise ConfigError(f"unknown task {name!r}; choose one of {', '.join(choices)}")
    return name


def make_task(name: str, cfg: SimConfig) -> Task:
    """A fresh (unbound) single-scene task (its module imported here)."""
    check_task_name(name, tuple(SCENE_TASKS))
    module, cls = SCENE_TASKS[name].split(":")
    return getattr(importlib.import_module(module), cls)(cfg)


def default_config(name: str) -> SimConfig:
    """The default simulator configuration of task ``name``: one :class:`SimConfig` for every task, whose
    ``pouring`` / ``pick_place`` sections hold each task's defaults (``sim/tasks/config_<task>.py``)."""
    check_task_name(name)
    return SimConfig()
