"""The real UR3 (CB-series or e-Series) over ur_rtde, with the Robotiq 2F-85 on the URCap socket.

Threads: the caller's loop (``state`` / ``speed_j`` / ``sync`` at ``control_period_s``, e.g. 30 Hz)
only stores the latest joint-velocity command; a background thread runs at the controller's rate
(``initPeriod``/``waitPeriod``, 125 Hz CB-series, 500 Hz e-Series) and forwards it with
``speedJ(qd, accel, 1/rate)``, kicks the RTDE watchdog and watches the connection.

Fail-safe rules:

* a command older than ``command_timeout_s`` is replaced by zero velocity (``speedStop``), so a caller
  that dies (Ctrl-C, exception, frozen loop) leaves the arm still even before ``close()`` runs;
* the thread also stops the arm and exits when the main thread has ended;
* a lost connection (``isConnected`` false or a ``RuntimeError`` from ur_rtde) latches a fault: the
  arm is told ``speedStop``, no further motion command is sent, and every later call raises
  :class:`teleskill.errors.ConnectionLostError` until :meth:`UR3Robot.reconnect` is called explicitly;
* a command that would leave the controller's joint safety limits stops the arm and raises
  :class:`teleskill.errors.SafetyStop`.

Deadlines: ur_rtde's interface constructors wait for the controller without a deadline and hold the
GIL meanwhile (no thread and no Ctrl-C can interrupt them), so :meth:`UR3Robot.connect` first runs the
RTDE handshake of :func:`teleskill.robots.ur_probe.rtde_handshake` within ``connect_timeout_s``: an
address that accepts TCP but never answers RTDE (another device, a half-booted controller) is a
:class:`teleskill.errors.ConnectionLostError` within that time, never a hang. The gripper's requests
each have one deadline (``gripper.timeout_s``); ``move_j`` and ``sync`` poll with deadlines; Ctrl-C
anywhere in ``connect`` releases what was opened (nothing moves) and re-raises.
"""

from __future__ import annotations

import importlib
import math
import threading
import time
from dataclasses import dataclass
from types import ModuleType

import numpy as np
from scipy.spatial.transform import Rotation

from teleskill.config import Config, num
from teleskill.errors import ConfigError, ConnectionLostError, SafetyStop, TeleskillError
from teleskill.kinematics.ur_params import UR_PARAMS
from teleskill.robots.base import Robot, RobotState
from teleskill.robots.robotiq import RobotiqConfig, RobotiqGripper
from teleskill.robots.ur_probe import RTDE_PORT, rtde_handshake

_INSTALL_HINT = "pip install 'teleskill[ur]' (it provides ur_rtde's rtde_control and rtde_receive)"


def _import_rtde() -> tuple[ModuleType, ModuleType]:
    try:
        return importlib.import_module("rtde_control"), importlib.import_module("rtde_receive")
    except ImportError as e:
        raise ConnectionLostError(f"ur_rtde is not installed: {_INSTALL_HINT}") from e


