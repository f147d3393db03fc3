"""Typed configurations of the shared-autonomy loop: one episode, ``teleskill run`` and ``teleskill sap``.

Every field has a working default; the CLI verbs apply ``--set key=value`` overrides on top (dotted
keys address the nested sections, e.g. ``rollout.max_duration_s=10`` or ``inference.help_threshold=0.6``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from teleskill.inference.config import InferenceConfig
from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.supervisor import SupervisorConfig
from teleskill.skills.config import TrainConfig


@dataclass
class RolloutConfig:
    """Settings of one autonomous episode.

    Attributes:
        max_duration_s: time cap of an episode [s] (simulation time in the simulator, loop time on hardware).
        camera: the camera the policy sees.
        record_size: (height, width) at which the policy camera is rendered and recorded [px]; the
            policy's input is this image resized to the model's resolution exactly as in training.
        record_cameras: extra cameras recorded with each step, name -> (height, width) [px].
        help_wait_s: when the robot requests help and nobody can answer (no supervisor), it holds
            still this long [s] and then continues; with a supervisor it holds until the takeover.
        move_speed: joint speed of autonomous mode switches [rad/s].
        move_accel: joint acceleration of those moves [rad/s^2].
        alerts: buzz the supervisor's device (:class:`teleskill.console.alerts.AlertPolicy`): one pulse
            when ``xi_hat`` rises past ``alert_threshold``, the help pattern on a help request.
        alert_threshold: normalised uncertainty ``xi_hat`` (0..1, exclusive) whose upward crossing buzzes.
    """

    max_duration_s: float = 25.0
    camera: str = "rear"
    record_size: tuple[int, int] = (96, 96)
    record_cameras: dict[str, tuple[int, int]] = field(default_factory=dict)
    help_wait_s: float = 1.0
    move_speed: float = 1.05
    move_accel: float = 1.4
    alerts: bool = True
    alert_threshold: float = 0.5


@dataclass
class RunConfig:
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
        sim: simulator overrides (``SimConfig`` dotted keys, e.g. ``pick_place.fruit_x=[0.3, 0.34]``).
    """

    task: str = "pouring"
    robot: str = "sim"
    operator: str = "expert"
    episodes: int = 1
    seed: int = 0
    dynamic: bool = False
    display: bool = True
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    factors: HumanFactors = field(default_factory=HumanFactors)
    sim: list[str] = field(default_factory=list)


@dataclass
class SapConfig:
    """``teleskill sap`` (paper Algorithm 2): rounds of supervised rollouts, then fine-tuning.

    Attributes:
        run: the rollouts of each round (task, operator, seeds, rollout/inference/supervisor settings);
            ``run.episodes`` is ignored, ``rollouts`` per round are run.
        rounds: L, number of rounds.
        rollouts: M, rollouts per round; round r uses seeds ``run.seed + r * rollouts + i``.
        correction_weight: loss weight of human correction frames when fine-tuning.
        finetune_steps: optimisation steps of each round's fine-tuning.
        demo_sources: repository sources of the initial demonstrations aggregated with the corrections.
        train: fine-tuning settings (``steps`` and ``correction_weight`` are taken from the fields above,
            ``exclude_actors`` (default ``robot``) get weight 0;
            the architecture is the checkpoint's).
    """

    run: RunConfig = field(default_factory=RunConfig)
    rounds: int = 3
    rollouts: int = 10
    correction_weight: float = 2.0
    finetune_steps: int = 200
    demo_sources: list[str] = field(default_factory=lambda: ["teleop", "scripted"])
    train: TrainConfig = field(default_factory=lambda: TrainConfig(val_fraction=0.0, batch_size=32, lr=1e-4,
                                                                     log_every=50, device="cpu"))
