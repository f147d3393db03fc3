"""Typed configurations of the hierarchical skill network (HSN) and of its training.

:class:`HSNConfig` is the model contract shared with :mod:`teleskill.inference`; it is saved inside
every checkpoint. :class:`TrainConfig` drives :func:`teleskill.skills.train.train` and the
``teleskill train`` verb (TOML file + ``--set key=value`` overrides, see :mod:`teleskill.config`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from teleskill.config import Config, num
from teleskill.errors import ConfigError
from teleskill.sim.config import SimConfig


@dataclass
class HSNConfig(Config):
    """Architecture of the HSN (SPiRL-style skill VAE with an image+state conditioned skill prior).

    Attributes:
        horizon: H, actions per skill (one skill = H control ticks).
        nz: skill embedding size.
        state_dim: robot state size (16, see :mod:`teleskill.spaces`).
        action_dim: action size (9).
        image_size: (h, w) [pixels] the image encoder sees; larger inputs are down-sized. With ``views`` > 1 it is
            the whole side-by-side frame, (h, views * w).
        views: camera views side by side in each image (a view set such as ``camera="wrist+front"``,
            :mod:`teleskill.cameras.views`); each is encoded by one shared encoder and the features are concatenated
            (:class:`teleskill.skills.multi_view.MultiViewEncoder`). Training sets it from the camera name.
        encoder: ``"conv"`` (small CPU encoder, default) or ``"resnet18"`` (the paper's).
        observation: what the prior sees beside the state: ``"image"`` (the camera; default) or
            ``"privileged"`` (the true start positions of the object and its target,
            :mod:`teleskill.skills.privileged`; diagnosis only, static scenes).
        encoder_frozen: keep the image encoder fixed (eval mode, no gradient); features can be cached.
        encoder_pretrain_steps: with ``encoder_frozen``, first train the (fresh) image encoder this many steps to
            regress the TCP position at the demonstration's next keyframe (grasp, release, configuration change;
            :mod:`teleskill.skills.encoder_pretrain`), then freeze it. 0: the frozen encoder stays random.
        encoder_pretrain_target: what the keyframe pretraining regresses: ``position`` (the keyframe's TCP position
            [m, base frame]) or ``offset`` (that position minus the frame's own TCP position: what a wrist camera sees).
        encoder_pretrain_balance: draw the pretraining frames so that episodes ending in each configuration mode
            (pouring's forward, pick-and-place's downward) get the same share; otherwise frames are drawn uniformly
            and a multi-skill encoder sees pick-and-place's frames far more often than pouring's. Measured on
            multi-skill: no help (docs/results.md, seventeenth session; more pretraining steps did help).
        pretrained_weights: optional local torchvision-format ResNet18 state dict file (safetensors);
            never downloaded.
        feature_dim: conv encoder output size (resnet18 always gives 512).
        conv_pool: conv encoder pooling, ``"spatial_softmax"`` (keypoint positions + averages) or ``"avg"``.
        conv_channels: conv encoder channels per 3x3 layer.
        conv_strides: conv encoder stride per layer (64x64 input and (2, 2, 1, 1) give 16x16 maps).
        prior_hidden: width of the prior's hidden layers.
        prior_layers: number of hidden Linear + LeakyReLU + dropout layers of the prior.
        prior_dropout: MC-dropout rate of the prior.
        decoder_hidden: width of the decoder's hidden layers.
        decoder_layers: number of hidden layers of the decoder.
        decoder_closed_loop: condition the decoder (and the skill encoder) on the image feature.
        encoder_rnn_hidden: LSTM width of the skill encoder.
        log_std_min: lower clamp of predicted log standard deviations.
        log_std_max: upper clamp of predicted log standard deviations.
        kl_weight: beta, weight of KL(q || N(0, I)).
        prior_loss: ``"kl"`` (KL(sg q || p)) or ``"nll"`` (NLL of the stop-gradient posterior sample).
        prior_action_weight: weight of an action-space loss on the prior path: the decoder's reconstruction of
            the demonstrated chunk from the prior mean, the error of what runs on the robot (0 = SPiRL's
            objective only, where the prior learns z from the KL alone).
        prior_history: what the prior sees of the past beside the current state: ``"none"`` (the paper's
            p(z | o_t, s_t)) or ``"prev_action"`` (also the action executed on the previous tick, normalised
            with the action statistics; zero motion and an open gripper at the episode start). The state holds
            no velocities, so without it a tilted bottle on its way down and one on its way back up look the
            same to the prior (docs/results.md, pouring ladder).
        history_noise_std: standard deviation of Gaussian noise added to the normalised previous action in
            training only, so the prior cannot simply copy the last action ("copycat" behaviour cloning).
        prior_heads: M independently initialised skill priors trained side by side (a deep ensemble, 1 = the
            paper's single prior). The K MC-dropout passes are shared out among them, so z is their mean and every
            uncertainty measure sees their disagreement (:class:`teleskill.skills.prior.PriorEnsemble`).
        prior_by_mode: split the prior ensemble into one half per configuration mode (forward: pouring's,
            downward: pick-and-place's): each training sample fits, and each decision runs, only the half of the
            mode its state is in, so one task's skills cannot pull the other's prior (multi-skill; needs an even
            ``prior_heads`` >= 2).
        skills_by_mode: one skill space per configuration mode: the skill encoder and the skill decoder each get a
            copy per mode, and a chunk is encoded and decoded by the copy of the mode its state is in, so the two
            tasks share no skill space. Measured on multi-skill: no help over ``prior_by_mode`` alone
            (docs/results.md, seventeenth session).
        mode_head: add a classifier of the configuration mode the demonstration wants at this tick (forward /
            downward), on the prior's input; at run time it alone decides configuration changes (the decoded
            ``mode_change`` is replaced). A demonstration's mode change is a one-tick impulse in a chunk of H, which
            the skill decoder learns as noise (multi-skill: 0 of 27 needed transitions, docs/results.md); the head
            instead learns, at every tick, which mode the scene needs.
        mode_mismatch_weight: loss weight of the rare ticks whose wanted mode differs from the current one (the
            few ticks before a demonstrated change), against 1 for the others.
    """

    horizon: int = num(10, ge=1, le=1000)
    nz: int = num(12, ge=1, le=4096)
    state_dim: int = num(16, ge=1, le=4096)
    action_dim: int = num(9, ge=1, le=4096)
    image_size: tuple[int, int] = num((64, 64), ge=8, le=4096)
    views: int = num(1, ge=1, le=16)
    encoder: Literal["conv", "resnet18"] = "conv"
    observation: Literal["image", "privileged"] = "image"
    encoder_frozen: bool = False
    encoder_pretrain_steps: int = num(0, ge=0, le=10_000_000)
    encoder_pretrain_target: Literal["position", "offset"] = "position"
    encoder_pretrain_balance: bool = False
    pretrained_weights: str = ""
    feature_dim: int = num(128, ge=1, le=65536)
    conv_pool: Literal["spatial_softmax", "avg"] = "spatial_softmax"
    conv_channels: tuple[int, ...] = num((32, 64, 64, 64), ge=1, le=65536)
    conv_strides: tuple[int, ...] = num((2, 2, 1, 1), ge=1, le=16)
    prior_hidden: int = num(256, ge=1, le=65536)
    prior_layers: int = num(3, ge=1, le=64)
    prior_dropout: float = num(0.2, ge=0.0, lt=1.0)
    decoder_hidden: int = num(256, ge=1, le=65536)
    decoder_layers: int = num(3, ge=1, le=64)
    decoder_closed_loop: bool = False
    encoder_rnn_hidden: int = num(256, ge=1, le=65536)
    log_std_min: float = num(-10.0, ge=-50.0, le=50.0)
    log_std_max: float = num(2.0, ge=-50.0, le=50.0)
    kl_weight: float = num(5e-4, ge=0.0)
    prior_loss: Literal["kl", "nll"] = "kl"
    prior_action_weight: float = num(0.0, ge=0.0, le=1e6)
    prior_history: Literal["none", "prev_action"] = "none"
    history_noise_std: float = num(0.1, ge=0.0, le=100.0)
    prior_heads: int = num(1, ge=1, le=64)
    prior_by_mode: bool = False
    skills_by_mode: bool = False
    mode_head: bool = False
    mode_mismatch_weight: float = num(50.0, ge=0.0, le=1e6)

    def check(self) -> None:
        if not self.log_std_min < self.log_std_max:
            raise ConfigError(f"model.log_std_min ({self.log_std_min}) must be < log_std_max ({self.log_std_max})")
        if self.prior_by_mode and (self.prior_heads < 2 or self.prior_heads % 2):
            raise ConfigError(f"model.prior_by_mode splits the prior ensemble in two: set an even model.prior_heads "
                              f">= 2 (got {self.prior_heads})")
        if self.pretrained_weights and self.encoder != "resnet18":
            raise ConfigError("model.pretrained_weights is a ResNet18 file: set model.encoder='resnet18' or clear it")
        if len(self.conv_channels) != len(self.conv_strides) or not self.conv_channels:
            raise ConfigError(f"model.conv_channels {list(self.conv_channels)} and conv_strides "
                              f"{list(self.conv_strides)} need the same, non-zero length")


@dataclass
class AugmentConfig(Config):
    """Training-time image augmentation (the paper's random crop, down-sizing and noise); off at eval.

    Images are always down-sized to ``HSNConfig.image_size`` first; then, in training only:

    Attributes:
        enabled: apply the random augmentations below.
        crop: ``"shift"`` (pad-and-crop: random translation by up to ``max_shift`` of the size, border
            padding), ``"resize"`` (crop-and-resize: random crop of area scale in ``[crop_scale, 1]``),
            or ``"none"``.
        max_shift: largest translation as a fraction of the image size (``"shift"``), e.g. 4 px of 64.
        crop_scale: smallest crop side as a fraction of the image side (``"resize"``).
        lowres_prob: probability of an extra down-size by ``lowres_factor`` and back up (blur).
        lowres_factor: down-size factor of that step.
        noise_std: standard deviation of additive Gaussian pixel noise, image in [0, 1].
    """

    enabled: bool = True
    crop: str = "shift"
    max_shift: float = num(0.0625, ge=0.0, lt=0.5)
    crop_scale: float = num(0.85, gt=0.0, le=1.0)
    lowres_prob: float = num(0.2, ge=0.0, le=1.0)
    lowres_factor: int = num(2, ge=1, le=64)
    noise_std: float = num(0.02, ge=0.0, le=10.0)


@dataclass
class TrainConfig(Config):
    """HSN training run.

    Attributes:
        model: the network (ignored with ``init``: the initial checkpoint's architecture is used).
        augment: training-time image augmentation.
        lr: RAdam learning rate (the peak one with a schedule).
        lr_schedule: ``"constant"`` or ``"cosine"`` (cosine decay from ``lr`` to ``lr * lr_min_ratio`` over the
            run's steps, by step number, so a resumed run continues the same curve).
        lr_min_ratio: final learning rate as a fraction of ``lr`` with the cosine schedule.
        batch_size: samples per optimisation step (global: split over DDP ranks).
        epochs: passes over the training split (used when ``steps`` is 0).
        steps: total optimisation steps (takes precedence when > 0).
        val_fraction: fraction of episodes held out for validation (0 = no validation).
        val_every: validate every this many steps (and at the end).
        seed: seed of initialisation, data order, augmentation and the episode split.
        num_workers: DataLoader worker processes (0 = load in the training process).
        task: repository task filter (``"pouring"``, ``"pick_place"``, ``"multi_skill"``, several joined by ``+``
            such as ``"pouring+pick_place"``, or ``"all"``).
        sources: repository episode sources to use (empty = all), e.g. ``["teleop", "correction"]``.
        rounds: shared-autonomy rounds to use (empty = all).
        correction_weight: per-sample weight of correction frames (applied by the dataset).
        correction_share: oversample the training windows that start on a human correction (repeated, Sirius-style)
            until they are about this fraction of an epoch (0 = as recorded; never fewer than recorded;
            :func:`teleskill.data.dataset.oversample_items`). For shared-autonomy fine-tuning, where a few
            corrections sit among tens of thousands of demonstration windows.
        exclude_actors: actors whose frames get weight 0 (HG-DAgger: learn from human labels only).
        camera: which recorded camera the model sees.
        dataset_cache: folder of the dataset's preprocessed episodes ("" = ``<repo>/cache``).
        on_corrupt: an episode whose file fails its catalog checksum (or cannot be read): ``"refuse"`` stops
            with its name, ``"skip"`` trains without it and names it in a warning.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"`` (cuda when available).
        log_every: log training terms every this many steps.
        ckpt_every: write a checkpoint every this many steps (0 = only the final one).
        cache_features: with a frozen image encoder, compute image features once and train on them.
        posterior_sample: reconstruct from a sample of q (SPiRL); False uses its mean (deterministic).
        threads: torch CPU threads (0 = leave torch's default).
        precision: ``"fp32"``; ``"bf16"``: the image encoder's convolutions train under bfloat16 autocast (weights,
            optimiser and every other layer stay float32; cached features, validation, calibration and rollouts run
            float32); ``"auto"``: bf16 where the device computes it natively (a CPU with AVX-512 BF16, a CUDA GPU
            with bf16), else fp32. On this machine's CPU one encoder training step at batch 64 ran 1.7x faster in
            bf16, and the demo's policies succeeded as often (docs/results.md, eleventh session).
        sim: the simulator settings the episodes were recorded with (``--set sim.pick_place.fruit_x=[0.3, 0.34]``);
            used only by ``model.observation = "privileged"`` to rebuild each episode's seeded start scene.
        max_episodes: use only the first N matching episodes, by catalog id (0 = all); for learning curves
            over the number of demonstrations. Counted after ``skip_failed``.
        skip_failed: leave out episodes the evaluator judged failed that hold no human correction
            (:func:`teleskill.data.dataset.failed_without_correction`): a failed scripted demonstration is no
            target. ``teleskill collect`` keeps failed episodes by default, so without this one failed pouring
            demonstration in 40 trained the experiment's pouring policy.
        task_balance: give every task the same share of the loss (frame weights ``N / (G * N_g)``,
            :func:`teleskill.data.dataset.task_balance_factors`; a multi-skill episode counts for its sub-task). For
            multi-task training, where one task's demonstrations outnumber another's (200 pick-and-place, 40
            pouring).
    """

    model: HSNConfig = field(default_factory=HSNConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    lr: float = num(3e-4, gt=0.0, le=10.0)
    lr_schedule: Literal["constant", "cosine"] = "constant"
    lr_min_ratio: float = num(0.05, ge=0.0, le=1.0)
    batch_size: int = num(64, ge=1, le=1 << 20)
    epochs: int = num(50, ge=0)
    steps: int = num(0, ge=0)
    val_fraction: float = num(0.1, ge=0.0, lt=1.0)
    val_every: int = num(200, ge=1)
    seed: int = num(0, ge=0)
    num_workers: int = num(0, ge=0, le=256)
    task: str = "all"
    sources: list[str] = field(default_factory=list)
    rounds: list[int] = num([], ge=0)
    correction_weight: float = num(2.0, ge=0.0, le=1e6)
    correction_share: float = num(0.0, ge=0.0, lt=1.0)
    exclude_actors: list[str] = field(default_factory=lambda: ["robot"])
    camera: str = "rear"
    dataset_cache: str = ""
    on_corrupt: Literal["refuse", "skip"] = "refuse"
    device: str = "auto"
    log_every: int = num(20, ge=1)
    ckpt_every: int = num(0, ge=0)
    cache_features: bool = True
    posterior_sample: bool = True
    threads: int = num(0, ge=0, le=1024)
    precision: Literal["fp32", "bf16", "auto"] = "fp32"
    sim: SimConfig = field(default_factory=SimConfig)
    max_episodes: int = num(0, ge=0)
    skip_failed: bool = True
    task_balance: bool = False


def demo_config() -> TrainConfig:
    """A preset that trains the 64x64 conv-encoder HSN to a useful loss in a few minutes on 2 CPU cores
    (about 30 episodes x 150 steps; see ``configs/train_demo.toml``). Measured on the synthetic dataset
    (30 x 150, 1 thread, busy 2-core machine): 1000 steps in 250 s; validation error of decoding the
    prior mean 0.30 (predicting the mean action) -> 0.06 after 800 steps."""
    return TrainConfig(
        model=HSNConfig(prior_hidden=128, decoder_hidden=128, encoder_rnn_hidden=128, feature_dim=64),
        lr=1e-3,
        batch_size=64,
        epochs=0,
        steps=1000,
        val_every=200,
        log_every=25,
    )


def model_with(model: HSNConfig, changes: object, where: str) -> HSNConfig:
    """``model`` with the HSNConfig fields in ``changes`` replaced (a per-task recipe such as
    ``{"prior_history": "prev_action"}``); ConfigError naming ``where`` and the bad field or value."""
    from teleskill.config import from_dict, to_dict

    if not isinstance(changes, dict):
        raise ConfigError(f"{where} must be a table of HSNConfig fields, got {changes!r}")
    return from_dict(HSNConfig, {**to_dict(model), **changes}, where)


def task_hsn_config(model: HSNConfig, task: str, task_model: dict, pretrain_steps: dict[str, int],
                    prior_heads: dict[str, int] | None = None) -> HSNConfig:
    """A per-task recipe's model: ``model`` with ``task_model[task]`` (HSNConfig fields),
    ``pretrain_steps[task]`` (``encoder_pretrain_steps``) and ``prior_heads[task]`` applied, where given. (The
    numbers live in their own typed, ranged fields of the recipe configs, not inside ``task_model``.)"""
    changes = task_model.get(task, {})
    if isinstance(changes, dict):
        if task in pretrain_steps:
            changes = {**changes, "encoder_pretrain_steps": int(pretrain_steps[task])}
        if prior_heads and task in prior_heads:
            changes = {**changes, "prior_heads": int(prior_heads[task])}
    return model_with(model, changes, f"task_model.{task}")


PRESETS = {"default": TrainConfig, "demo": demo_config}