@dataclass
class UR3Config(Config):
    """The UR arm and its controller: the ``[robot]`` section of the workcell file.

    Attributes:
        model: kinematic model name (``ur3``, ``ur3e``).
        host: controller address; empty until set in the workcell file.
        rtde_frequency_hz: RTDE rate [Hz]: 125 on CB-series, 500 on e-Series.
        rtde_port: RTDE port: 30004, the only one ur_rtde connects to (its interfaces take no port), so any
            other value is refused rather than silently ignored.
        dashboard_port: dashboard server port (29999).
        gripper_port: Robotiq URCap socket port (63352).
        tcp_offset: TCP offset along the flange z axis [m] (the paper adds 127 mm).
        command_timeout_s: a ``speed_j`` command older than this [s] is replaced by zero velocity.
        max_joint_speed: clamp on every commanded joint speed [rad/s].
        speedj_accel: joint acceleration passed to ``speedJ`` [rad/s^2].
        watchdog_min_hz: RTDE watchdog rate [Hz]; the controller stops the arm when the host goes silent.
        control_period_s: period of the caller's loop paced by ``Robot.sync`` [s] (1/30 for 30 Hz).
        engage_margin_rad: largest joint difference [rad] accepted when teleoperation or autonomy starts.
        ramp_step_rad: joint step per control tick [rad] of the engage ramp.
        connect_timeout_s: deadline [s] of the RTDE handshake that ``connect`` runs before ur_rtde's own
            (unbounded) connect, and of each ``teleskill doctor`` port conversation.
    """

    model: str = "ur3"
    host: str = ""
    rtde_frequency_hz: float = num(125.0, gt=0.0, le=500.0)
    rtde_port: int = num(30004, ge=1, le=65535)
    dashboard_port: int = num(29999, ge=1, le=65535)
    gripper_port: int = num(63352, ge=1, le=65535)
    tcp_offset: float = num(0.127, ge=0.0, le=1.0)
    command_timeout_s: float = num(0.1, gt=0.0, le=10.0)
    max_joint_speed: float = num(1.0, gt=0.0, le=3.2)
    speedj_accel: float = num(1.2, gt=0.0, le=40.0)
    watchdog_min_hz: float = num(10.0, gt=0.0, le=500.0)
    control_period_s: float = num(1.0 / 30.0, gt=0.0, le=1.0)
    engage_margin_rad: float = num(0.8, gt=0.0, le=6.3)
    ramp_step_rad: float = num(0.01, gt=0.0, le=0.5)
    connect_timeout_s: float = num(1.0, gt=0.0, le=60.0)

    def check(self) -> None:
        if self.model not in UR_PARAMS:
            raise ConfigError(f"robot.model {self.model!r} is not a known arm; valid: {sorted(UR_PARAMS)}")
        if self.rtde_port != RTDE_PORT:
            raise ConfigError(
                f"robot.rtde_port = {self.rtde_port}: ur_rtde connects RTDE to port {RTDE_PORT} only (its "
                f"interfaces take no port); set robot.rtde_port = {RTDE_PORT}, forwarding that port to the controller "
                "if it sits behind a NAT"
            )


