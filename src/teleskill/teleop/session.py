"""The teleoperation session loop (paper Algorithm 1): teleop step, mode switches, episodes, recording.

One :class:`TeleopSession` drives one robot from one device at a fixed control rate. Each
:meth:`TeleopSession.tick`:

1. reads the robot state and the device sample at loop time ``now``;
2. runs the pure teleop step (frames -> constraints -> IK -> ``qd``);
3. records a :class:`teleskill.data.schema.Step` with the camera images (the state *before* the command,
   the 9-d action of this tick) while the operator is engaged, and also on a held tick (the step held:
   released dead man, ``ik_jump``, ...) while the arm still moves (it decelerates through the hold):
   such a step has ``hold = True`` and the hold action (zero dpos, identity rotation, the gripper target
   kept, no mode change), so the episode records every tick of motion with what was commanded. Held
   ticks with the arm at rest are not recorded (nothing moves; ``sim_time`` says how long they lasted),
   and neither are ticks before the episode's first recorded step;
4. switches the configuration mode through its base joint pose (ModeToJoint: ``move_j`` then
   ``robot.set_mode``) when the operator asks for the other mode;
5. commands ``speed_j`` and the gripper, then waits for the next tick (``robot.sync``).

An episode ends when the operator saves (menu short press: a final step with the null action and
``done = 1`` is appended, as Algorithm 1 line 5), discards (menu held), or the optional time cap
passes. The next episode starts from the base pose plus uniform joint noise (sim: ``reset(seed)``;
hardware: reached through the small-step engage ramp, :meth:`TeleopSession.engage`, never a jump).

With a console hub, every tick is published (state, ``operator`` while engaged, else ``idle``) with
episode start/end events and a camera frame now and then; while the hub is paused a tick only
commands zero velocity (no step; recorded as a held tick while the arm still moves).

Fail-safe: any exception inside the loop first stops the robot (zero velocity), discards the
partial episode (never a half-written file) and re-raises as a :class:`TeleskillError` saying
what to do; Ctrl-C stops the robot and discards the episode too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np

from teleskill.cameras.base import Camera
from teleskill.config import Config, num
from teleskill.devices.base import ControllerSample, Device
from teleskill.errors import TeleskillError
from teleskill.protocols import Hub, Workcell
from teleskill.robots.base import Robot, RobotState
from teleskill.spaces import null_action
from teleskill.teleop.status import CadenceReport, LoopCadence, StatusLine
from teleskill.teleop.tick import StepClock, apply_command, switch_mode

if TYPE_CHECKING:
    from teleskill.data.repository import Repository
    from teleskill.teleop.step import TeleopOutput, TeleopStep


class ImageSource(Protocol):
    """Anything that returns the current camera images: name -> uint8 (H, W, 3) RGB."""

    def grab(self) -> dict[str, np.ndarray]: ...


class SimImageSource:
    """Images rendered from a simulated workcell.

    Args:
        workcell: a :class:`teleskill.protocols.Workcell` (``render(camera, height, width)``).
        cameras: camera name -> (height, width) in pixels.
    """

    def __init__(self, workcell: Workcell, cameras: dict[str, tuple[int, int]]):
        self.workcell = workcell
        self.cameras = dict(cameras)

    def grab(self) -> dict[str, np.ndarray]:
        return {name: self.workcell.render(camera=name, height=h, width=w) for name, (h, w) in self.cameras.items()}


class CameraImageSource:
    """Images from :class:`teleskill.cameras.base.Camera` objects (``read() -> Frame`` with ``.image``).

    :meth:`connect` opens every camera before the session's first tick (a missing camera fails then,
    not at the first recorded step); :meth:`close` releases them.
    """

    def __init__(self, cameras: dict[str, Camera]):
        self.cameras = dict(cameras)

    def connect(self) -> None:
        """Open every camera; on a failure the ones already opened are closed and the error re-raised."""
        opened = []
        try:
            for cam in self.cameras.values():
                cam.connect()
                opened.append(cam)
        except BaseException:
            for cam in opened:
                cam.close()
            raise

    def close(self) -> None:
        """Close every camera (cameras' ``close`` is idempotent and does not raise)."""
        for cam in self.cameras.values():
            cam.close()

    def grab(self) -> dict[str, np.ndarray]:
        return {name: cam.read().image for name, cam in self.cameras.items()}


@dataclass
class SessionConfig(Config):
    """Settings of the session loop (the teleop step has its own ``TeleopConfig``).

    Attributes:
        control_hz: control rate [Hz] (30 in the paper).
        max_episode_s: end an episode after this long [s] of loop time, 0 = never (human teleop).
        reset_noise_deg: uniform joint noise at reset, +-this [deg] (the paper's epsilon).
        start_mode: configuration mode of each episode's start pose.
        move_speed: joint speed of mode-switch and reset moves [rad/s].
        move_accel: joint acceleration of those moves [rad/s^2].
        record_images: render/grab camera images at record time.
        source: repository source label of recorded episodes (``teleop``, ``scripted``, ...).
        keep_failed: save episodes the evaluator judged failed (False: discard them).
        status_line: draw the live status line.
        finish_grace_s: a device that reports ``finished`` (a replayed trace at its end) without a menu
            event ends the episode (saved, reason ``device_finished``) after this long [s].
        engage_ramp: on hardware (no ``reset_fn``), bring the arm to each episode's start pose with the
            small-step engage ramp (:func:`teleskill.robots.engage.ramp_to`); False: refuse to start
            when any joint is more than ``engage_margin_rad`` away (then ramp the short rest).
        engage_margin_rad: largest joint difference to the start pose accepted [rad] (after the ramp,
            or before it when ``engage_ramp`` is False).
        ramp_step_rad: joint step per control tick of the engage ramp [rad].
        ramp_tol_rad: the ramp has arrived when every joint is within this of the start pose [rad].
        console_frame_period_s: loop time between two camera frames published to the console [s].
        hold_motion_rad_s: a held tick is recorded (``hold = True``) while some joint's measured speed
            exceeds this [rad/s] (the arm still moves); below it the arm counts as at rest.
    """

    control_hz: float = num(30.0, gt=0.0, le=1000.0)
    max_episode_s: float = num(0.0, ge=0.0, le=86400.0)
    reset_noise_deg: float = num(5.0, ge=0.0, le=180.0)
    start_mode: Literal["forward", "downward"] = "forward"
    move_speed: float = num(1.05, gt=0.0, le=3.2)
    move_accel: float = num(1.4, gt=0.0, le=40.0)
    record_images: bool = True
    source: str = "teleop"
    keep_failed: bool = True
    status_line: bool = True
    finish_grace_s: float = num(1.0, ge=0.0, le=60.0)
    engage_ramp: bool = True
    engage_margin_rad: float = num(0.8, gt=0.0, le=6.3)
    ramp_step_rad: float = num(0.01, gt=0.0, le=0.5)
    ramp_tol_rad: float = num(0.01, gt=0.0, le=0.5)
    console_frame_period_s: float = num(0.2, gt=0.0, le=60.0)
    hold_motion_rad_s: float = num(1e-3, ge=0.0, le=10.0)


@dataclass
class TickResult:
    """What one tick did.

    Attributes:
        output: the teleop step's output (``qd``, ``action``, ``engaged``, ``clipped``, ...).
        state: the robot state the tick started from.
        recorded: a step was appended to the episode (an engaged tick, or a held tick while the arm moved).
        event: ``"save"``, ``"discard"`` or None (from the operator's menu button).
        mode_switched: the robot moved to another configuration mode's base pose this tick.
        paused: the console had paused motion: zero velocity was commanded and the step did not run
            (``output`` is None); a held step was recorded only while the arm still moved.
    """

    output: TeleopOutput | None
    state: RobotState
    recorded: bool = False
    event: str | None = None
    mode_switched: bool = False
    paused: bool = False


@dataclass
class EpisodeResult:
    """How an episode ended.

    Attributes:
        outcome: ``"saved"``, ``"discarded"`` or ``"empty"`` (saved with no recorded step).
        reason: ``"operator"`` (menu), ``"timeout"`` (``max_episode_s``), ``"device_finished"`` or
            ``"failed"`` (discarded by ``keep_failed = False``).
        episode_id: repository id when saved.
        steps: recorded steps (the final done step included).
        success: the task evaluator's verdict (None on hardware).
        duration_s: loop time of the episode [s].
        cadence: the episode's cadence report.
        metadata: what was stored with the episode.
    """

    outcome: str
    reason: str
    episode_id: Any = None
    steps: int = 0
    success: bool | None = None
    duration_s: float = 0.0
    cadence: CadenceReport | None = None
    metadata: dict = field(default_factory=dict)


def hold_action(gripper_target: float) -> np.ndarray:
    """The 9-d action recorded on a held tick: zero dpos, identity rotation, ``grip`` keeping
    ``gripper_target`` (0 = closed .. 1 = open: +1 close below 0.5, else -1 open), no mode change."""
    a = null_action()
    a[7] = 1.0 if gripper_target < 0.5 else -1.0
    return a


def base_pose_with_noise(mode: str, noise_deg: float, rng: np.random.Generator) -> np.ndarray:
    """The mode's base joint pose [rad] (6,) plus uniform noise in +-``noise_deg`` per joint."""
    from teleskill.constraints import mode_base_joints

    return np.asarray(mode_base_joints(mode), dtype=float) + np.deg2rad(rng.uniform(-noise_deg, noise_deg, 6))


class TeleopSession:
    """Algorithm 1: teleoperate ``robot`` from ``device`` and record episodes into ``repository``.

    Args:
        robot: a connected :class:`teleskill.robots.base.Robot` (simulated or real).
        device: the operator's :class:`teleskill.devices.base.Device`.
        camera_source: an :class:`ImageSource`, or None to record no images.
        repository: a :class:`teleskill.data.repository.Repository`, or None to record nothing.
        task: task name stored with the episodes (``pouring``, ``pick_place``, ``multi_skill``).
        config: :class:`SessionConfig`.
        step: the teleop step (default ``TeleopStep(TeleopConfig())``).
        reset_fn: ``reset_fn(seed)`` puts the workcell in a new episode's start state (the simulator's
            ``workcell.reset``); default: ``move_j`` to the base pose plus noise (hardware).
        evaluate_fn: returns ``(success, info_dict)`` of the finished episode (sim ``evaluate``), or None.
        clock: wall clock [s] for step timestamps and cadence.
        hub: a :class:`teleskill.console.hub.ConsoleHub` fed every tick (state, who is in control,
            episode events, camera frames); while it is paused the arm holds still. None: no console.
    """

    def __init__(
        self,
        robot: Robot,
        device: Device,
        camera_source: ImageSource | None,
        repository: Repository | None,
        task: str,
        config: SessionConfig | None = None,
        *,
        step: TeleopStep | None = None,
        reset_fn: Callable[[int | None], None] | None = None,
        evaluate_fn: Callable[[], tuple[bool, dict]] | None = None,
        clock: Callable[[], float] = time.time,
        hub: Hub | None = None,
    ):
        self.robot = robot
        self.device = device
        self.camera_source = camera_source
        self.repository = repository
        self.task = task
        self.config = config or SessionConfig()
        if step is None:
            from teleskill.teleop.step import TeleopConfig, TeleopStep

            step = TeleopStep(TeleopConfig())
        self.step = step
        self.reset_fn = reset_fn
        self.evaluate_fn = evaluate_fn
        self.clock = clock
        self.hub = hub
        self._frame_t = -math.inf
        self._last_images: dict[str, np.ndarray] = {}
        self.cadence = LoopCadence(1.0 / self.config.control_hz)
        self.status = StatusLine(enabled=self.config.status_line)
        self.episode_count = 0
        self.writer: Any = None
        self._steps = 0
        self._stamp = StepClock(clock)
        self._mode_sequence: list[str] = []
        self._gripper_target = 1.0  # the last gripper command (0 = closed .. 1 = open), kept while paused

    # -- episode lifecycle -------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Bring the robot to a new episode's start state (robot still, start mode, gripper open)."""
        self.robot.stop()
        if self.reset_fn is not None:
            self.reset_fn(seed)
        else:
            q = base_pose_with_noise(self.config.start_mode, self.config.reset_noise_deg, np.random.default_rng(seed))
            self.robot.set_gripper(1.0)
            self.engage(q)
            self.robot.set_mode(self.config.start_mode)
        self.step.reset()

    def engage(self, q_start: np.ndarray) -> None:
        """Bring the arm to ``q_start`` [rad] (6,) in small joint steps and confirm it is there.

        Raises:
            SafetyStop: ``engage_ramp`` is False and a joint is more than ``engage_margin_rad`` away,
                or the ramp did not arrive (the arm has been stopped in both cases).
        """
        from teleskill.errors import SafetyStop
        from teleskill.robots.engage import check_engage, ramp_to

        c = self.config
        if not c.engage_ramp:
            try:
                check_engage(self.robot.state().q, q_start, c.engage_margin_rad)
            except SafetyStop as e:
                raise SafetyStop(f"{e}; or allow the engage ramp (teleskill teleop --ramp)") from e
        ramp_to(self.robot, q_start, step_rad=c.ramp_step_rad, tol_rad=c.ramp_tol_rad)
        check_engage(self.robot.state().q, q_start, c.engage_margin_rad)

    def begin_episode(self, seed: int | None = None, metadata: dict | None = None) -> None:
        """Open a new episode writer (nothing is written until a step is recorded)."""
        self._steps = 0
        self._gripper_target = 1.0
        self._mode_sequence = [self.robot.mode]
        self.cadence.reset()
        if self.repository is not None:
            self.writer = self.repository.begin_episode(
                self.task, self.config.source, seed=seed, metadata={**self.recording_config(), **(metadata or {})},
                control_hz=self.config.control_hz,
            )

    def recording_config(self) -> dict[str, Any]:
        """What a replay needs to command the arm as this session did, stored in each episode's metadata:
        ``{"teleop": {"executor": ExecutorConfig as a dict, "move_speed": rad/s, "move_accel": rad/s^2}}``."""
        from teleskill.config import to_dict

        return {"teleop": {"executor": to_dict(self.step.config.executor), "move_speed": self.config.move_speed,
                           "move_accel": self.config.move_accel}}

    def _images(self) -> dict[str, np.ndarray]:
        if self.camera_source is None or not self.config.record_images:
            return {}
        self._last_images = self.camera_source.grab()
        return self._last_images

    def record(self, state: RobotState, action: np.ndarray, *, done: bool = False, clipped=None,
               actor: str = "operator", **extra: Any) -> None:
        """Append one step (images grabbed now) to the open episode; no-op without a repository."""
        if self.writer is None:
            return
        from teleskill.data.schema import Step

        self.writer.append(
            Step(
                images=self._images(),
                state=state.vector(),
                action=np.asarray(action, dtype=float),
                timestamp=self._stamp(),
                done=done,
                actor=actor,
                clipped=np.zeros(6, dtype=bool) if clipped is None else np.asarray(clipped, dtype=bool),
                sim_time=state.timestamp if self.reset_fn is not None else None,
                **extra,
            )
        )
        self._steps += 1

    def finish_episode(self, save: bool, reason: str, extra_metadata: dict | None = None) -> EpisodeResult:
        """Close the open episode: save it (final null-action ``done`` step first) or discard it."""
        self.robot.stop()
        success, info = (None, {})
        if self.evaluate_fn is not None:
            success, info = self.evaluate_fn()
        report = self.cadence.report()
        metadata = {
            "end_reason": reason,
            "mode_sequence": self._mode_sequence,
            **({"evaluation": info} if info else {}),
            **(extra_metadata or {}),
        }
        result = EpisodeResult(outcome="discarded", reason=reason, steps=self._steps, success=success,
                               cadence=report, metadata=metadata)
        if self.writer is None:
            result.outcome = "saved" if save else "discarded"
            return result
        keep = save and self._steps > 0 and (success is not False or self.config.keep_failed)
        if keep:
            self.record(self.robot.state(), null_action(), done=True)
            result.steps = self._steps
        writer, self.writer = self.writer, None
        if save and success is False and not self.config.keep_failed:
            writer.discard()
            result.reason = "failed"
        elif keep:
            result.episode_id = writer.save(success=success, metadata=metadata)
            result.outcome = "saved"
        else:
            writer.discard()
            result.outcome = "empty" if save else "discarded"
        self.episode_count += result.outcome == "saved"
        return result

    def abort(self) -> None:
        """Stop the robot and drop the open episode (never raises)."""
        try:
            self.robot.stop()
        finally:
            writer, self.writer = self.writer, None
            if writer is not None:
                try:
                    writer.discard()
                except Exception:  # noqa: BLE001 - abort must not mask the original error
                    pass

    # -- the loop ------------------------------------------------------------------------------------
    def switch_mode(self, mode: str) -> None:
        """ModeToJoint (:func:`teleskill.teleop.tick.switch_mode`) at the session's move speed, logged."""
        switch_mode(self.robot, mode, self.config.move_speed, self.config.move_accel)
        self._mode_sequence.append(mode)

    def tick(self, sample: ControllerSample | None = None) -> TickResult:
        """One control tick (see the module docstring). Reads the device unless ``sample`` is given.

        While the console hub is paused the tick commands zero velocity and does nothing else.
        """
        self.cadence.tick_start()
        state = self.robot.state()
        now = state.timestamp
        if self.hub is not None and self.hub.paused:
            recorded = self._record_hold(state, self._gripper_target)
            self.robot.speed_j(np.zeros(6))
            self.cadence.tick_done()
            self._publish(state, "paused")
            self.robot.sync()
            return TickResult(output=None, state=state, paused=True, recorded=recorded)
        self._last_images = {}
        if sample is None:
            sample = self.device.read(now)
        out = self.step.step(sample, state, now)
        result = TickResult(output=out, state=state, event=out.episode_event)
        if out.engaged and out.action is not None:
            self.record(state, out.action, clipped=out.clipped)
            result.recorded = True
        else:
            result.recorded = self._record_hold(state, out.gripper_target, out.clipped)
        self._gripper_target = out.gripper_target
        result.mode_switched = apply_command(self.robot, out.qd, out.gripper_target, out.mode_request,
                                             move_speed=self.config.move_speed, move_accel=self.config.move_accel)
        if result.mode_switched:
            self._mode_sequence.append(out.mode_request)
        self.cadence.tick_done()
        self._draw_status(out)
        self._publish(state, "operator" if out.engaged else "idle")
        self.robot.sync()
        return result

    def _record_hold(self, state: RobotState, gripper_target: float, clipped=None) -> bool:
        """Record a held tick (``hold = True``, the hold action) when the episode has begun recording and some
        joint's measured speed is above ``hold_motion_rad_s`` (NaN counts as moving); True when recorded."""
        qd = np.asarray(state.qd, dtype=float)
        if self.writer is None or self._steps == 0 or np.all(np.abs(qd) <= self.config.hold_motion_rad_s):
            return False
        self.record(state, hold_action(gripper_target), clipped=clipped, hold=True)
        return True

    def _publish(self, state: RobotState, controller: str) -> None:
        """Feed the console: one tick, and a camera frame every ``console_frame_period_s``."""
        if self.hub is None:
            return
        t = float(state.timestamp)
        self.hub.publish_tick(t, xi_hat=None, speed_factor=None, mode=self.robot.mode, gripper=float(state.gripper),
                              controller=controller, episode=self.episode_count, round_index=0, task=self.task)
        if self.camera_source is None or t - self._frame_t < self.config.console_frame_period_s:
            return
        images = self._last_images or self.camera_source.grab()
        if images:
            self.hub.publish_frame(next(iter(images.values())), t)
            self._frame_t = t

    def _event(self, kind: str, detail: dict) -> None:
        if self.hub is not None:
            self.hub.publish_event(kind, float(self.robot.state().timestamp), detail)

    def _draw_status(self, out: TeleopOutput) -> None:
        self.status.update(
            StatusLine.format(
                hz=self.cadence.achieved_hz(), late=self.cadence.late_ticks, engaged=bool(out.engaged),
                mode=self.robot.mode, clipped=out.clipped, episode=self.episode_count,
                steps=self._steps, recording=self.writer is not None and bool(out.engaged),
                hold_reason=out.hold_reason,
            )
        )

    def run_episode(self, seed: int | None = None, metadata: dict | None = None) -> EpisodeResult:
        """Reset, then tick until the operator saves or discards (or the time cap passes).

        Raises:
            TeleskillError: after stopping the robot and discarding the episode, when anything in the
                loop failed; KeyboardInterrupt is re-raised after the same clean-up.
        """
        try:
            self.reset(seed)
            self.begin_episode(seed, metadata)
            self._event("episode_start", {"seed": seed, "task": self.task, "episode": self.episode_count})
            t0 = self.robot.state().timestamp
            finished_at: float | None = None
            while True:
                res = self.tick()
                if res.event in ("save", "discard"):
                    out = self.finish_episode(save=res.event == "save", reason="operator")
                    break
                now = self.robot.state().timestamp
                cap = self.config.max_episode_s
                if cap > 0 and now - t0 >= cap:
                    out = self.finish_episode(save=True, reason="timeout")
                    break
                if self.device.finished:
                    finished_at = now if finished_at is None else finished_at
                    if now - finished_at >= self.config.finish_grace_s:
                        out = self.finish_episode(save=True, reason="device_finished")
                        break
            out.duration_s = self.robot.state().timestamp - t0
            self._event("episode_end", {"success": out.success, "failure": None, "outcome": out.outcome})
        except KeyboardInterrupt:
            self.abort()
            self.status.message("interrupted: robot stopped, the open episode was discarded")
            raise
        except TeleskillError:
            self.abort()
            raise
        except Exception as e:
            self.abort()
            raise TeleskillError(
                f"teleop loop failed ({type(e).__name__}: {e}); the robot was stopped and the open episode "
                "discarded. Fix the cause and start the session again."
            ) from e
        if out.cadence is not None:
            self.status.message(f"episode {out.outcome} ({out.reason}, {out.steps} steps); {out.cadence.summary()}")
        return out
