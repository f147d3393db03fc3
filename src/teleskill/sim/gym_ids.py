"""The Gymnasium ids of the simulated tasks, one per task of the registry: ``teleskill/Pouring-v0``,
``teleskill/PickPlace-v0``, ``teleskill/MultiSkill-v0``.

:func:`register_envs` runs on ``import teleskill`` (as Gymnasium plugin packages do), so
``import teleskill; gymnasium.make("teleskill/Pouring-v0")`` works. Registering is cheap: it names the
entry point ``teleskill.sim.gym_env:WorkcellEnv``, which Gymnasium imports (with MuJoCo) only on ``make``.
"""

from __future__ import annotations

import gymnasium as gym

from teleskill.sim.tasks.registry import TASK_NAMES


def env_id(task: str) -> str:
    """The Gymnasium id of task ``task``: ``pick_place`` -> ``teleskill/PickPlace-v0``."""
    return "teleskill/" + "".join(word.capitalize() for word in task.split("_")) + "-v0"


#: Gymnasium id -> task name, for every task of the registry.
ENV_IDS: dict[str, str] = {env_id(task): task for task in TASK_NAMES}


def register_envs() -> None:
    """Register every id with Gymnasium (idempotent)."""
    for name, task in ENV_IDS.items():
        if name not in gym.registry:
            gym.register(id=name, entry_point="teleskill.sim.gym_env:WorkcellEnv", kwargs={"task": task})
