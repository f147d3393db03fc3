"""One shared-autonomy episode (paper Algorithm 2, inner loop): the policy drives, a human may take over.

Each control tick of :meth:`Rollout.run`:

1. if the console asked for a pause, command zero velocity and wait (nothing is recorded);
2. ask the supervisor (simulated or a real operator's device) whether it is in control;
3. **operator in control**: its controller sample goes through the teleop step (frames -> constraints
   -> IK -> ``speed_j``) exactly as in teleoperation, and the frame is recorded with actor
   ``correction`` (``intervention = True``);
4. **robot in control**: the conservative skill policy turns the rear camera image and the 16-d state
   into the next 9-d action (MC-dropout uncertainty, skill blending and slow-down inside the policy),
   which :class:`teleskill.teleop.execute.ActionExecutor` turns into joint velocities through the same
   constraints and IK; the frame is recorded with actor ``robot`` and its ``xi``, ``xi_hat`` and
   speed factor. When the policy requests help (xi_hat above a threshold for a dwell time) the robot
   holds still until the supervisor takes over;
5. wait for the next tick; end on task success, task failure, an emergency stop or the time cap.

Hand-back resumes the policy from the current state: the skill queue is cleared (a fresh skill is
inferred from the current observation, the previous skill is kept for blending) and, the command being
a velocity, nothing jumps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from teleskill.data.dataset import resize_frames
from teleskill.spaces import null_action


@dataclass
class RolloutConfig:
    """Settings of one autonomous episode.

    Attributes:
        max_duration_s: time cap of an episode [s] (simulation or loop time).
        camera: the camera the policy sees.
        record_size: (height, width) at which the policy camera is rendered and recorded [px]; the
            policy's input is this image resized to the model's resolution exactly as in training.
        record_cameras: extra cameras recorded with each step, name -> (height, width) [px].
        help_blocks: when the robot requests help and nobody can answer (no supervisor), hold still
            for ``help_wait_s`` then continue; with a supervisor the robot holds until it takes over.
        help_wait_s: see ``help_blocks`` [s].
        move_speed: joint speed of autonomous mode switches [rad/s].
        move_accel: joint acceleration of those moves [rad/s^2].
    """

    max_duration_s: float = 25.0
    camera: str = "rear"
    record_size: tuple[int, int] = (96, 96)
    record_cameras: dict[str, tuple[int, int]] = field(default_factory=dict)
    help_blocks: bool = True
    help_wait_s: float = 1.0
    move_speed: float = 1.05
    move_accel: float = 1.4


@dataclass
class RolloutResult:
    """What happened in one episode (the evaluation harness's per-trial record).

    Attributes:
        success: task success as judged by the simulator (None on hardware).
        failure: failure reason (``None`` on success): a task failure flag, a safety event kind,
            ``"timeout"`` or ``"error: ..."``.
        safety_events: list of ``{"kind", "time", "detail"}``.
        duration_s: episode duration [s].
        steps: control ticks run.
        robot_steps / correction_steps: ticks under each actor.
        takeovers / handbacks / help_requests: event counts.
        mode_sequence: configuration modes visited, in order.
        events: take-over, hand-back, help-request and pause events (``{"time", "kind", "reason"}``).
        xi, xi_hat, speed_factor: per robot tick (NaN under operator control).
        tcp_speed: TCP speed per tick [m/s] (from successive TCP positions).
        actor: per-tick actor (``robot`` / ``correction`` / ``paused``).
        episode_id: repository id when the episode was recorded.
        task: the (sub-)task of the episode.
    """

    success: bool | None
    failure: str | None
    safety_events: list[dict]
    duration_s: float
    steps: int
    robot_steps: int
    correction_steps: int
    takeovers: int
    handbacks: int
    help_requests: int
    mode_sequence: list[str]
    events: list[dict]
    xi: list[float]
    xi_hat: list[float]
    speed_factor: list[float]
    tcp_speed: list[float]
    actor: list[str]
    episode_id: Any = None
    task: str = ""

    def summary(self) -> dict:
        """The scalar fields (no traces), JSON-friendly."""
        keys = ("success", "failure", "duration_s", "steps", "robot_steps", "correction_steps", "takeovers",
                "handbacks", "help_requests", "mode_sequence", "episode_id", "task")
        out = {k: getattr(self, k) for k in keys}
        out["safety_events"] = self.safety_events
        return out


class Rollout:
    """Runs autonomous episodes of ``policy`` on a simulated workcell with an optional supervisor.

    Args:
        workcell: a :class:`teleskill.sim.SimWorkcell` (``robot``, ``render``, ``evaluate``, ``safety_events``).
        policy: a :class:`teleskill.inference.policy.ConservativeSkillPolicy` (``reset``, ``act``).
        executor: :class:`teleskill.teleop.execute.ActionExecutor` (default config when None).
        supervisor: a :class:`teleskill.operator.supervisor.Supervisor` (``reset``, ``update``, ``device``,
            ``on_help_request``, ``events``) or None for no human.
        repository: a :class:`teleskill.data.repository.Repository` to record into, or None.
        config: :class:`RolloutConfig`.
        hub: a :class:`teleskill.console.hub.ConsoleHub` (live console), or None.
        teleop_step: the step that turns the supervisor's samples into commands (default config).
    """

    def __init__(self, workcell: Any, policy: Any, executor: Any = None, supervisor: Any = None,
                 repository: Any = None, config: RolloutConfig | None = None, hub: Any = None,
                 teleop_step: Any = None):
        from teleskill.teleop.execute import ActionExecutor, ExecutorConfig
        from teleskill.teleop.step import TeleopConfig, TeleopStep

        self.workcell = workcell
        self.policy = policy
        self.executor = executor or ActionExecutor(ExecutorConfig())
        self.supervisor = supervisor
        self.repository = repository
        self.config = config or RolloutConfig()
        self.hub = hub
        self.teleop_step = teleop_step or TeleopStep(TeleopConfig())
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

    # -- the episode -------------------------------------------------------------------------------------
    def run(self, seed: int, *, task: str = "", source: str = "autonomous", round: int = 0,
            metadata: dict | None = None, episode_index: int = 0) -> RolloutResult:
        """Reset the workcell with ``seed`` and run one episode; the robot is stopped on every exit path."""
        from teleskill.data.schema import Step

        wc = self.workcell
        robot = wc.robot
        wc.reset(seed)
        self.policy.reset(seed)
        if hasattr(self.teleop_step, "reset"):
            self.teleop_step.reset()
        if self.supervisor is not None:
            self.supervisor.reset(seed)
        task = task or getattr(wc, "task_name", "")
        writer = None
        if self.repository is not None:
            writer = self.repository.begin_episode(task, source, round=round, seed=seed, metadata=metadata or {},
                                                   control_hz=1.0 / robot.control_period_s)
        xi_l: list[float] = []
        xih_l: list[float] = []
        sf_l: list[float] = []
        spd_l: list[float] = []
        actor_l: list[str] = []
        events: list[dict] = []
        mode_sequence = [robot.mode]
        n_robot = n_corr = 0
        in_control = False
        help_hold_until: float | None = None
        failure: str | None = None
        success: bool | None = None
        t0 = robot.state().timestamp
        prev_pos: np.ndarray | None = None
        last_ts = -math.inf
        episode_id = None
        if self.hub is not None:
            self.hub.publish_event("episode_start", t0, {"seed": seed, "task": task, "episode": episode_index})

        def record(state: Any, action: np.ndarray, rec: dict, **kw: Any) -> None:
            nonlocal last_ts
            if writer is None:
                return
            ts = time.time()
            if ts <= last_ts:
                ts = math.nextafter(last_ts, math.inf)
            last_ts = ts
            writer.append(Step(images=rec, state=state.vector(), action=np.asarray(action, dtype=float),
                               timestamp=ts, sim_time=float(state.timestamp), **kw))

        try:
            while True:
                state = robot.state()
                now = state.timestamp
                if prev_pos is not None:
                    spd_l.append(float(np.linalg.norm(state.tcp_pos - prev_pos) / robot.control_period_s))
                prev_pos = np.array(state.tcp_pos, dtype=float)
                if self.hub is not None and self.hub.paused:
                    robot.speed_j(np.zeros(6))
                    actor_l.append("paused")
                    xi_l.append(math.nan)
                    xih_l.append(math.nan)
                    sf_l.append(math.nan)
                    self._publish(now, None, None, "paused", state, episode_index, round, task)
                    robot.sync()
                    continue
                decision = self.supervisor.update(now) if self.supervisor is not None else None
                takeover = bool(decision is not None and decision.takeover)
                if takeover != in_control:
                    if takeover:
                        events.append({"time": now, "kind": "takeover", "reason": decision.reason})
                    else:
                        events.append({"time": now, "kind": "handback", "reason": decision.reason})
                        self._resume_policy()
                    if self.hub is not None:
                        self.hub.publish_event(events[-1]["kind"], now, {"reason": events[-1]["reason"]})
                    in_control = takeover
                    help_hold_until = None
                if in_control:
                    sample = self.supervisor.device.read(now)
                    out = self.teleop_step.step(sample, state, now)
                    _, rec = self._images() if writer is not None or self.hub is not None else (None, {})
                    if out.engaged and out.action is not None:
                        record(state, out.action, rec, actor="correction", intervention=True, clipped=out.clipped)
                    if out.mode_request is not None and out.mode_request != robot.mode:
                        self._switch_mode(out.mode_request, mode_sequence)
                    else:
                        robot.speed_j(np.asarray(out.qd, dtype=float))
                    if out.gripper_target is not None:
                        robot.set_gripper(float(out.gripper_target))
                    n_corr += 1
                    actor_l.append("correction")
                    xi_l.append(math.nan)
                    xih_l.append(math.nan)
                    sf_l.append(math.nan)
                    self._publish(now, None, None, "operator", state, episode_index, round, task, rec)
                elif help_hold_until is not None:
                    robot.speed_j(np.zeros(6))
                    actor_l.append("robot")
                    xi_l.append(math.nan)
                    xih_l.append(math.nan)
                    sf_l.append(math.nan)
                    if self.supervisor is None and now >= help_hold_until:
                        help_hold_until = None
                        self.policy.acknowledge_help()
                else:
                    img, rec = self._images()
                    ps = self.policy.act(img, state.vector())
                    if ps.help_requested:
                        events.append({"time": now, "kind": "help_request", "reason": f"xi_hat={ps.xi_hat:.3f}"})
                        if self.hub is not None:
                            self.hub.publish_event("help_request", now, {"xi_hat": ps.xi_hat})
                        robot.speed_j(np.zeros(6))
                        if self.supervisor is not None:  # hold still until the human takes over
                            self.supervisor.on_help_request(now)
                            help_hold_until = math.inf
                        elif self.config.help_blocks:  # nobody to answer: hold a moment, then go on
                            help_hold_until = now + self.config.help_wait_s
                        else:
                            self.policy.acknowledge_help()
                    else:
                        cmd = self.executor.command(ps.action, state)
                        record(state, ps.action, rec, actor="robot", clipped=cmd.clipped, xi=ps.xi,
                               xi_hat=ps.xi_hat, speed_factor=ps.speed_factor)
                        if cmd.mode_request is not None and cmd.mode_request != robot.mode:
                            self._switch_mode(cmd.mode_request, mode_sequence)
                            self._resume_policy()
                        else:
                            robot.speed_j(np.asarray(cmd.qd, dtype=float))
                        if cmd.gripper_target is not None:
                            robot.set_gripper(float(cmd.gripper_target))
                    n_robot += 1
                    actor_l.append("robot")
                    xi_l.append(float(ps.xi))
                    xih_l.append(float(ps.xi_hat))
                    sf_l.append(float(ps.speed_factor))
                    self._publish(now, ps.xi_hat, ps.speed_factor, "robot", state, episode_index, round, task, rec)
                robot.sync()
                status = wc.evaluate()
                if getattr(robot, "estopped", False):
                    failure = str(getattr(robot, "estop_reason", None) or "emergency_stop")
                    success = False
                    break
                if status.success:
                    success = True
                    break
                if status.failure:
                    success, failure = False, str(status.failure)
                    break
                if robot.state().timestamp - t0 >= self.config.max_duration_s:
                    success, failure = False, "timeout"
                    break
        except KeyboardInterrupt:
            robot.stop()
            if writer is not None:
                writer.discard()
            raise
        except Exception as e:  # fail safe: stop first, then report the episode as an error
            robot.stop()
            if writer is not None:
                writer.discard()
                writer = None
            success, failure = False, f"error: {type(e).__name__}: {e}"
        robot.stop()
        duration = robot.state().timestamp - t0
        safety = self._safety()
        if writer is not None:
            st = robot.state()
            _, rec = self._images()
            record(st, null_action(), rec, done=True, actor=actor_l[-1] if actor_l and actor_l[-1] != "paused" else "robot")
            meta = {"failure": failure, "safety_events": safety, "events": events, "mode_sequence": mode_sequence,
                    "takeovers": sum(e["kind"] == "takeover" for e in events)}
            episode_id = writer.save(success=success, metadata=meta)
        if self.hub is not None:
            self.hub.publish_event("episode_end", robot.state().timestamp, {"success": success, "failure": failure})
        return RolloutResult(
            success=success, failure=failure, safety_events=safety, duration_s=float(duration),
            steps=len(actor_l), robot_steps=n_robot, correction_steps=n_corr,
            takeovers=sum(e["kind"] == "takeover" for e in events),
            handbacks=sum(e["kind"] == "handback" for e in events),
            help_requests=sum(e["kind"] == "help_request" for e in events),
            mode_sequence=mode_sequence, events=events, xi=xi_l, xi_hat=xih_l, speed_factor=sf_l,
            tcp_speed=spd_l, actor=actor_l, episode_id=episode_id, task=task,
        )

    def _resume_policy(self) -> None:
        """Hand-back: drop the queued skill so the next one is inferred from the current observation."""
        if hasattr(self.policy, "resume"):
            self.policy.resume()
        else:
            self.policy.reset()
        self.policy.acknowledge_help()

    def _publish(self, t: float, xi_hat: float | None, sf: float | None, controller: str, state: Any,
                 episode: int, round: int, task: str, rec: dict | None = None) -> None:
        if self.hub is None:
            return
        self.hub.publish_tick(t, xi_hat, sf, state.mode, float(state.gripper), controller, episode, round, task)
        if rec:
            self.hub.publish_frame(rec[self.config.camera], t)
