"""``teleskill run``: the policy drives, a human (or the simulated expert) supervises and may take over.

:func:`build_session` wires a :class:`teleskill.autonomy.rollout.Rollout` from a :class:`RunConfig`:
the simulated workcell or the real UR3 with its camera, the conservative skill policy of a checkpoint,
the supervisor (``expert``: :class:`teleskill.operator.supervisor.Supervisor`; ``vive``/``keyboard``:
:class:`teleskill.autonomy.takeover.OperatorTakeover`; ``none``), an optional repository, console hub
and live display. :func:`run_episodes` runs the episodes and always closes what it opened; the robot
is stopped on every exit path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from teleskill.autonomy.config import RunConfig
from teleskill.errors import ConfigError


@dataclass
class RunSession:
    """Everything one ``teleskill run`` needs, built by :func:`build_session`.

    Attributes:
        rollout: the episode runner.
        config: the run configuration.
        closers: callables that release the robot, devices and cameras (called by :meth:`close`).
    """

    rollout: Any
    config: RunConfig
    closers: list[Any] = field(default_factory=list)

    def close(self) -> None:
        """Stop the robot and release everything (idempotent, never raises)."""
        try:
            self.rollout.workcell.robot.stop()
        except Exception:  # noqa: BLE001 - closing must go on
            pass
        while self.closers:
            try:
                self.closers.pop()()
            except Exception:  # noqa: BLE001 - closing must go on
                pass


def check_run_config(cfg: RunConfig) -> None:
    """Raise ConfigError for a combination that cannot run (or cannot run safely)."""
    from teleskill.autonomy.cells import CELLS, HARDWARE
    from teleskill.devices.factory import DEVICES

    if cfg.robot not in CELLS:
        raise ConfigError(f"robot {cfg.robot!r}: use one of {CELLS.names()}")
    operators = ("expert", "none", *(d for d in DEVICES.names() if d != "replay"))
    if cfg.operator not in operators:
        raise ConfigError(f"operator {cfg.operator!r}: use one of {operators}")
    if cfg.robot in HARDWARE and cfg.operator in ("expert", "none"):
        raise ConfigError(f"--operator {cfg.operator} cannot supervise the real arm: use --operator vive or keyboard "
                          "(holding the trigger takes over, releasing hands back)")
    if cfg.episodes < 1:
        raise ConfigError(f"episodes must be at least 1, got {cfg.episodes}")
    if cfg.rollout.max_duration_s <= 0:
        raise ConfigError(f"rollout.max_duration_s must be positive, got {cfg.rollout.max_duration_s}")


def load_policy(path: str | Path, cfg: RunConfig, policy_overrides: Sequence[str] = (), control_hz: float = 30.0):
    """The :class:`teleskill.inference.policy.ConservativeSkillPolicy` of checkpoint ``path``.

    ``cfg.inference`` is the base; ``eps`` comes from the checkpoint's calibration unless
    ``policy_overrides`` sets it (e.g. ``["eps=0.002"]``).
    """
    from teleskill.inference.policy import ConservativeSkillPolicy

    return ConservativeSkillPolicy.from_checkpoint(path, overrides=list(policy_overrides), cfg=cfg.inference,
                                                   control_hz=control_hz)


def build_session(cfg: RunConfig, policy: Any, repository: Any = None, hub: Any = None, display: Any = None,
                  workcell_config: Any = None) -> RunSession:
    """Wire the rollout of ``cfg`` around ``policy`` (see the module docstring).

    Args:
        cfg: the run configuration (checked by :func:`check_run_config`).
        policy: a conservative skill policy (:func:`load_policy`).
        repository: record episodes here (None: record nothing).
        hub: a console hub to feed (None: no console).
        display: a :class:`teleskill.autonomy.display.LiveDisplay` (None: none).
        workcell_config: :class:`teleskill.workcell_config.WorkcellConfig` (hardware host, camera,
            VR calibration and trigger threshold, limits, joint-speed clamp; on ``ur3`` also the arm
            model and TCP offset, see :mod:`teleskill.teleop.from_workcell`); defaults when None.

    Raises:
        ConfigError, ConnectionLostError: bad settings, or the robot/camera/device cannot be reached.
    """
    from teleskill.autonomy.cells import HARDWARE, make_cell
    from teleskill.autonomy.rollout import Rollout
    from teleskill.devices.factory import make_device
    from teleskill.teleop.execute import ActionExecutor
    from teleskill.teleop.from_workcell import teleop_config
    from teleskill.teleop.step import TeleopStep
    from teleskill.workcell_config import WorkcellConfig

    check_run_config(cfg)
    wcfg = workcell_config or WorkcellConfig()
    session = RunSession(rollout=None, config=cfg)
    try:
        cell = make_cell(cfg.robot, cfg, wcfg)
        session.closers.append(cell.close)
        tcfg = teleop_config(wcfg, hardware=cfg.robot in HARDWARE)
        supervisor = None
        if cfg.operator == "expert":
            from teleskill.operator.supervisor import Supervisor

            supervisor = Supervisor(cell, factors=cfg.factors, task=cfg.task, config=cfg.supervisor, seed=cfg.seed)
        elif cfg.operator != "none":
            from teleskill.autonomy.takeover import OperatorTakeover, TakeoverConfig

            dev = make_device(cfg.operator, wcfg)
            dev.connect()
            session.closers.append(dev.close)
            # with haptic alerts on, the rollout's AlertPolicy plays the help pattern instead of one pulse
            supervisor = OperatorTakeover(dev, TakeoverConfig(vr=wcfg.vr, help_haptic=not cfg.rollout.alerts))
        session.rollout = Rollout(cell, policy, executor=ActionExecutor(tcfg.executor), supervisor=supervisor,
                                  repository=repository, config=cfg.rollout, hub=hub, teleop_step=TeleopStep(tcfg),
                                  display=display)
    except BaseException:
        session.close()
        raise
    return session


def run_episodes(session: RunSession, round_index: int = 0, on_episode: Any = None) -> list:
    """Run ``config.episodes`` episodes (seeds ``seed + i``); returns their :class:`RolloutResult` list.

    Args:
        session: from :func:`build_session`.
        round_index: shared-autonomy round recorded with each episode.
        on_episode: called with ``(index, result)`` after each episode (progress output).
    """
    cfg = session.config
    results = []
    for i in range(cfg.episodes):
        res = session.rollout.run(cfg.seed + i, round_index=round_index, episode_index=i,
                                  metadata={"csi": cfg.inference.csi, "operator": cfg.operator, "dynamic": cfg.dynamic})
        results.append(res)
        if on_episode is not None:
            on_episode(i, res)
    return results
