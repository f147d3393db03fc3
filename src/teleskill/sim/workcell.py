"""SimWorkcell: one simulated episode at a time of a named task (scene, robot, task, disturbance, cameras).

Usage::

    wc = make_workcell("pouring", seed=0)
    wc.reset(seed=1)
    for _ in range(300):
        s = wc.robot.state(); wc.robot.speed_j(qd); wc.robot.sync()
        image = wc.render("rear", 128, 128)
    status = wc.evaluate()
"""

from __future__ import annotations

import atexit
import os
import weakref
from dataclasses import replace

import mujoco
import numpy as np

from teleskill.constraints import mode_base_joints
from teleskill.errors import ConfigError
from teleskill.sim.config import SimConfig
from teleskill.sim.disturbance import Disturbance
from teleskill.sim.robot import SimRobot
from teleskill.sim.safety import SafetyEvent
from teleskill.sim.scene import CAMERA_NAMES, build_scene_xml
from teleskill.sim.tasks.base import Task, TaskStatus
from teleskill.sim.tasks.multi_skill import choose_episode
from teleskill.sim.tasks.registry import SCENE_TASKS, check_task_name, make_task

#: open workcells, closed at interpreter exit so GL contexts are freed before the GL library unloads.
_LIVE: weakref.WeakSet[SimWorkcell] = weakref.WeakSet()
_EXIT_HOOK: list[bool] = []


def _close_all() -> None:
    for wc in list(_LIVE):
        wc.close()


def _register_exit_hook() -> None:
    """Register :func:`_close_all` after MuJoCo's GL module, so it runs before GL shuts down (LIFO)."""
    if not _EXIT_HOOK:
        atexit.register(_close_all)
        _EXIT_HOOK.append(True)


class _Scene:
    """One compiled scene with its task and renderers."""

    def __init__(self, task: Task, cfg: SimConfig) -> None:
        self.task = task
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(cfg, task.objects))
        self.data = mujoco.MjData(self.model)
        self.renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def renderer(self, height: int, width: int) -> mujoco.Renderer:
        key = (height, width)
        if key not in self.renderers:
            try:
                self.renderers[key] = mujoco.Renderer(self.model, height=height, width=width)
                _register_exit_hook()
            except Exception as e:  # noqa: BLE001 - any GL failure becomes one clear message
                raise ConfigError(
                    f"MuJoCo cannot render here (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {e}). Import "
                    "teleskill.sim before mujoco, or set MUJOCO_GL=egl (or osmesa after apt-get install libosmesa6)."
                ) from e
        return self.renderers[key]

    def close(self) -> None:
        for r in self.renderers.values():
            r.close()
        self.renderers.clear()


