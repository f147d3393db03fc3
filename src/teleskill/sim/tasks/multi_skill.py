"""Multi-skill: each episode is a pouring or a pick-and-place episode (seeded), started from either
configuration, so a policy must recognise the task from the image and switch configuration itself."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleskill.sim.tasks.registry import SCENE_TASKS
from teleskill.spaces import MODES

#: the sub-tasks a multi-skill episode draws from (the registry's single-scene tasks).
SUB_TASKS: tuple[str, ...] = tuple(SCENE_TASKS)


@dataclass(frozen=True)
class EpisodeChoice:
    """Which sub-task and which start configuration one multi-skill episode uses."""

    task: str
    start_mode: str


def choose_episode(rng: np.random.Generator) -> EpisodeChoice:
    """Draw the sub-task and the start mode uniformly."""
    return EpisodeChoice(task=SUB_TASKS[int(rng.integers(len(SUB_TASKS)))], start_mode=MODES[int(rng.integers(2))])
