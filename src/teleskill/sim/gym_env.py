"""Gymnasium environments over the simulated workcell: ``teleskill/Pouring-v0``, ``teleskill/PickPlace-v0``,
``teleskill/MultiSkill-v0`` (registered on ``import teleskill``, :mod:`teleskill.sim.gym_ids`; this module is
imported by ``gymnasium.make``).

Observation: ``{"image": uint8 (H, W, 3) RGB from the rear camera, "state": float32 (16,)}`` (the paper's
state, :mod:`teleskill.spaces`). Action: the recorded 9-d action (``dpos`` m/s base frame, ``dquat`` xyzw,
``grip`` +1 close / -1 open, ``mode_change`` +1 downward / -1 forward), executed through
:class:`teleskill.teleop.execute.ActionExecutor` (the same constraints and IK as teleoperation); a mode
request runs ``move_j`` to that mode's base pose, then sets the mode. Reward: 1 on success, else 0.
Episodes terminate on success, a failure flag or an emergency stop; they truncate at ``max_steps``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from teleskill.config import Config, num
from teleskill.errors import SafetyStop
from teleskill.sim.config import SimConfig
from teleskill.spaces import ACTION_DIM, STATE_DIM
from teleskill.teleop.tick import apply_command

#: state bounds: joints +-2 pi, TCP within 2 m, quaternion and gripper/mode within +-1 (symmetric).
_STATE_LOW = np.array([-2 * np.pi] * 6 + [-2.0] * 3 + [-1.0] * 4 + [-1.0] * 3, dtype=np.float32)


@dataclass
class EnvConfig(Config):
    """Settings of :class:`WorkcellEnv`.

    Attributes:
        image_size: observation image height = width [px].
        camera: camera of the observation image.
        max_steps: control periods per episode before truncation.
        dynamic: enable the scripted disturbance.
        sim: simulator settings.
    """

    image_size: int = num(64, ge=8, le=1024)
    camera: str = "rear"
    max_steps: int = num(900, ge=1, le=1_000_000)
    dynamic: bool = False
    sim: SimConfig = field(default_factory=SimConfig)


class WorkcellEnv(gym.Env):
    """One task of the workcell as a Gymnasium env (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, task: str = "pouring", config: EnvConfig | None = None, render_mode: str | None = None) -> None:
        from teleskill.sim.workcell import make_workcell
        from teleskill.teleop.execute import ActionExecutor, ExecutorConfig

        self.cfg = config or EnvConfig()
        self.render_mode = render_mode
        self.workcell = make_workcell(task, config=self.cfg.sim, seed=0, dynamic=self.cfg.dynamic)
        self.executor = ActionExecutor(ExecutorConfig(tcp_offset=self.cfg.sim.tcp_offset_m))
        s = self.cfg.image_size
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, shape=(s, s, 3), dtype=np.uint8),
                "state": spaces.Box(_STATE_LOW, -_STATE_LOW, shape=(STATE_DIM,), dtype=np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        self._steps = 0

    def _obs(self) -> dict[str, np.ndarray]:
        s = self.cfg.image_size
        return {
            "image": self.workcell.render(self.cfg.camera, s, s),
            "state": self.workcell.robot.state().vector().astype(np.float32),
        }

    def _info(self) -> dict[str, Any]:
        st = self.workcell.evaluate()
        return {
            "task": self.workcell.task_name,
            "success": st.success,
            "failure": st.failure,
            "flags": st.flags,
            "beads_in_cup": st.beads_in_cup,
            "safety_events": [(e.kind, e.time, e.detail) for e in self.workcell.safety_events],
            "estopped": self.workcell.robot.estopped,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.workcell.reset(int(self.np_random.integers(2**31)))
        self._steps = 0
        return self._obs(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        robot = self.workcell.robot
        cmd = self.executor.command(np.asarray(action, dtype=float), robot.state())
        try:
            apply_command(robot, cmd.qd, cmd.gripper_target, cmd.mode_request)
            robot.sync()
        except SafetyStop:
            robot.stop()  # the e-stop is latched and reported in info; the episode terminates below
        self._steps += 1
        info = self._info()
        terminated = bool(info["success"] or info["failure"] is not None or info["estopped"])
        truncated = self._steps >= self.cfg.max_steps and not terminated
        return self._obs(), float(info["success"]), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.workcell.render("front", 240, 320)
        return None

    def close(self) -> None:
        self.workcell.close()

