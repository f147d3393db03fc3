"""The written seams between the parts: what a workcell, a supervisor, a skill policy and a console are.

Each contract here has several implementations, so each is a :class:`typing.Protocol` (structural: an
implementation does not inherit from it). The robot and device interfaces themselves are the abstract
classes :class:`teleskill.robots.base.Robot` and :class:`teleskill.devices.base.Device`.

| protocol | implementations |
|---|---|
| :class:`Workcell` | ``sim.SimWorkcell``, ``autonomy.hardware.HardwareCell``, ``console.standin.StandInWorkcell``, ``evaluation.harness.TimedWorkcell`` |
| :class:`Supervisor` | ``operator.supervisor.Supervisor`` (simulated expert), ``autonomy.takeover.OperatorTakeover`` (a human's device) |
| :class:`SkillPolicy` | ``inference.policy.ConservativeSkillPolicy`` |
| :class:`Hub` | ``console.hub.ConsoleHub`` |
| :class:`Display` | ``autonomy.display.LiveDisplay`` |

Units as everywhere: metres, radians, seconds; images uint8 (H, W, 3) RGB.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from teleskill.devices.base import Device
from teleskill.robots.base import Robot


class TaskVerdict(Protocol):
    """What a task evaluator says about the episode so far (``sim.tasks.base.TaskStatus``)."""

    success: bool
    failure: str | None


class SafetyRecord(Protocol):
    """One safety event of a workcell (``sim.safety.SafetyEvent``): kind, loop time [s], detail."""

    kind: str
    time: float
    detail: str


@runtime_checkable
class Workcell(Protocol):
    """A robot with cameras and (in simulation) a task evaluator: what the control loops drive.

    Attributes:
        robot: the :class:`Robot` of the cell.
        task_name: the task being run (recorded with each episode).
        safety_events: safety events of the current episode, oldest first.
    """

    robot: Robot
    task_name: str
    safety_events: Sequence[SafetyRecord]

    def reset(self, seed: int | None = None) -> Any:
        """Put the cell in a new episode's start state (the arm still, in its start mode)."""
        ...

    def render(self, camera: str = "rear", height: int | None = None, width: int | None = None) -> np.ndarray:
        """The current image of ``camera``, uint8 (height, width, 3) RGB."""
        ...

    def evaluate(self) -> TaskVerdict | None:
        """The task's verdict so far, or None where there is no evaluator (hardware)."""
        ...

    def close(self) -> None:
        """Release what the cell opened (renderers, robot, cameras)."""
        ...


class Decision(Protocol):
    """A supervisor's answer for one tick: is the human in control, and why."""

    takeover: bool
    reason: str | None


@runtime_checkable
class Supervisor(Protocol):
    """A human (or the simulated expert) watching the robot, who may take over.

    Attributes:
        device: the device whose samples drive the arm while the supervisor is in control.
        events: take-over, hand-back and help-request events of the episode.
        episode_event: ``"save"`` / ``"discard"`` when the operator ended the episode with the menu
            button, else None.
    """

    device: Device
    events: list
    episode_event: str | None

    def reset(self, seed: int) -> None:
        """Forget the previous episode."""
        ...

    def update(self, now: float) -> Decision:
        """Whether the supervisor is in control at loop time ``now`` [s]."""
        ...

    def on_help_request(self, t: float, reason: str = "help_request") -> None:
        """The robot asked for help at loop time ``t`` [s]."""
        ...


class PolicyOutput(Protocol):
    """One step of a skill policy (``inference.policy.PolicyStep``)."""

    action: np.ndarray
    xi: float
    xi_hat: float
    speed_factor: float
    help_requested: bool
    fault: str


@runtime_checkable
class SkillPolicy(Protocol):
    """The robot's controller in shared autonomy.

    Attributes:
        image_size: (height, width) [px] of the image the policy expects.
    """

    @property
    def image_size(self) -> tuple[int, int]: ...

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode."""
        ...

    def act(self, image: np.ndarray, state: np.ndarray) -> PolicyOutput:
        """The next 9-d action from a uint8 RGB image and the 16-d state."""
        ...

    def resume(self, last_action: np.ndarray | None = None) -> None:
        """Hand-back: plan a fresh skill from the current observation (``last_action``: the human's last
        executed action (9,), the history input of a prior that has one)."""
        ...

    def acknowledge_help(self) -> None:
        """The help request was seen (nobody answered): go on."""
        ...


class Hub(Protocol):
    """A live console fed by a control loop (``console.hub.ConsoleHub``)."""

    @property
    def paused(self) -> bool:
        """True while the console asks the arm to hold still."""
        ...

    def publish_tick(self, t: float, *, xi_hat: float | None, speed_factor: float | None, mode: str,
                     gripper: float, controller: str, episode: int, round_index: int, task: str) -> None: ...

    def publish_frame(self, image_rgb_uint8: np.ndarray, t: float) -> None: ...

    def publish_event(self, kind: str, t: float, detail: dict | None = None) -> None: ...


class Display(Protocol):
    """A live readout of one rollout (``autonomy.display.LiveDisplay``)."""

    def update(self, t: float, xi_hat: float | None, speed_factor: float | None, controller: str) -> None: ...