class SimWorkcell:
    """The simulated workcell of one task (see :func:`make_workcell`).

    Attributes:
        robot: the :class:`SimRobot` (the same object across resets).
        task_name: the current episode's task (for ``multi_skill``: the chosen sub-task).
        config: the simulator configuration.
    """

    def __init__(self, task: str, config: SimConfig | None = None, seed: int = 0, dynamic: bool = False) -> None:
        self.name = check_task_name(task)
        self.config = config or SimConfig()
        if dynamic:  # a copy: the caller's config (shared by the static arms of an experiment) stays as it was
            self.config = replace(self.config, disturbance=replace(self.config.disturbance, enabled=True))
        names = list(SCENE_TASKS) if self.name == "multi_skill" else [self.name]
        self._scenes = {n: _Scene(make_task(n, self.config), self.config) for n in names}
        first = self._scenes[names[0]]
        self.robot = SimRobot(first.model, first.data, self.config)
        self._scene = first
        self._rng = np.random.default_rng(seed)
        _LIVE.add(self)
        self.reset(seed)

    # -- episode --------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start a new randomised episode: objects placed, robot at the mode's base pose + noise, e-stop clear.

        Args:
            seed: seeds this episode (same seed -> identical episode); None draws from the workcell's stream.
        """
        rng = np.random.default_rng(seed) if seed is not None else np.random.default_rng(self._rng.integers(2**63))
        if self.name == "multi_skill":
            choice = choose_episode(rng)
            sub, mode = choice.task, choice.start_mode
        else:
            sub = self.name
            mode = self._scenes[sub].task.mode
        scene = self._scenes[sub]
        self._scene = scene
        self.task_name = sub
        m, d = scene.model, scene.data
        mujoco.mj_resetData(m, d)
        self.robot.substep_hooks.clear()
        self.robot.tick_hooks.clear()
        self.robot.bind(m, d)
        noise = np.radians(self.config.joint_noise_deg)
        q0 = mode_base_joints(mode) + rng.uniform(-noise, noise, 6)
        self.robot.set_joints(q0, gripper=1.0)
        self.robot.set_mode(mode)
        task = scene.task
        task.bind(m, d, self.robot)
        task.randomise(rng)
        mujoco.mj_forward(m, d)
        task.settle()
        d.time = 0.0
        self.disturbance = Disturbance(m, d, self.config.disturbance, task.disturbance_bodies)
        self.disturbance.reset(rng)
        mujoco.mj_forward(m, d)
        self.robot.reset_controller()
        self.robot.substep_hooks.append(self.disturbance)
        self.robot.tick_hooks.append(task.observe)
        task.reset_onsets()
        self.robot.tick_hooks.append(task.track_onsets)

    @property
    def task(self) -> Task:
        """The current episode's task object."""
        return self._scene.task

    @property
    def model(self) -> mujoco.MjModel:
        return self._scene.model

    @property
    def data(self) -> mujoco.MjData:
        return self._scene.data

    @property
    def time(self) -> float:
        """Simulation time since the episode started [s]."""
        return float(self._scene.data.time)

    @property
    def safety_events(self) -> list[SafetyEvent]:
        """Safety events of this episode, in order (the first e-stop one is ``robot.estop_reason``)."""
        return self.robot.events

    @property
    def episode_over(self) -> bool:
        """True once the task succeeded, failed, or the robot is e-stopped."""
        s = self.evaluate()
        return s.success or s.failure is not None or self.robot.estopped

    def evaluate(self) -> TaskStatus:
        """Success and failure flags of the current episode, with the failure events' onset times."""
        status = self.task.evaluate()
        status.onsets = dict(self.task.onsets)
        return status

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Privileged object poses: name -> (position [m] (3,), quaternion xyzw (4,)), base frame."""
        return self.task.object_poses()

    def task_info(self) -> dict:
        """Static facts of the current episode's task (object/target names, grasp height [m], sizes [m])."""
        return self.task.task_info()

    # -- cameras --------------------------------------------------------------------------------------
    def render(self, camera: str = "rear", height: int | None = None, width: int | None = None) -> np.ndarray:
        """Render ``camera`` (``"rear"``: the paper's policy view, ``"front"``: evaluation view, ``"wrist"``:
        eye-in-hand on the flange).

        Returns:
            RGB image, uint8, shape (height, width, 3).
        """
        if camera not in CAMERA_NAMES:
            raise ConfigError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERA_NAMES)}")
        h = int(height or self.config.camera.height)
        w = int(width or self.config.camera.width)
        r = self._scene.renderer(h, w)
        r.update_scene(self._scene.data, camera=camera)
        return r.render()

    def close(self) -> None:
        """Stop the robot and free the renderers (idempotent)."""
        self.robot.stop()
        for s in self._scenes.values():
            s.close()


def make_workcell(task: str, config: SimConfig | None = None, seed: int = 0, dynamic: bool = False) -> SimWorkcell:
    """Build the workcell of ``task`` (``pouring``, ``pick_place`` or ``multi_skill``) and reset it with ``seed``.

    Args:
        task: registry name.
        config: simulator settings (defaults when None).
        seed: seed of the first episode and of the episode stream of later ``reset()`` calls.
        dynamic: enable the scripted disturbance (moves the cup / basket during the episode).
    """
    return SimWorkcell(task, config=config, seed=seed, dynamic=dynamic)
