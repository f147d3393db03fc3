"""Re-run a recorded episode's actions in the simulator, through the same executor as teleoperation.

The workcell is built with the simulator config, ``dynamic`` flag and seed the episode was recorded with
(episode metadata ``sim``, ``dynamic``), and the executor with its recorded ``teleop.executor`` config
(episodes recorded before these were stored fall back to the defaults, and :attr:`ReplayResult.defaults`
says which). If the recorded start joints differ from the reset pose the arm is first moved there
(``move_j``). Each recorded step then runs through the one control tick
(:func:`teleskill.teleop.tick.apply_command`) exactly like the teleop loop: an engaged step's action goes
through :class:`teleskill.teleop.execute.ActionExecutor` (constraints, IK, joint-speed clamp, or a mode
switch through the mode's base joint pose); a held step (``hold``) commands zero velocity and keeps its
gripper target. Ticks the recording left out (held ticks with the arm at rest, and every held tick of a
schema-1 file) are re-created from the recorded ``sim_time``: before each step the arm holds until the
simulation clock reaches that step's recorded time. The final ``done`` step is not executed (the
session stops the arm there). The arm is stopped on every exit path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.data.repository import Repository
from teleskill.data.schema import state_mode


@dataclass
class ReplayResult:
    """Replayed vs recorded TCP positions [m], shape (T, 3) each, and the video written (if any).

    Attributes:
        defaults: the configs the episode did not store and that were taken at their defaults
            (``"sim"``, ``"executor"``); empty when the replay used exactly the recorded ones.
        gap_ticks: hold ticks inserted to follow the recorded ``sim_time`` (ticks the file does not hold).
        success: the task's success at the end of the replay (the simulator's evaluator).
    """

    recorded_tcp: np.ndarray
    replayed_tcp: np.ndarray
    video: Path | None
    video_frames: int
    defaults: tuple[str, ...] = ()
    gap_ticks: int = 0
    success: bool = False

    @property
    def mean_error_m(self) -> float:
        """Mean distance between replayed and recorded TCP positions [m]."""
        return float(np.linalg.norm(self.recorded_tcp - self.replayed_tcp, axis=1).mean())

    @property
    def max_error_m(self) -> float:
        return float(np.linalg.norm(self.recorded_tcp - self.replayed_tcp, axis=1).max())


def recorded_configs(metadata: dict) -> tuple[Any, Any, float, float, tuple[str, ...]]:
    """The simulator and executor configs an episode was recorded with, from its metadata.

    Returns:
        ``(SimConfig, ExecutorConfig, move_speed [rad/s], move_accel [rad/s^2], defaults)``; ``defaults``
        names the configs the metadata did not hold (taken at their defaults).
    """
    from teleskill.config import from_dict
    from teleskill.sim.config import SimConfig
    from teleskill.teleop.execute import ExecutorConfig
    from teleskill.teleop.tick import SWITCH_ACCEL, SWITCH_SPEED

    defaults = []
    sim = from_dict(SimConfig, metadata["sim"], "sim") if "sim" in metadata else SimConfig()
    if "sim" not in metadata:
        defaults.append("sim")
    teleop = metadata.get("teleop", {})
    if "executor" in teleop:
        executor = from_dict(ExecutorConfig, teleop["executor"], "teleop.executor")
    else:
        executor = ExecutorConfig()
        defaults.append("executor")
    speed = float(teleop.get("move_speed", SWITCH_SPEED))
    accel = float(teleop.get("move_accel", SWITCH_ACCEL))
    return sim, executor, speed, accel, tuple(defaults)


def replay_episode(
    repo: Repository, episode_id: int, video: str | Path | None = None, cameras: tuple[str, ...] = ("rear", "front"),
    video_size: tuple[int, int] = (240, 320), actions: np.ndarray | None = None,
) -> ReplayResult:
    """Replay episode ``episode_id``; with ``video`` write an mp4 of ``cameras`` side by side.

    Args:
        video_size: (height, width) of each camera's frame in the video [px] (even numbers).
        actions: actions (T, 9) to execute in place of the recorded ones, on the recorded ticks (held steps
            stay held), e.g. the demonstration passed through the skill space (the learning ladder).
    """
    from teleskill.data.video import Mp4Writer
    from teleskill.sim.workcell import make_workcell
    from teleskill.teleop.execute import ActionExecutor
    from teleskill.teleop.tick import apply_command

    ep = repo.load(episode_id, cameras=[])
    if actions is not None and np.shape(actions) != ep.action.shape:
        raise ValueError(f"actions must have the episode's shape {ep.action.shape}, got {np.shape(actions)}")
    run_actions = ep.action if actions is None else np.asarray(actions, dtype=float)
    meta = ep.info.metadata
    sim_cfg, exe_cfg, move_speed, move_accel, defaults = recorded_configs(meta)
    wc = make_workcell(ep.info.task, config=sim_cfg, seed=ep.info.seed or 0, dynamic=bool(meta.get("dynamic", False)))
    robot = wc.robot
    executor = ActionExecutor(exe_cfg)
    h, w = video_size
    writer = Mp4Writer(video, ep.info.control_hz, h, w * len(cameras)) if video is not None else None
    replayed = np.empty((len(ep), 3))
    half_period = 0.5 / ep.info.control_hz
    gap_ticks = 0
    try:
        q0 = ep.state[0, 0:6]
        start_mode = state_mode(ep.state[0])
        if np.max(np.abs(robot.state().q - q0)) > 1e-3 or robot.mode != start_mode:
            robot.move_j(q0)
            robot.set_mode(start_mode)
        clock_offset = robot.state().timestamp - ep.sim_time[0]  # NaN when the file has no sim time
        for t, action in enumerate(run_actions):
            target = ep.sim_time[t] + clock_offset
            while np.isfinite(target) and robot.state().timestamp < target - half_period:
                apply_command(robot, np.zeros(6))  # a held tick the recording left out
                robot.sync()
                gap_ticks += 1
            state = robot.state()
            replayed[t] = state.tcp_pos
            if writer is not None:
                writer.write(np.concatenate([wc.render(c, h, w) for c in cameras], axis=1))
            if ep.done[t]:
                break
            cmd = executor.command(action, state)
            if ep.hold[t]:
                apply_command(robot, np.zeros(6), cmd.gripper_target)
            else:
                apply_command(robot, cmd.qd, cmd.gripper_target, cmd.mode_request, move_speed=move_speed,
                              move_accel=move_accel)
            robot.sync()
        replayed[t + 1:] = replayed[t]
        success = bool(wc.evaluate().success)
    finally:
        robot.stop()
        wc.close()
        if writer is not None:
            writer.close()
    return ReplayResult(ep.state[:, 6:9].copy(), replayed, Path(video) if video is not None else None,
                        writer.frames if writer is not None else 0, defaults, gap_ticks, success)
