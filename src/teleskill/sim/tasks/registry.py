"""Named tasks: ``pouring``, ``pick_place`` and ``multi_skill`` (a per-episode choice of the other two)."""

from __future__ import annotations

from teleskill.errors import ConfigError
from teleskill.sim.config import SimConfig
from teleskill.sim.tasks.base import Task
from teleskill.sim.tasks.pick_place import PickPlaceTask
from teleskill.sim.tasks.pouring import PouringTask

#: single-scene tasks by name.
TASKS: dict[str, type[Task]] = {"pouring": PouringTask, "pick_place": PickPlaceTask}
#: every task name ``make_workcell`` accepts.
TASK_NAMES: tuple[str, ...] = ("pouring", "pick_place", "multi_skill")


def check_task_name(name: str) -> str:
    """Return ``name`` if it is a known task; ConfigError naming the valid ones otherwise."""
    if name not in TASK_NAMES:
        raise ConfigError(f"unknown task {name!r}; choose one of {', '.join(TASK_NAMES)}")
    return name


def make_task(name: str, cfg: SimConfig) -> Task:
    """A fresh (unbound) single-scene task."""
    if name not in TASKS:
        raise ConfigError(f"unknown single-scene task {name!r}; choose one of {', '.join(TASKS)}")
    return TASKS[name](cfg)


def default_config(name: str) -> SimConfig:
    """The default simulator configuration of task ``name`` (the same for every task today)."""
    check_task_name(name)
    return SimConfig()
