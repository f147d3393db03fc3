"""One shared-autonomy episode (paper Algorithm 2, inner loop): the policy drives, a human may take over.

Each control tick of :meth:`Rollout.run`:

1. if the console asked for a pause, command zero velocity (nothing is recorded; the time cap runs on);
2. ask the supervisor (simulated or a real operator's device) whether it is in control;
3. **operator in control**: its controller sample goes through the teleop step (frames -> constraints
   -> IK -> ``speed_j``) exactly as in teleoperation, and the frame is recorded with actor
   ``correction`` (``intervention = True``);
4. **robot in control**: the conservative skill policy turns the rear camera image and the 16-d state
   into the next 9-d action (MC-dropout uncertainty, skill blending and slow-down inside the policy),
   which :class:`teleskill.teleop.execute.ActionExecutor` turns into joint velocities through the same
   constraints and IK; the frame is recorded with actor ``robot`` and its ``xi``, ``xi_hat`` and
   speed factor. When the policy requests help (xi_hat above a threshold for a dwell time, or a
   policy fault) the robot holds still until the supervisor takes over (without a supervisor: for
   ``help_wait_s``, then it goes on). Each request records its time, the response delay (request ->
   takeover) and its outcome;
   with ``alerts`` on and a supervisor, :class:`teleskill.autonomy.alerts.AlertPolicy` buzzes its
   device (``haptic``) when ``xi_hat`` rises past ``alert_threshold`` and plays the help pattern on a
   help request (the simulated supervisor's device ignores it; the keyboard rings the bell);
5. wait for the next tick; end on task success, task failure, an emergency stop, the operator's menu
   button (hardware) or the time cap.

Episodes with at least one takeover are recorded with source ``correction``, the others
``autonomous``. On hardware there is no evaluator (``workcell.evaluate()`` returns None): success is
unknown (None). Every exit path, an exception in the policy included, stops the robot first.

Hand-back resumes the policy from the current state: the skill queue is cleared (a fresh skill is
inferred from the current observation, the previous skill is kept for blending: the policy's
``resume()``) and, the command being a velocity, nothing jumps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from teleskill.autonomy.alerts import AlertPolicy
from teleskill.autonomy.config import RolloutConfig
from teleskill.cameras.resize import resize_frames
from teleskill.cameras.views import render_views
from teleskill.constraints import CLIP_NAMES
from teleskill.devices.base import Device
from teleskill.errors import ConfigError
from teleskill.protocols import Display, Hub, SkillPolicy, Supervisor, Workcell
from teleskill.robots.base import RobotState
from teleskill.spaces import null_action
from teleskill.teleop.execute import ActionExecutor, ExecutorConfig
from teleskill.teleop.step import TeleopConfig, TeleopStep
from teleskill.teleop.tick import StepClock, apply_command

if TYPE_CHECKING:
    from teleskill.data.repository import Repository

__all__ = ["Rollout", "RolloutConfig", "RolloutResult"]


@dataclass
class HelpRequest:
    """One robot-initiated help request.

    Attributes:
        time: loop time of the request [s].
        xi_hat: normalised uncertainty when it was raised (NaN for a policy fault).
        fault: the policy's fault message, empty for an uncertainty request.
        answered_at: loop time of the takeover that answered it [s], or None.
        outcome: ``"takeover"`` (a human answered), ``"waited"`` (nobody to answer: the robot held
            ``help_wait_s`` and went on) or ``"unanswered"`` (the episode ended first).
    """

    time: float
    xi_hat: float
    fault: str = ""
    answered_at: float | None = None
    outcome: str = "unanswered"

    @property
    def response_delay_s(self) -> float | None:
        """Request -> takeover [s], None when not answered by a takeover."""
        return None if self.answered_at is None else self.answered_at - self.time

    def to_dict(self) -> dict:
        return {"time": self.time, "xi_hat": None if math.isnan(self.xi_hat) else self.xi_hat, "fault": self.fault,
                "answered_at": self.answered_at, "response_delay_s": self.response_delay_s, "outcome": self.outcome}


@dataclass
class RolloutResult:
    """What happened in one episode (the evaluation harness's per-trial record).

    Attributes:
        success: task success as judged by the simulator (None on hardware: no evaluator).
        failure: failure reason (``None`` on success or when unknown): a task failure flag, an
            emergency-stop reason, ``"timeout"``, ``"operator_end"`` or ``"error: ..."``.
        safety_events: list of ``{"kind", "time", "detail"}``.
        duration_s: episode duration [s].
        steps: control ticks run.
        robot_steps / correction_steps / paused_steps: ticks under each controller.
        takeovers / handbacks: event counts.
        help: the robot's help requests (:class:`HelpRequest`).
        mode_sequence: configuration modes visited, in order.
        events: take-over, hand-back, help-request and pause events (``{"time", "kind", "reason"}``).
        xi, xi_hat, speed_factor: per tick (NaN where the robot did not plan/act).
        tcp_speed: TCP speed per tick [m/s] (from successive TCP positions).
        actor: per-tick controller (``robot`` / ``correction`` / ``paused``).
        control_period_s: the loop's tick [s].
        episode_id: repository id when the episode was recorded.
        source: repository source (``correction`` with a takeover, else ``autonomous``).
        task: the (sub-)task of the episode.
        decisions: per skill decision of the policy: ``time`` [s], ``xi_hat``, running ``score`` and every
            uncertainty measure (:mod:`teleskill.inference.measures`) by name.
    """

    success: bool | None
    failure: str | None
    safety_events: list[dict]
    duration_s: float
    steps: int
    robot_steps: int
    correction_steps: int
    paused_steps: int
    takeovers: int
    handbacks: int
    help: list[HelpRequest]
    mode_sequence: list[str]
    events: list[dict]
    xi: list[float]
    xi_hat: list[float]
    speed_factor: list[float]
    tcp_speed: list[float]
    actor: list[str]
    control_period_s: float
    episode_id: Any = None
    source: str = "autonomous"
    task: str = ""
    decisions: list[dict] = field(default_factory=list)

    @property
    def help_requests(self) -> int:
        """Number of robot help requests."""
        return len(self.help)

    @property
    def correction_s(self) -> float:
        """Time under human control [s] (correction ticks x control period)."""
        return self.correction_steps * self.control_period_s

    @property
    def response_delays_s(self) -> list[float]:
        """Request -> takeover delays of the answered help requests [s]."""
        return [d for d in (h.response_delay_s for h in self.help) if d is not None]

    def summary(self) -> dict:
        """The scalar fields (no traces), JSON-friendly."""
        keys = ("success", "failure", "duration_s", "steps", "robot_steps", "correction_steps", "paused_steps",
                "takeovers", "handbacks", "help_requests", "correction_s", "mode_sequence", "episode_id", "source",
                "task")
        out = {k: getattr(self, k) for k in keys}
        out["safety_events"] = self.safety_events
        out["help"] = [h.to_dict() for h in self.help]
        return out


class Rollout:
    """Runs autonomous episodes of ``policy`` on a workcell with an optional supervisor.

    Args:
        workcell: a :class:`teleskill.protocols.Workcell` (the simulator's ``SimWorkcell`` or the real
            arm's :class:`teleskill.autonomy.hardware.HardwareCell`).
        policy: a :class:`teleskill.protocols.SkillPolicy` (``ConservativeSkillPolicy``).
        executor: :class:`teleskill.teleop.execute.ActionExecutor` (default config when None).
        supervisor: a :class:`teleskill.protocols.Supervisor` (the simulated expert or
            :class:`teleskill.autonomy.takeover.OperatorTakeover`), or None for no human.
        repository: a :class:`teleskill.data.repository.Repository` to record into, or None.
        config: :class:`RolloutConfig`.
        hub: a :class:`teleskill.protocols.Hub` (the live console), or None.
        teleop_step: the step that turns the supervisor's samples into commands (default config).
        display: a :class:`teleskill.protocols.Display` (``update``), or None.
    """

    def __init__(self, workcell: Workcell, policy: SkillPolicy, executor: ActionExecutor | None = None,
                 supervisor: Supervisor | None = None, repository: Repository | None = None,
                 config: RolloutConfig | None = None, hub: Hub | None = None, teleop_step: TeleopStep | None = None,
                 display: Display | None = None):
        self.workcell = workcell
        self.policy = policy
        self.executor = executor or ActionExecutor(ExecutorConfig())
        self.supervisor = supervisor
        self.repository = repository
        self.config = config or RolloutConfig()
        if not self.config.camera:  # no checkpoint named it (teleskill.skills.checkpoint.observation_camera)
            self.config = replace(self.config, camera="rear")
        self.hub = hub
        self.display = display
        self.teleop_step = teleop_step or TeleopStep(TeleopConfig())
        self.alerts: AlertPolicy | None = None
        if self.config.alerts:
            try:
                self.alerts = AlertPolicy(threshold=self.config.alert_threshold)
            except ValueError as e:
                raise ConfigError(f"rollout.alert_threshold: {e}") from e
        self.model_size: tuple[int, int] = tuple(policy.image_size)

    # -- helpers ---------------------------------------------------------------------------------------
    def _images(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        h, w = self.config.record_size
        # a view set ("wrist+front") is its views side by side, each h x w (teleskill.cameras.views)
        rec = {self.config.camera: render_views(self.workcell.render, self.config.camera, h, w)}
        for name, (ch, cw) in self.config.record_cameras.items():
            rec[name] = self.workcell.render(camera=name, height=ch, width=cw)
        img = rec[self.config.camera]
        if tuple(img.shape[:2]) != self.model_size:
            img = resize_frames(img[None], self.model_size)[0]
        return img, rec

    def _apply(self, qd: np.ndarray, gripper: float | None, mode_request: str | None,
               mode_sequence: list[str]) -> bool:
        """The one control tick (:func:`teleskill.teleop.tick.apply_command`); logs a mode switch."""
        switched = apply_command(self.workcell.robot, qd, gripper, mode_request, move_speed=self.config.move_speed,
                                 move_accel=self.config.move_accel)
        if switched:
            mode_sequence.append(mode_request)
        return switched

    def _safety(self) -> list[dict]:
        return [{"kind": str(ev.kind), "time": float(ev.time), "detail": str(ev.detail)}
                for ev in self.workcell.safety_events]

    def _resume_policy(self, last_action: np.ndarray | None = None) -> None:
        """Hand-back: drop the queued skill so the next one is inferred from the current observation
        (``last_action``: the human's last recorded action, the policy's history input)."""
        self.policy.resume(last_action)

    def _publish(self, t: float, xi_hat: float | None, sf: float | None, controller: str, state: RobotState,
                 episode: int, round_index: int, task: str, rec: dict | None = None) -> None:
        if self.display is not None:
            self.display.update(t, xi_hat, sf, controller)
        if self.hub is None:
            return
        self.hub.publish_tick(t, xi_hat=xi_hat, speed_factor=sf, mode=state.mode, gripper=float(state.gripper),
                              controller=controller, episode=episode, round_index=round_index, task=task)
        if rec:
            self.hub.publish_frame(rec[self.config.camera], t)

    # -- the episode -------------------------------------------------------------------------------------
    def run(self, seed: int, *, task: str = "", round_index: int = 0, metadata: dict | None = None,
            episode_index: int = 0) -> RolloutResult:
        """Reset the workcell with ``seed`` and run one episode; the robot is stopped on every exit path.

        Args:
            seed: episode seed (workcell, policy noise, supervisor).
            task: task name recorded (default: the workcell's current ``task_name``).
            round_index: shared-autonomy round recorded with the episode.
            metadata: extra episode metadata.
            episode_index: index shown on the console.
        """
        wc = self.workcell
        robot = wc.robot
        period = float(robot.control_period_s)
        try:  # a failing reset, engage check or repository must not leave the arm moving either
            wc.reset(seed)
            self.policy.reset(seed)
            self.teleop_step.reset()
            if self.supervisor is not None:
                self.supervisor.reset(seed)
            if self.alerts is not None:
                self.alerts.reset()
            task = task or wc.task_name
            ep = _Episode(self, seed, task, round_index, metadata or {}, episode_index)
        except BaseException:
            robot.stop()
            raise
        try:
            ep.loop()
        except KeyboardInterrupt:
            robot.stop()
            ep.discard()
            raise
        except Exception as e:  # fail safe: stop first, then report the episode as an error
            robot.stop()
            ep.discard()
            ep.success, ep.failure = False, f"error: {type(e).__name__}: {e}"
        robot.stop()
        return ep.finish(period)


class _Episode:
    """The state of one running episode (the loop body of :meth:`Rollout.run`)."""

    def __init__(self, ro: Rollout, seed: int, task: str, round_index: int, metadata: dict, index: int) -> None:
        self.ro, self.task, self.round, self.index = ro, task, round_index, index
        self.robot = ro.workcell.robot
        self.writer = None
        if ro.repository is not None:
            self.writer = ro.repository.begin_episode(task, "autonomous", round_index=round_index, seed=seed, metadata=metadata,
                                                      control_hz=1.0 / self.robot.control_period_s)
        self.xi: list[float] = []
        self.xi_hat: list[float] = []
        self.sf: list[float] = []
        self.speed: list[float] = []
        self.actor: list[str] = []
        self.events: list[dict] = []
        self.decisions: list[dict] = []  # per skill decision: time [s], running score and every measure
        self.help: list[HelpRequest] = []
        self.mode_sequence = [self.robot.mode]
        self.n_robot = self.n_corr = self.n_paused = 0
        self.in_control = False
        self.last_correction: np.ndarray | None = None  # the human's last recorded action (policy history)
        self.policy_grip: float | None = None  # the policy's last gripper command (0 closed .. 1 open)
        self.help_hold_until: float | None = None
        self.failure: str | None = None
        self.success: bool | None = None
        self.t0 = float(self.robot.state().timestamp)
        self.prev_pos: np.ndarray | None = None
        self.stamp = StepClock(time.time)
        if ro.hub is not None:
            ro.hub.publish_event("episode_start", self.t0, {"seed": seed, "task": task, "episode": index})

    # -- recording ---------------------------------------------------------------------------------------
    def record(self, state: RobotState, action: np.ndarray, rec: dict, **kw: Any) -> None:
        from teleskill.data.schema import Step

        if self.writer is None:
            return
        self.writer.append(Step(images=rec, state=state.vector(), action=np.asarray(action, dtype=float),
                                timestamp=self.stamp(), sim_time=float(state.timestamp), **kw))

    def discard(self) -> None:
        if self.writer is not None:
            self.writer.discard()
            self.writer = None

    def trace(self, actor: str, xi: float = math.nan, xi_hat: float = math.nan, sf: float = math.nan) -> None:
        self.actor.append(actor)
        self.xi.append(float(xi))
        self.xi_hat.append(float(xi_hat))
        self.sf.append(float(sf))

    def event(self, now: float, kind: str, reason: str | None) -> None:
        self.events.append({"time": now, "kind": kind, "reason": reason})
        if self.ro.hub is not None:
            self.ro.hub.publish_event(kind, now, {"reason": reason})

    # -- the loop ----------------------------------------------------------------------------------------
    def loop(self) -> None:
        ro, robot = self.ro, self.robot
        while True:
            state = robot.state()
            now = float(state.timestamp)
            if self.prev_pos is not None:
                self.speed.append(float(np.linalg.norm(state.tcp_pos - self.prev_pos) / robot.control_period_s))
            self.prev_pos = np.array(state.tcp_pos, dtype=float)
            end_event = None
            if ro.hub is not None and ro.hub.paused:
                robot.speed_j(np.zeros(6))
                self.n_paused += 1
                self.trace("paused")
                ro._publish(now, None, None, "paused", state, self.index, self.round, self.task)
            else:
                end_event = self.control_tick(state, now)
                self.alert(now)
            robot.sync()
            if self.finished(end_event):
                return

    def alert_device(self) -> Device | None:
        """The device the haptic alerts go to (the supervisor's), or None without alerts or supervisor."""
        if self.ro.alerts is None or self.ro.supervisor is None:
            return None
        return self.ro.supervisor.device

    def alert(self, now: float) -> None:
        """Step the haptic alerts with this tick's ``xi_hat`` (NaN when the robot did not plan)."""
        device = self.alert_device()
        if device is not None:
            self.ro.alerts.update(self.xi_hat[-1], now, device)

    def control_tick(self, state: RobotState, now: float) -> str | None:
        """One unpaused tick; returns the operator's menu event (``save``/``discard``) or None."""
        ro = self.ro
        sup = ro.supervisor
        decision = sup.update(now) if sup is not None else None
        takeover = bool(decision is not None and decision.takeover)
        if takeover != self.in_control:
            reason = decision.reason if decision is not None else None
            self.event(now, "takeover" if takeover else "handback", reason)
            if takeover:
                if self.policy_grip is not None:  # the operator's grip toggle starts from the policy's command
                    ro.teleop_step.set_gripper_state(self.policy_grip)
                for h in self.help:
                    if h.outcome == "unanswered":
                        h.answered_at, h.outcome = now, "takeover"
            else:
                ro._resume_policy(self.last_correction)
            self.in_control = takeover
            self.help_hold_until = None
        end_event = sup.episode_event if sup is not None else None
        if self.in_control:
            end_event = self.operator_tick(state, now) or end_event
        elif self.help_hold_until is not None:
            self.robot.speed_j(np.zeros(6))
            self.trace("robot")
            self.n_robot += 1
            ro._publish(now, None, 0.0, "robot", state, self.index, self.round, self.task)
            if now >= self.help_hold_until:
                self.help_hold_until = None
                self.help[-1].outcome = "waited"
                ro.policy.acknowledge_help()
        else:
            self.robot_tick(state, now)
        return end_event

    def operator_tick(self, state: RobotState, now: float) -> str | None:
        ro, robot = self.ro, self.robot
        sample = ro.supervisor.device.read(now)
        out = ro.teleop_step.step(sample, state, now)
        rec: dict = {}
        if self.writer is not None or ro.hub is not None:
            _, rec = ro._images()
        switching = out.mode_request is not None and out.mode_request != robot.mode
        if out.action is not None and (switching or out.engaged):
            self.record(state, out.action, rec, actor="correction", intervention=True,
                        clipped=np.asarray(out.clipped, dtype=bool))
            self.last_correction = np.asarray(out.action, dtype=np.float64).copy()
        ro._apply(out.qd, float(out.gripper_target) if out.engaged else None, out.mode_request, self.mode_sequence)
        self.n_corr += 1
        self.trace("correction")
        ro._publish(now, None, None, "operator", state, self.index, self.round, self.task, rec)
        return out.episode_event

    def robot_tick(self, state: RobotState, now: float) -> None:
        ro, robot = self.ro, self.robot
        img, rec = ro._images()
        ps = ro.policy.act(img, state.vector())
        self.n_robot += 1
        self.trace("robot", ps.xi, ps.xi_hat, ps.speed_factor)
        if ps.new_skill and getattr(ps, "measures", None):
            self.decisions.append({"time": now, "xi_hat": ps.xi_hat, "score": ps.score, **ps.measures})
        if ps.help_requested:
            robot.speed_j(np.zeros(6))
            self.help.append(HelpRequest(now, float(ps.xi_hat), ps.fault))
            self.event(now, "help_request", ps.fault or f"xi_hat={ps.xi_hat:.3f}")
            if ro.supervisor is not None:  # hold still until the human takes over
                ro.supervisor.on_help_request(now)
                device = self.alert_device()
                if device is not None:
                    ro.alerts.on_help_request(device, now)
                self.help_hold_until = math.inf
            else:  # nobody to answer: hold a moment, then go on
                self.help_hold_until = now + ro.config.help_wait_s
        else:
            cmd = ro.executor.command(ps.action, state)
            clipped = np.array([cmd.clipped[n] for n in CLIP_NAMES], dtype=bool)
            self.record(state, ps.action, rec, actor="robot", clipped=clipped, xi=ps.xi, xi_hat=ps.xi_hat,
                        speed_factor=ps.speed_factor)
            if ro._apply(cmd.qd, float(cmd.gripper_target), cmd.mode_request, self.mode_sequence):
                ro._resume_policy()
            self.policy_grip = float(cmd.gripper_target)
        ro._publish(now, ps.xi_hat, ps.speed_factor, "robot", state, self.index, self.round, self.task, rec)

    def finished(self, end_event: str | None) -> bool:
        """Check the end conditions after a tick; sets success/failure."""
        robot = self.robot
        if robot.estopped:
            reason = robot.estop_reason
            self.success, self.failure = False, str(reason.kind if reason is not None else "emergency_stop")
            return True
        status = self.ro.workcell.evaluate()
        if status is not None and status.success:
            self.success = True
            return True
        if status is not None and status.failure:
            self.success, self.failure = False, str(status.failure)
            return True
        if end_event is not None:
            self.failure = "operator_end" if status is not None else None
            self.success = False if status is not None else None
            if end_event == "discard":
                self.discard()
            return True
        if float(robot.state().timestamp) - self.t0 >= self.ro.config.max_duration_s:
            self.success, self.failure = (False, "timeout") if status is not None else (None, None)
            return True
        return False

    # -- the end -----------------------------------------------------------------------------------------
    def finish(self, period: float) -> RolloutResult:
        ro, robot = self.ro, self.robot
        st = robot.state()
        duration = float(st.timestamp) - self.t0
        safety = ro._safety()
        takeovers = sum(e["kind"] == "takeover" for e in self.events)
        source = "correction" if takeovers else "autonomous"
        episode_id = None
        if self.writer is not None:
            try:
                _, rec = ro._images()
                last = next((a for a in reversed(self.actor) if a != "paused"), "robot")
                self.record(st, null_action(), rec, done=True, actor=last, intervention=last == "correction")
                self.writer.source = source
                meta = {"failure": self.failure, "safety_events": safety, "events": self.events,
                        "help_requests": [h.to_dict() for h in self.help], "mode_sequence": self.mode_sequence,
                        "takeovers": takeovers, "correction_s": self.n_corr * period}
                episode_id = self.writer.save(success=self.success, metadata=meta)
            except Exception as e:  # noqa: BLE001 - e.g. a step that cannot be stored faithfully, a camera
                self.discard()  # that died at the end: drop the episode rather than keep a doubtful file
                self.failure = self.failure or f"not recorded: {type(e).__name__}: {e}"
        if ro.hub is not None:
            ro.hub.publish_event("episode_end", float(st.timestamp), {"success": self.success, "failure": self.failure})
        return RolloutResult(
            success=self.success, failure=self.failure, safety_events=safety, duration_s=duration,
            steps=len(self.actor), robot_steps=self.n_robot, correction_steps=self.n_corr,
            paused_steps=self.n_paused, takeovers=takeovers,
            handbacks=sum(e["kind"] == "handback" for e in self.events), help=self.help,
            mode_sequence=self.mode_sequence, events=self.events, xi=self.xi, xi_hat=self.xi_hat,
            speed_factor=self.sf, tcp_speed=self.speed, actor=self.actor, control_period_s=period,
            episode_id=episode_id, source=source, task=self.task, decisions=self.decisions,
        )
