"""The real workcell in the shape :class:`teleskill.autonomy.rollout.Rollout` expects from a simulator.

:class:`HardwareCell` pairs a :class:`teleskill.robots.base.Robot` (the UR3) with the policy's camera.
There is no task evaluator on hardware: :meth:`HardwareCell.evaluate` returns None, so an episode's
success is unknown and it ends on the time cap or the operator's menu button. :meth:`HardwareCell.reset`
is the safe engagement before autonomous execution: the arm is brought to the base pose of its
current configuration mode in small joint steps (:func:`teleskill.robots.engage.ramp_to`), then
:func:`teleskill.robots.engage.check_engage` confirms it is there before the policy may drive.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from teleskill.errors import ConfigError
from teleskill.robots.base import Robot


class HardwareCell:
    """A real robot and camera as a rollout workcell.

    Args:
        robot: the connected robot.
        cameras: camera name -> :class:`teleskill.cameras.base.Camera` (connected), e.g. ``{"rear": cam}``.
        task: the task being run (recorded with each episode).
        engage_margin_rad: largest joint difference to the base pose accepted after the ramp [rad].
        ramp_step_rad: joint step per control tick of the ramp [rad].
        ramp_tol_rad: the ramp has arrived when every joint is within this of the base pose [rad].
    """

    def __init__(self, robot: Robot, cameras: dict[str, Any], task: str, engage_margin_rad: float = 0.8,
                 ramp_step_rad: float = 0.01, ramp_tol_rad: float = 0.01) -> None:
        self.robot = robot
        self.cameras = cameras
        self.task_name = task
        self.engage_margin_rad = engage_margin_rad
        self.ramp_step_rad = ramp_step_rad
        self.ramp_tol_rad = ramp_tol_rad
        self.safety_events: list = []

    def reset(self, seed: int | None = None) -> None:
        """Ramp to the current mode's base pose and check engagement (``seed`` is unused on hardware).

        Raises:
            SafetyStop: the arm did not reach the base pose (it has been stopped).
        """
        from teleskill.constraints import mode_base_joints
        from teleskill.robots.engage import check_engage, ramp_to

        del seed
        q0 = np.asarray(mode_base_joints(self.robot.mode), dtype=float)
        ramp_to(self.robot, q0, step_rad=self.ramp_step_rad, tol_rad=self.ramp_tol_rad)
        check_engage(self.robot.state().q, q0, self.engage_margin_rad)

    def render(self, camera: str = "rear", height: int | None = None, width: int | None = None) -> np.ndarray:
        """The latest frame of ``camera``, resized to (height, width) [px]; uint8 RGB (H, W, 3)."""
        from teleskill.cameras.resize import resize_frames

        if camera not in self.cameras:
            raise ConfigError(f"no camera {camera!r} on this workcell; configured: {sorted(self.cameras)}")
        img = np.asarray(self.cameras[camera].read().image)
        if height is None or width is None:
            return img
        return resize_frames(img[None], (int(height), int(width)))[0]

    def evaluate(self) -> None:
        """No task evaluator on hardware: success is unknown."""
        return None

    def close(self) -> None:
        """Release the cameras, then the robot (idempotent; closing never raises)."""
        for cam in self.cameras.values():
            cam.close()
        self.robot.close()
