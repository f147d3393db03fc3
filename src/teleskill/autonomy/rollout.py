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
   with ``alerts`` on and a supervisor, :class:`teleskill.console.alerts.AlertPolicy` buzzes its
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
from dataclasses import dataclass
from typing import Any

import numpy as np

from teleskill.autonomy.config import RolloutConfig
from teleskill.console.alerts import AlertPolicy
from teleskill.constraints import CLIP_NAMES
from teleskill.data.dataset import resize_frames
from teleskill.errors import ConfigError
from teleskill.spaces import null_action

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
        workcell: a :class:`teleskill.sim.SimWorkcell` or :class:`teleskill.autonomy.hardware.HardwareCell`
            (``robot``, ``reset``, ``render``, ``evaluate``, ``safety_events``, ``task_name``).
        policy: a :class:`teleskill.inference.policy.ConservativeSkillPolicy` (``reset``, ``act``,
            ``resume``, ``acknowledge_help``).
        executor: :class:`teleskill.teleop.execute.ActionExecutor` (default config when None).
        supervisor: a :class:`teleskill.operator.supervisor.Supervisor` or
            :class:`teleskill.autonomy.takeover.OperatorTakeover` (``reset``, ``update``, ``device``,
            ``on_help_request``, ``events``; optional ``episode_event``), or None for no human.
        repository: a :class:`teleskill.data.repository.Repository` to record into, or None.
        config: :class:`RolloutConfig`.
        hub: a :class:`teleskill.console.hub.ConsoleHub` (live console), or None.
        teleop_step: the step that turns the supervisor's samples into commands (default config).
        display: a :class:`teleskill.autonomy.display.LiveDisplay` (``update``), or None.
    """

    def __init__(self, workcell: Any, policy: Any, executor: Any = None, supervisor: Any = None,
                 repository: Any = None, config: RolloutConfig | None = None, hub: Any = None,
                 teleop_step: Any = None, display: Any = None):
        from teleskill.teleop.execute import ActionExecutor, ExecutorConfig
        from teleskill.teleop.step import TeleopConfig, TeleopStep

        self.workcell = workcell
        self.policy = policy
        self.executor = executor or ActionExecutor(ExecutorConfig())
        self.supervisor = supervisor
        self.repository = repository
        self.config = config or RolloutConfig()
        self.hub = hub
        self.display = display
        self.teleop_step = teleop_step or TeleopStep(TeleopConfig())
        self.alerts: AlertPolicy | None = None
        if self.config.alerts:
            try:
                self.alerts = AlertPolicy(threshold=self.config.alert_threshold)
            except ValueError as e:
                raise ConfigError(f"rollout.alert_threshold: {e}") from e
        model_cfg = getattr(getattr(policy, "model", None), "cfg", None)
        self.model_size: tuple[int, int] = tuple(getattr(model_cfg, "image_size", self.config.record_size))

    # -- helpers ---------------------------------------------------------------------------------------
    def _images(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        h, w = self.config.record_size
        rec = {self.config.camera: self.workcell.render(camera=self.config.camera, height=h, width=w)}
        for name, (ch, cw) in self.config.record_cameras.items():
            rec[name] = self.workcell.render(camera=name, height=ch, width=cw)
        img = rec[self.config.camera]
        if tuple(img.shape[:2]) != self.model_size:
            img = resize_frames(img[None], self.model_size)[0]
        return img, rec

    def _switch_mode(self, mode: str, mode_sequence: list[str]) -> None:
        from teleskill.constraints import mode_base_joints

        robot = self.workcell.robot
        robot.stop()
        robot.move_j(np.asarray(mode_base_joints(mode), dtype=float), self.config.move_speed, self.config.move_accel)
        robot.set_mode(mode)
        mode_sequence.append(mode)

    def _safety(self) -> list[dict]:
        out = []
        for ev in getattr(self.workcell, "safety_events", []):
            out.append({"kind": str(getattr(ev, "kind", ev)), "time": float(getattr(ev, "time", math.nan)),
                        "detail": str(getattr(ev, "detail", ""))})
        return out

    def _resume_policy(self) -> None:
        """Hand-back: drop the queued skill so the next one is inferred from the current observation."""
        self.policy.resume()

    def _publish(self, t: float, xi_hat: float | None, sf: float | None, controller: str, state: Any,
                 episode: int, round: int, task: str, rec: dict | None = None) -> None:
        if self.display is not None:
            self.display.update(t, xi_hat, sf, controller)
        if self.hub is None:
            return
        self.hub.publish_tick(t, xi_hat, sf, state.mode, float(state.gripper), controller, episode, round, task)
        if rec:
            self.hub.publish_frame(rec[self.config.camera], t)

    # -- the episode -------------------------------------------------------------------------------------
    def run(self, seed: int, *, task: str = "", round: int = 0, metadata: dict | None = None,
            episode_index: int = 0) -> RolloutResult:
        """Reset the workcell with ``seed`` and run one episode; the robot is stopped on every exit path.

        Args:
            seed: episode seed (workcell, policy noise, supervisor).
            task: task name recorded (default: the workcell's current ``task_name``).
            round: shared-autonomy round recorded with the episode.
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
            task = task or getattr(wc, "task_name", "")
            ep = _Episode(self, seed, task, round, metadata or {}, episode_index)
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

    def __init__(self, ro: Rollout, seed: int, task: str, round: int, metadata: dict, index: int) -> None:
        self.ro, self.task, self.round, self.index = ro, task, round, index
        self.robot = ro.workcell.robot
        self.writer = None
        if ro.repository is not None:
            self.writer = ro.repository.begin_episode(task, "autonomous", round=round, seed=seed, metadata=metadata,
                                                      control_hz=1.0 / self.robot.control_period_s)
        self.xi: list[float] = []
        self.xi_hat: list[float] = []
        self.sf: list[float] = []
        self.speed: list[float] = []
        self.actor: list[str] = []
        self.events: list[dict] = []
        self.help: list[HelpRequest] = []
        self.mode_sequence = [self.robot.mode]
        self.n_robot = self.n_corr = self.n_paused = 0
        self.in_control = False
        self.policy_grip: float | None = None  # the policy's last gripper command (0 closed .. 1 open)
        self.help_hold_until: float | None = None
        self.failure: str | None = None
        self.success: bool | None = None
        self.t0 = float(self.robot.state().timestamp)
        self.prev_pos: np.ndarray | None = None
        self.last_ts = -math.inf
        if ro.hub is not None:
            ro.hub.publish_event("episode_start", self.t0, {"seed": seed, "task": task, "episode": index})

    # -- recording ---------------------------------------------------------------------------------------
    def record(self, state: Any, action: np.ndarray, rec: dict, **kw: Any) -> None:
        from teleskill.data.schema import Step

        if self.writer is None:
            return
        ts = time.time()
        if ts <= self.last_ts:
            ts = math.nextafter(self.last_ts, math.inf)
        self.last_ts = ts
        self.writer.append(Step(images=rec, state=state.vector(), action=np.asarray(action, dtype=float),
                                timestamp=ts, sim_time=float(state.timestamp), **kw))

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

    def alert_device(self) -> Any:
        """The device the haptic alerts go to (the supervisor's), or None without alerts or supervisor."""
        if self.ro.alerts is None or self.ro.supervisor is None:
            return None
        return getattr(self.ro.supervisor, "device", None)

    def alert(self, now: float) -> None:
        """Step the haptic alerts with this tick's ``xi_hat`` (NaN when the robot did not plan)."""
        device = self.alert_device()
        if device is not None:
            self.ro.alerts.update(self.xi_hat[-1], now, device)

    def control_tick(self, state: Any, now: float) -> str | None:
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
                ro._resume_policy()
            self.in_control = takeover
            self.help_hold_until = None
        end_event = getattr(sup, "episode_event", None)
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

    def operator_tick(self, state: Any, now: float) -> str | None:
        ro, robot = self.ro, self.robot
        sample = ro.supervisor.device.read(now)
        out = ro.teleop_step.step(sample, state, now)
        rec: dict = {}
        if self.writer is not None or ro.hub is not None:
            _, rec = ro._images()
        if out.mode_request is not None and out.mode_request != robot.mode:
            if out.action is not None:
                self.record(state, out.action, rec, actor="correction", intervention=True,
                            clipped=np.asarray(out.clipped, dtype=bool))
            self._switch(out.mode_request)
        else:
            robot.speed_j(np.asarray(out.qd, dtype=float))
            if out.engaged and out.action is not None:
                self.record(state, out.action, rec, actor="correction", intervention=True,
                            clipped=np.asarray(out.clipped, dtype=bool))
        if out.engaged:
            robot.set_gripper(float(out.gripper_target))
        self.n_corr += 1
        self.trace("correction")
        ro._publish(now, None, None, "operator", state, self.index, self.round, self.task, rec)
        return out.episode_event

    def robot_tick(self, state: Any, now: float) -> None:
        ro, robot = self.ro, self.robot
        img, rec = ro._images()
        ps = ro.policy.act(img, state.vector())
        self.n_robot += 1
        self.trace("robot", ps.xi, ps.xi_hat, ps.speed_factor)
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
            if cmd.mode_request is not None and cmd.mode_request != robot.mode:
                self._switch(cmd.mode_request)
                ro._resume_policy()
            else:
                robot.speed_j(np.asarray(cmd.qd, dtype=float))
            robot.set_gripper(float(cmd.gripper_target))
            self.policy_grip = float(cmd.gripper_target)
        ro._publish(now, ps.xi_hat, ps.speed_factor, "robot", state, self.index, self.round, self.task, rec)

    def _switch(self, mode: str) -> None:
        self.ro._switch_mode(mode, self.mode_sequence)

    def finished(self, end_event: str | None) -> bool:
        """Check the end conditions after a tick; sets success/failure."""
        robot = self.robot
        if getattr(robot, "estopped", False):
            reason = getattr(robot, "estop_reason", None)
            self.success, self.failure = False, str(getattr(reason, "kind", reason) or "emergency_stop")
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
            episode_id=episode_id, source=source, task=self.task,
        )