class UR3Robot(Robot):
    """A UR arm over RTDE, commanded in joint velocity.

    Args:
        config: the ``[robot]`` section of the workcell file (host, rates, timeouts, TCP offset).
        gripper: the ``[gripper]`` section; ``enabled = false`` runs without a gripper.
    """

    def __init__(self, config: UR3Config | None = None, gripper: RobotiqConfig | None = None) -> None:
        super().__init__()
        self.config = config or UR3Config()
        self.gripper_config = gripper or RobotiqConfig()
        self.control_period_s = self.config.control_period_s
        self._ctrl = None
        self._recv = None
        self._gripper: RobotiqGripper | None = None
        self._gripper_target = 1.0
        self._lock = threading.Lock()  # guards the command fields below
        self._io = threading.RLock()  # serialises calls on the control interface
        self._cmd = np.zeros(6)
        self._cmd_time = -math.inf
        self._accel = self.config.speedj_accel
        self._halted = True  # the last thing sent was a stop (no speedJ in force)
        self._moving = False  # a move_j owns the arm
        self._fault: TeleskillError | None = None
        self._thread: threading.Thread | None = None
        self._quit = threading.Event()
        self._next_tick: float | None = None
        #: number of ``sync`` calls that found the caller's loop already late.
        self.overruns = 0
        #: number of times a stale command was replaced by zero velocity.
        self.stale_stops = 0
        #: the controller's version from the RTDE handshake of the last ``connect``.
        self.controller_version = ""

    # -- lifecycle ---------------------------------------------------------------------------------
    @property
    def where(self) -> str:
        return f"{self.config.host}:{self.config.rtde_port}"

    @property
    def is_connected(self) -> bool:
        return self._ctrl is not None and self._fault is None

    def connect(self) -> None:
        """Connect RTDE (control + receive), set the TCP and watchdog, activate the gripper, start the
        control thread. Idempotent. Raises ConnectionLostError within about ``connect_timeout_s`` (1 s)
        when the controller is unreachable or does not speak RTDE; Ctrl-C releases everything and re-raises."""
        if self._ctrl is not None:
            if self._fault is not None:
                raise self._fault
            return
        if not self.config.host:
            raise ConnectionLostError("no robot host configured: set robot.host in your workcell file")
        rtde_control, rtde_receive = _import_rtde()
        cfg = self.config
        # bounded first: ur_rtde's constructors below would wait forever on a silent peer
        try:
            self.controller_version = rtde_handshake(cfg.host, cfg.rtde_port, cfg.connect_timeout_s)
        except ConnectionLostError as e:
            raise ConnectionLostError(
                f"no UR controller at {self.where}: {e}. Check the robot is powered on and in remote control mode"
            ) from e
        try:
            self._recv = rtde_receive.RTDEReceiveInterface(cfg.host, cfg.rtde_frequency_hz)
            self._ctrl = rtde_control.RTDEControlInterface(cfg.host, cfg.rtde_frequency_hz)
            self._ctrl.setTcp([0.0, 0.0, cfg.tcp_offset, 0.0, 0.0, 0.0])
            if hasattr(self._ctrl, "setWatchdog"):
                self._ctrl.setWatchdog(cfg.watchdog_min_hz)
        except RuntimeError as e:
            self._release()
            raise ConnectionLostError(
                f"cannot reach the UR controller at {self.where} ({e}); check the robot is powered on, in "
                "remote control mode, and that robot.host / robot.rtde_port in your workcell file are right"
            ) from e
        except BaseException:  # Ctrl-C included: nothing was commanded, release what was opened
            self._release()
            raise
        if self.gripper_config.enabled:
            g = self.gripper_config
            self._gripper = RobotiqGripper(
                cfg.host, cfg.gripper_port, g.speed, g.force, g.timeout_s, g.activation_timeout_s
            )
            try:
                self._gripper.activate()
            except BaseException:  # a gripper fault or Ctrl-C: the arm was never commanded
                self._release()
                raise
        self._fault = None
        self._halted = True
        self._cmd_time = -math.inf
        self._quit.clear()
        self._thread = threading.Thread(target=self._control_loop, name="ur-rtde-control", daemon=True)
        self._thread.start()

    def reconnect(self) -> None:
        """Explicitly re-open the connection after a drop (never done silently during motion)."""
        self.close()
        self.connect()

    def close(self) -> None:
        """Stop the arm, stop the control thread and release the connection. Never raises."""
        self._quit.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None
        self.stop()
        self._release()

    def _release(self) -> None:
        ctrl, recv, grip = self._ctrl, self._recv, self._gripper
        self._ctrl = self._recv = self._gripper = None
        for obj, names in ((ctrl, ("stopScript", "disconnect")), (recv, ("disconnect",))):
            for name in names:
                try:
                    if obj is not None and hasattr(obj, name):
                        with self._io:
                            getattr(obj, name)()
                except Exception:  # releasing must never raise
                    pass
        if grip is not None:
            grip.close()

    # -- faults ------------------------------------------------------------------------------------
    def _fail(self, err: TeleskillError) -> TeleskillError:
        """Latch ``err`` (the first fault wins), stop the arm, and return the latched fault."""
        with self._lock:
            if self._fault is None:
                self._fault = err
        self.stop()
        return self._fault

    def _check(self) -> None:
        if self._ctrl is None:
            raise ConnectionLostError(f"UR3 at {self.where} is not connected: call connect() first")
        if self._fault is not None:
            raise self._fault

    def _lost(self, what: str, e: BaseException | None = None) -> ConnectionLostError:
        detail = f" ({e})" if e is not None else ""
        return ConnectionLostError(
            f"connection to the UR controller at {self.where} lost during {what}{detail}; the arm was told to "
            "stop. Check the network cable and the pendant (protective stop?), then call reconnect()"
        )

    # -- the control thread ------------------------------------------------------------------------
    def _control_loop(self) -> None:
        ctrl, recv = self._ctrl, self._recv
        dt = 1.0 / self.config.rtde_frequency_hz
        main = threading.main_thread()
        try:
            while not self._quit.is_set() and self._fault is None:
                if not main.is_alive():
                    break
                with self._io:
                    t0 = ctrl.initPeriod()
                    if not (ctrl.isConnected() and recv.isConnected()):
                        self._fail(self._lost("control"))
                        return
                    with self._lock:
                        qd, stamp, accel, moving = self._cmd, self._cmd_time, self._accel, self._moving
                    if not moving:
                        if time.monotonic() - stamp <= self.config.command_timeout_s:
                            ctrl.speedJ([float(v) for v in qd], accel, dt)
                            self._halted = False
                        elif not self._halted:
                            ctrl.speedStop()
                            self._halted = True
                            self.stale_stops += 1
                    if hasattr(ctrl, "kickWatchdog"):
                        ctrl.kickWatchdog()
                ctrl.waitPeriod(t0)
        except Exception as e:  # any driver error is a lost connection, arm stopped
            self._fail(self._lost("control", e))
        finally:
            if not main.is_alive():
                self.stop()

    # -- sensing -----------------------------------------------------------------------------------
    def state(self) -> RobotState:
        """Joint angles, TCP pose (axis-angle -> quaternion xyzw) and joint speeds from RTDE receive."""
        self._check()
        try:
            q = np.asarray(self._recv.getActualQ(), dtype=float)
            pose = np.asarray(self._recv.getActualTCPPose(), dtype=float)
            qd = np.asarray(self._recv.getActualQd(), dtype=float)
        except RuntimeError as e:
            raise self._fail(self._lost("state", e)) from e
        if q.shape != (6,) or pose.shape != (6,) or not (np.all(np.isfinite(q)) and np.all(np.isfinite(pose))):
            raise self._fail(self._lost(f"state (malformed sample q={q.tolist()}, pose={pose.tolist()})"))
        gripper = self._gripper_target
        if self._gripper is not None:
            try:
                gripper = self._gripper.opening()
            except ConnectionLostError as e:
                raise self._fail(e) from e
        return RobotState(
            q=q,
            tcp_pos=pose[:3].copy(),
            tcp_quat=Rotation.from_rotvec(pose[3:]).as_quat(),
            gripper=gripper,
            mode=self.mode,
            timestamp=time.time(),
            qd=qd,
        )

    # -- commands ----------------------------------------------------------------------------------
    def speed_j(self, qd: np.ndarray, accel: float | None = None) -> None:
        """Store joint velocities ``qd`` [rad/s] (6,) for the control thread (clamped to
        ``max_joint_speed``; non-finite -> zero). ``accel`` [rad/s^2] defaults to ``speedj_accel``."""
        self._check()
        cmd = np.asarray(qd, dtype=float).reshape(-1)
        if cmd.shape != (6,):
            self.stop()
            raise ValueError(f"speed_j needs 6 joint velocities [rad/s], got shape {cmd.shape}")
        if not np.all(np.isfinite(cmd)):
            cmd = np.zeros(6)
        vmax = self.config.max_joint_speed
        cmd = np.clip(cmd, -vmax, vmax)
        if np.any(cmd != 0.0):
            horizon = max(self.config.command_timeout_s, self.control_period_s)
            try:
                q = np.asarray(self._recv.getActualQ(), dtype=float)
                with self._io:
                    ok = self._ctrl.isJointsWithinSafetyLimits([float(v) for v in q + cmd * horizon])
            except RuntimeError as e:
                raise self._fail(self._lost("speed_j", e)) from e
            if not ok:
                self.stop()
                raise SafetyStop(
                    f"joint command {np.round(cmd, 3).tolist()} rad/s would leave the controller's joint "
                    "safety limits; the arm was stopped. Move back inside the limits (e.g. with move_j)"
                )
        with self._lock:
            self._cmd = cmd
            self._cmd_time = time.monotonic()
            self._accel = self.config.speedj_accel if accel is None else float(accel)

    def move_j(self, q: np.ndarray, speed: float = 1.05, accel: float = 1.4) -> None:
        """Joint move to ``q`` [rad] (6,) with ``moveJ`` (speed [rad/s], accel [rad/s^2]); returns when
        the arm has arrived. The move runs asynchronously on the controller so the control thread keeps
        kicking the watchdog and watching the connection; Ctrl-C or any error stops the arm."""
        self._check()
        target = np.asarray(q, dtype=float).reshape(-1)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise ValueError(f"move_j needs 6 finite joint angles [rad], got {target.tolist()}")
        with self._lock:
            self._moving = True
            self._cmd = np.zeros(6)
            self._cmd_time = -math.inf
        try:
            with self._io:
                if not self._ctrl.isJointsWithinSafetyLimits([float(v) for v in target]):
                    raise SafetyStop(
                        f"move_j target {np.round(target, 3).tolist()} rad is outside the controller's joint "
                        "safety limits; choose a reachable configuration"
                    )
                q0 = np.asarray(self._recv.getActualQ(), dtype=float)
                self._halted = True
                ok = self._ctrl.moveJ([float(v) for v in target], float(speed), float(accel), True)
            if ok is False:
                raise SafetyStop(f"the controller refused moveJ to {np.round(target, 3).tolist()} rad")
            budget = float(np.max(np.abs(target - q0))) / speed + 2.0 * speed / accel + 2.0
            deadline = time.monotonic() + budget
            while True:
                self._check()
                q_now = np.asarray(self._recv.getActualQ(), dtype=float)
                qd_now = np.asarray(self._recv.getActualQd(), dtype=float)
                if np.max(np.abs(q_now - target)) < 2e-3 and np.max(np.abs(qd_now)) < 1e-2:
                    break
                if time.monotonic() > deadline:
                    raise SafetyStop(
                        f"move_j did not reach {np.round(target, 3).tolist()} rad within {budget:.1f} s "
                        f"(at {np.round(q_now, 3).tolist()}); the arm was stopped. Check the pendant"
                    )
                time.sleep(1.0 / self.config.rtde_frequency_hz)
        except RuntimeError as e:
            raise self._fail(self._lost("move_j", e)) from e
        except BaseException:
            self.stop()
            raise
        finally:
            with self._lock:
                self._moving = False

    def set_gripper(self, opening: float) -> None:
        """Gripper target, normalised 0 = closed .. 1 = open (clipped). Non-blocking."""
        self._check()
        x = min(max(float(opening), 0.0), 1.0) if math.isfinite(opening) else self._gripper_target
        self._gripper_target = x
        if self._gripper is not None:
            try:
                self._gripper.set_opening(x)
            except ConnectionLostError as e:
                raise self._fail(e) from e

    def stop(self) -> None:
        """Zero joint velocity now (``speedStop``). Never raises."""
        with self._lock:
            self._cmd = np.zeros(6)
            self._cmd_time = -math.inf
        ctrl = self._ctrl
        if ctrl is None:
            return
        try:
            with self._io:
                if self._moving and hasattr(ctrl, "stopJ"):
                    ctrl.stopJ()
                ctrl.speedStop()
                self._halted = True
        except Exception:  # stop must never raise; the watchdog stops the arm anyway
            pass

    def sync(self) -> None:
        """Wait for the next tick of the caller's loop (wall clock, period ``control_period_s``).
        A late caller is not made to catch up: the schedule restarts from now (counted in ``overruns``)."""
        self._check()
        now = time.monotonic()
        if self._next_tick is None or self._next_tick < now - self.control_period_s:
            if self._next_tick is not None:
                self.overruns += 1
            self._next_tick = now
        self._next_tick += self.control_period_s
        while True:
            rest = self._next_tick - time.monotonic()
            if rest <= 0:
                break
            time.sleep(min(rest, 0.01))
            self._check()
        self._check()
