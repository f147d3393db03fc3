"""A built-in simulated run that feeds a :class:`~teleskill.console.hub.ConsoleHub` (``teleskill console --demo``).

Each control tick (``robot.control_period_s``, 1/30 s) it reads :attr:`ConsoleHub.paused`, commands
either zero joint velocity (paused) or a scripted sinusoidal joint-velocity pattern, steps the robot
(``sync``), and publishes a tick; every few ticks it renders and publishes a camera frame. A synthetic
uncertainty trace with one rising section per episode crosses the help threshold, which publishes a
``help_request``; the simulated operator then takes over and hands back. This is the same loop shape
the shared-autonomy loop uses, so it doubles as the integration example.

The workcell is :func:`teleskill.sim.make_workcell` when the simulator is importable, otherwise the
kinematic :class:`~teleskill.console.standin.StandInWorkcell`.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from teleskill.autonomy.alerts import AlertPolicy
from teleskill.config import Config, num
from teleskill.console.hub import ConsoleHub
from teleskill.devices.base import Device
from teleskill.protocols import Workcell
from teleskill.teleop.tick import apply_command

log = logging.getLogger(__name__)


@dataclass
class FeederConfig(Config):
    """The scripted demo run.

    Attributes:
        task: a :mod:`teleskill.sim` task name (``pouring``, ``pick_place``, ``multi_skill``).
        seed: workcell seed.
        use_sim: use :mod:`teleskill.sim` when importable (False: always the kinematic stand-in).
        realtime: pace ticks against the wall clock (False: as fast as the CPU allows).
        episode_s: length of one scripted episode [s].
        episodes: episodes to run (0: until :meth:`DemoFeeder.stop`).
        frame_period_s: control-loop time between two published camera frames [s] (rendering the
            MuJoCo scene costs ~0.1 s on the CPU, so the demo shows ~5 frames per simulated second).
        frame_height, frame_width: rendered frame size [px].
        camera: camera name passed to ``render``.
        help_threshold: ``xi_hat`` above which the robot asks for help.
        rise_at: start of the rising uncertainty section, as a fraction of the episode.
        takeover_delay_s: time from the help request to the operator's takeover [s].
        operator_s: how long the operator keeps control before handing back [s].
        joint_speed: amplitude of the scripted joint velocities [rad/s].
        round: DAgger round number shown on the console.
    """

    task: str = "pouring"
    seed: int = num(0, ge=0)
    use_sim: bool = True
    realtime: bool = True
    episode_s: float = num(12.0, gt=0.0, le=3600.0)
    episodes: int = num(0, ge=0)
    frame_period_s: float = num(0.2, gt=0.0, le=60.0)
    frame_height: int = num(240, ge=16, le=4096)
    frame_width: int = num(320, ge=16, le=4096)
    camera: str = "rear"
    help_threshold: float = num(0.6, ge=0.0, le=1.0)
    rise_at: float = num(0.35, ge=0.0, le=1.0)
    takeover_delay_s: float = num(0.8, ge=0.0, le=60.0)
    operator_s: float = num(2.0, gt=0.0, le=600.0)
    joint_speed: float = num(0.25, ge=0.0, le=3.2)
    round: int = num(0, ge=0)


def make_demo_workcell(task: str, seed: int, use_sim: bool = True) -> Workcell:
    """The MuJoCo workcell when :mod:`teleskill.sim` imports, else the kinematic stand-in."""
    if use_sim:
        try:
            from teleskill.sim import make_workcell
        except ImportError as e:
            log.info("console demo: simulator not importable (%s); using the kinematic stand-in", e)
        else:
            return make_workcell(task, seed=seed)
    from teleskill.console.standin import StandInWorkcell

    return StandInWorkcell(task=task, seed=seed)


class DemoFeeder:
    """Runs the scripted demo loop against a workcell and a hub.

    Attributes:
        commands: recent ``(wall_time [s], t [s], qd (6,) [rad/s], paused_seen)`` per tick, newest last:
            the joint velocity commanded each tick and whether the loop saw the pause flag.
        error: the exception that stopped the loop, if any (the robot was stopped first).
    """

    def __init__(
        self,
        hub: ConsoleHub,
        config: FeederConfig | None = None,
        workcell: Workcell | None = None,
        alerts: AlertPolicy | None = None,
        device: Device | None = None,
    ) -> None:
        self.hub = hub
        self.config = config or FeederConfig()
        self._owns_workcell = workcell is None
        self.workcell = workcell or make_demo_workcell(self.config.task, self.config.seed, self.config.use_sim)
        self.robot = self.workcell.robot
        self.alerts = alerts
        self.device = device
        self.commands: collections.deque[tuple[float, float, np.ndarray, bool]] = collections.deque(maxlen=4096)
        self.error: BaseException | None = None
        self.ticks = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rng = np.random.default_rng(self.config.seed)
        self._phase = self._rng.uniform(0, 2 * math.pi, 6)

    # -- the scripted signals ----------------------------------------------------------------------
    def xi_hat(self, tau: float) -> float:
        """Synthetic normalised uncertainty at episode time ``tau`` [s]: a low baseline with one bump."""
        c = self.config
        centre = (c.rise_at + 0.12) * c.episode_s
        width = 0.08 * c.episode_s
        base = 0.12 + 0.04 * math.sin(1.3 * tau) + float(self._rng.normal(0.0, 0.015))
        bump = 0.72 * math.exp(-(((tau - centre) / width) ** 2))
        return float(np.clip(base + bump, 0.0, 1.0))

    def pattern(self, t: float, operator: bool) -> np.ndarray:
        """Scripted joint velocities [rad/s] (6,) at time ``t`` [s]; a different rhythm for the operator."""
        w = 0.9 if operator else 0.5
        return self.config.joint_speed * np.sin(w * t + self._phase)

    # -- the loop ----------------------------------------------------------------------------------
    def run(self, max_ticks: int | None = None) -> None:
        """Run the loop in this thread until :meth:`stop`, ``max_ticks`` or the configured episodes end.

        Never leaves the robot moving: on any error it commands zero velocity, records :attr:`error`
        and returns.
        """
        c = self.config
        dt = self.robot.control_period_s
        self.robot.connect()
        episode, tau, t = 0, 0.0, 0.0
        helped_at: float | None = None
        takeover_at: float | None = None
        controller = "robot"
        last_frame_t = -math.inf
        next_wall = time.monotonic()
        self.hub.publish_event("episode_start", t, {"episode": episode, "task": c.task})
        try:
            while not self._stop.is_set() and (max_ticks is None or self.ticks < max_ticks):
                paused = self.hub.paused
                operator = controller == "operator"
                qd = np.zeros(6) if paused else self.pattern(t, operator)
                apply_command(self.robot, qd)
                self.commands.append((time.time(), t, qd.copy(), paused))
                self.robot.sync()
                t += dt
                self.ticks += 1
                xi = self.xi_hat(tau)
                if not paused:
                    tau += dt
                    if helped_at is None and xi > c.help_threshold and controller == "robot":
                        helped_at = tau
                        self.hub.publish_event("help_request", t, {"xi_hat": xi, "threshold": c.help_threshold})
                        if self.alerts is not None and self.device is not None:
                            self.alerts.on_help_request(self.device, t)
                    if helped_at is not None and takeover_at is None and tau - helped_at >= c.takeover_delay_s:
                        takeover_at, controller = tau, "operator"
                        self.hub.publish_event("takeover", t, {"source": "simulated operator"})
                    if controller == "operator" and tau - takeover_at >= c.operator_s:
                        controller = "robot"
                        self.hub.publish_event("handback", t, {"source": "simulated operator"})
                if self.alerts is not None and self.device is not None:
                    self.alerts.update(xi, t, self.device)
                shown = "paused" if paused else controller
                speed = None if paused or controller == "operator" else 1.0 / (1.0 + xi)
                state = self.robot.state()
                self.hub.publish_tick(t, xi_hat=xi, speed_factor=speed, mode=state.mode, gripper=state.gripper,
                                      controller=shown, episode=episode, round_index=c.round, task=c.task)
                if t - last_frame_t >= c.frame_period_s - 1e-9:
                    last_frame_t = t
                    self.hub.publish_frame(self.workcell.render(c.camera, c.frame_height, c.frame_width), t)
                if tau >= c.episode_s:
                    success = episode % 3 != 2
                    detail = {"episode": episode, "success": success, "failure": None if success else "bottle fallen"}
                    self.hub.publish_event("episode_end", t, detail)
                    episode += 1
                    if c.episodes and episode >= c.episodes:
                        break
                    tau, helped_at, takeover_at, controller = 0.0, None, None, "robot"
                    if self.alerts is not None:
                        self.alerts.reset()
                    self.hub.publish_event("episode_start", t, {"episode": episode, "task": c.task})
                if c.realtime:
                    next_wall += dt
                    delay = next_wall - time.monotonic()
                    if delay > 0:
                        self._stop.wait(delay)
                    else:
                        next_wall = time.monotonic()  # behind schedule: do not try to catch up in a burst
        except Exception as e:
            self.robot.stop()
            self.error = e
            log.error("console demo loop stopped: %s (robot commanded to zero velocity)", e)
        finally:
            self.robot.stop()
            if self._owns_workcell:
                self.workcell.close()  # frees its renderers in the thread that made their GL context

    def start(self, max_ticks: int | None = None) -> DemoFeeder:
        """Run :meth:`run` in a daemon thread; returns self."""
        self._thread = threading.Thread(target=self.run, args=(max_ticks,), name="console-demo", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Ask the loop to end and wait for it (the robot ends at zero velocity)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
