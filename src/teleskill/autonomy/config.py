"""Typed configurations of the shared-autonomy loop: one episode, ``teleskill run`` and ``teleskill sap``.

Every field has a working default; the CLI verbs apply ``--set key=value`` overrides on top (dotted
keys address the nested sections, e.g. ``rollout.max_duration_s=10``, ``inference.help_threshold=0.6``,
``sim.pick_place.fruit_x=[0.3, 0.34]`` or ``workcell.robot.host=ur3.local``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from teleskill.config import Config, num
from teleskill.errors import ConfigError
from teleskill.inference.config import InferenceConfig
from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.supervisor import SupervisorConfig
from teleskill.sim.config import SimConfig
from teleskill.skills.config import TrainConfig
from teleskill.workcell_config import WorkcellConfig


@dataclass
class RolloutConfig(Config):
    """Settings of one autonomous episode.

    Attributes:
        max_duration_s: time cap of an episode [s] (simulation time in the simulator, loop time on hardware).
        camera: the camera the policy sees; empty = the checkpoint's (:meth:`RunConfig.for_checkpoint`).
        allow_camera_mismatch: run a checkpoint on a camera other than the one it was trained on.
        record_size: (height, width) at which the policy camera is rendered and recorded [px]; the
            policy's input is this image resized to the model's resolution exactly as in training.
        record_cameras: extra cameras recorded with each step, name -> (height, width) [px].
        help_wait_s: when the robot requests help and nobody can answer (no supervisor), it holds
            still this long [s] and then continues; with a supervisor it holds until the takeover.
        move_speed: joint speed of autonomous mode switches [rad/s].
        move_accel: joint acceleration of those moves [rad/s^2].
        alerts: buzz the supervisor's device (:class:`teleskill.autonomy.alerts.AlertPolicy`): one pulse
            when ``xi_hat`` rises past ``alert_threshold``, the help pattern on a help request.
        alert_threshold: normalised uncertainty ``xi_hat`` (0..1, exclusive) whose upward crossing buzzes.
    """

    max_duration_s: float = num(25.0, gt=0.0, le=86400.0)
    camera: str = ""
    allow_camera_mismatch: bool = False
    record_size: tuple[int, int] = num((96, 96), ge=8, le=4096)
    record_cameras: dict[str, tuple[int, int]] = num({}, ge=8, le=4096)
    help_wait_s: float = num(1.0, ge=0.0, le=3600.0)
    move_speed: float = num(1.05, gt=0.0, le=3.2)
    move_accel: float = num(1.4, gt=0.0, le=40.0)
    alerts: bool = True
    alert_threshold: float = num(0.5, gt=0.0, lt=1.0)


@dataclass
class RunConfig(Config):
    """``teleskill run``: autonomous episodes with a human (or the simulated supervisor) in the loop.

    Attributes:
        task: ``pouring``, ``pick_place`` or ``multi_skill``.
        robot: ``sim`` (MuJoCo workcell) or ``ur3`` (the real arm; workcell TOML for host and camera).
        operator: ``expert`` (simulated supervisor, sim only), ``vive``, ``keyboard`` or ``none``.
        episodes: episodes to run (episode i uses seed ``seed + i``).
        seed: seed of the first episode.
        dynamic: moving-object disturbances in the simulator.
        display: print the live xi_hat / speed-factor sparkline (and log to rerun when installed).
        rollout: per-episode settings.
        inference: conservative skill inference settings (``csi``, ``k``, ``help_*``; ``eps`` from
            the checkpoint's calibration unless set here).
        supervisor: the simulated supervisor's hazard thresholds.
        factors: the simulated supervisor's human factors (its reaction delay).
        sim: simulator settings (``--set sim.pick_place.fruit_x=[0.3, 0.34]``).
        workcell: the real workcell (``robot: ur3``): host, camera, VR calibration, limits; ``--workcell FILE``
            loads it, ``--set workcell.robot.host=NAME`` overrides one field.
    """

    task: str = "pouring"
    robot: str = "sim"
    operator: str = "expert"
    episodes: int = num(1, ge=1, le=1_000_000)
    seed: int = num(0, ge=0)
    dynamic: bool = False
    display: bool = True
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    factors: HumanFactors = field(default_factory=HumanFactors)
    sim: SimConfig = field(default_factory=SimConfig)
    workcell: WorkcellConfig = field(default_factory=WorkcellConfig)

    def for_checkpoint(self, policy: str | Path) -> RunConfig:
        """This config with ``rollout.camera`` resolved from checkpoint ``policy`` (empty = the checkpoint's
        camera; another one is refused unless ``rollout.allow_camera_mismatch``)."""
        from teleskill.skills.checkpoint import observation_camera

        cam = observation_camera(policy, self.rollout.camera, self.rollout.allow_camera_mismatch)
        return replace(self, rollout=replace(self.rollout, camera=cam))


@dataclass
class SapConfig(Config):
    """``teleskill sap`` (paper Algorithm 2): rounds of supervised rollouts, then fine-tuning.

    Attributes:
        run: the rollouts of each round (task, operator, seeds, rollout/inference/supervisor settings);
            ``run.episodes`` is ignored, ``rollouts`` per round are run.
        rounds: L, number of rounds.
        rollouts: M, rollouts per round; round r uses seeds ``run.seed + r * rollouts + i``.
        correction_weight: loss weight of human correction frames when fine-tuning.
        correction_share: fine-tuning oversamples the correction windows to about this fraction of the items
            (``TrainConfig.correction_share``; 0 = as recorded).
        finetune_steps: optimisation steps of each round's fine-tuning.
        demo_sources: repository sources of the initial demonstrations aggregated with the corrections.
        recalibrate: calibrate each fine-tuned checkpoint as the initial one was (its ``calibration.json``
            settings, on the round's repository) and run the next round with that eps; False keeps the initial
            checkpoint's eps every round. Without a ``calibration.json`` on the initial checkpoint there is nothing
            to repeat and eps is kept.
        keep_without_corrections: a round whose rollouts needed no correction keeps its policy unchanged (no
            fine-tuning: there is no new human-labelled data, and fine-tuning on the same demonstrations only
            perturbs the policy); False fine-tunes every round.
        train: fine-tuning settings (``steps`` and ``correction_weight`` are taken from the fields above,
            ``exclude_actors`` (default ``robot``) get weight 0;
            the architecture is the checkpoint's).
    """

    run: RunConfig = field(default_factory=RunConfig)
    rounds: int = num(3, ge=1, le=1000)
    rollouts: int = num(10, ge=1, le=1_000_000)
    correction_weight: float = num(2.0, ge=0.0, le=1e6)
    correction_share: float = num(0.0, ge=0.0, lt=1.0)
    finetune_steps: int = num(200, ge=1)
    demo_sources: list[str] = field(default_factory=lambda: ["teleop", "scripted"])
    keep_without_corrections: bool = True
    recalibrate: bool = False
    train: TrainConfig = field(default_factory=lambda: TrainConfig(val_fraction=0.0, batch_size=32, lr=1e-4,
                                                                     log_every=50, device="cpu"))

    def check(self) -> None:
        if self.run.operator not in ("expert", "vive", "keyboard"):
            raise ConfigError(f"sap needs a supervisor: --operator expert (simulated) or vive/keyboard, not "
                              f"{self.run.operator!r}")
