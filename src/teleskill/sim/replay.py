"""Re-run a recorded episode's actions in the simulator, through the same executor as teleoperation.

The workcell is reset with the episode's seed; if the recorded start joints differ from the reset pose
the arm is first moved there (``move_j``). Each recorded action then goes through
:class:`teleskill.teleop.execute.ActionExecutor` (constraints, IK, joint-speed clamp) and the one control
tick (:func:`teleskill.teleop.tick.apply_command`: ``speed_j``, or a mode switch through the mode's base
joint pose), exactly like the teleop loop. The arm is stopped on every exit path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from teleskill.data.repository import Repository
from teleskill.data.schema import state_mode


@dataclass
class ReplayResult:
    """Replayed vs recorded TCP positions [m], shape (T, 3) each, and the video written (if any)."""

    recorded_tcp: np.ndarray
    replayed_tcp: np.ndarray
    video: Path | None
    video_frames: int

    @property
    def mean_error_m(self) -> float:
        """Mean distance between replayed and recorded TCP positions [m]."""
        return float(np.linalg.norm(self.recorded_tcp - self.replayed_tcp, axis=1).mean())

    @property
    def max_error_m(self) -> float:
        return float(np.linalg.norm(self.recorded_tcp - self.replayed_tcp, axis=1).max())


def replay_episode(
    repo: Repository, episode_id: int, video: str | Path | None = None, cameras: tuple[str, ...] = ("rear", "front"),
    video_size: tuple[int, int] = (240, 320),
) -> ReplayResult:
    """Replay episode ``episode_id``; with ``video`` write an mp4 of ``cameras`` side by side.

    Args:
        video_size: (height, width) of each camera's frame in the video [px] (even numbers).
    """
    from teleskill.data.video import Mp4Writer
    from teleskill.sim.workcell import make_workcell
    from teleskill.teleop.execute import ActionExecutor, ExecutorConfig
    from teleskill.teleop.tick import apply_command

    ep = repo.load(episode_id, cameras=[])
    wc = make_workcell(ep.info.task, seed=ep.info.seed or 0)
    robot = wc.robot
    executor = ActionExecutor(ExecutorConfig())
    h, w = video_size
    writer = Mp4Writer(video, ep.info.control_hz, h, w * len(cameras)) if video is not None else None
    replayed = np.empty((len(ep), 3))
    try:
        q0 = ep.state[0, 0:6]
        start_mode = state_mode(ep.state[0])
        if np.max(np.abs(robot.state().q - q0)) > 1e-3 or robot.mode != start_mode:
            robot.move_j(q0)
            robot.set_mode(start_mode)
        for t, action in enumerate(ep.action):
            state = robot.state()
            replayed[t] = state.tcp_pos
            if writer is not None:
                writer.write(np.concatenate([wc.render(c, h, w) for c in cameras], axis=1))
            cmd = executor.command(action, state)
            apply_command(robot, cmd.qd, cmd.gripper_target, cmd.mode_request)
            robot.sync()
    finally:
        robot.stop()
        if writer is not None:
            writer.close()
    return ReplayResult(ep.state[:, 6:9].copy(), replayed, Path(video) if video is not None else None,
                        writer.frames if writer is not None else 0)
