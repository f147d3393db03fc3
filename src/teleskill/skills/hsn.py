"""The hierarchical skill network (HSN): image encoder, skill posterior, skill decoder, skill prior.

Training (SPiRL): q(z | a_t..a_t+H-1) encodes the demonstrated action chunk, p_d(a | z) reconstructs
it, and the prior p_a(z | o_t, s_t) learns to predict the stop-gradient posterior from the image
feature and the normalised state. At run time only the prior (with MC dropout) and the decoder run.

Shapes: images (B, 3, h, w) RGB, uint8 or float in [0, 1]; states (B, 16); actions (B, H, 9) in the
units of :mod:`teleskill.spaces`; ``z`` (B, nz). Methods named ``prior``/``posterior``/``decode`` work
on *normalised* states and actions (see :attr:`HSN.normalizer`); :meth:`HSN.forward` takes raw ones.
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from teleskill.errors import ConfigError
from teleskill.skills import losses
from teleskill.skills.config import HSNConfig
from teleskill.skills.conv_encoder import ConvEncoder
from teleskill.skills.decoder import SkillDecoder
from teleskill.skills.mode_routed import ModeRouted
from teleskill.skills.multi_view import MultiViewEncoder
from teleskill.skills.normalizer import Normalizer
from teleskill.skills.prior import PriorEnsemble, SkillPrior
from teleskill.skills.privileged import PrivilegedEncoder, privileged_features
from teleskill.skills.resnet import IMAGENET_MEAN, IMAGENET_STD, ResNet18, load_pretrained
from teleskill.skills.skill_encoder import SkillEncoder
from teleskill.spaces import ACTION_SLICES, MODES, STATE_SLICES, start_action

ENCODERS = ("conv", "resnet18")
OBSERVATIONS = ("image", "privileged")
PRIOR_LOSSES = ("kl", "nll")
HISTORIES = ("none", "prev_action")


def _check(cfg: HSNConfig) -> None:
    if cfg.encoder not in ENCODERS:
        raise ConfigError(f"model.encoder={cfg.encoder!r}: choose one of {ENCODERS}")
    if cfg.observation not in OBSERVATIONS:
        raise ConfigError(f"model.observation={cfg.observation!r}: choose one of {OBSERVATIONS}")
    if cfg.observation == "privileged" and (cfg.encoder_frozen or cfg.decoder_closed_loop):
        raise ConfigError("model.observation='privileged' has no image encoder: set encoder_frozen and "
                          "decoder_closed_loop to false")
    if cfg.prior_history not in HISTORIES:
        raise ConfigError(f"model.prior_history={cfg.prior_history!r}: choose one of {HISTORIES}")
    if cfg.prior_loss not in PRIOR_LOSSES:
        raise ConfigError(f"model.prior_loss={cfg.prior_loss!r}: choose one of {PRIOR_LOSSES}")
    if cfg.horizon < 1 or cfg.nz < 1 or min(cfg.image_size) < 8:
        raise ConfigError("model: need horizon >= 1, nz >= 1 and image_size of at least 8x8 pixels")
    if cfg.views > 1 and cfg.image_size[1] % cfg.views:
        raise ConfigError(f"model.image_size={tuple(cfg.image_size)}: its width must split into model.views={cfg.views} "
                          "equal views (e.g. [64, 128] for 2 views of 64x64)")
    if cfg.pretrained_weights and cfg.encoder != "resnet18":
        raise ConfigError("model.pretrained_weights is a ResNet18 file: set model.encoder='resnet18' or clear it")


def wanted_mode(state: Tensor, actions: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """The configuration mode a demonstration is in and the one it wants at the start of each chunk.

    Args:
        state: raw states (B, 16) (mode one-hot ``[forward, downward]``).
        actions: raw action chunks (B, H, 9) (``mode_change`` +1 = to downward, -1 = to forward).
        mask: (B, H), 1 = real step.

    Returns:
        ``(current, wanted)``, each (B,) long, 0 = forward, 1 = downward: wanted is the target of the chunk's first
        mode change (``|mode_change| > 0.5`` on a real step), else the current mode.
    """
    current = state[:, STATE_SLICES["mode"]].argmax(dim=-1)
    mc = actions[..., ACTION_SLICES["mode_change"]][..., 0] * (mask > 0)
    fired = mc.abs() > 0.5
    first = fired.float().argmax(dim=-1)  # index of the first change (0 when there is none)
    sign = mc.gather(1, first[:, None])[:, 0]
    wanted = torch.where(fired.any(dim=-1), (sign > 0).long(), current)
    return current, wanted


class HSN(nn.Module):
    """Hierarchical skill network; see the module docstring for conventions.

    Attributes:
        cfg: the architecture.
        normalizer: state/action statistics saved with the weights.
        image_encoder: ``ConvEncoder`` or ``ResNet18`` (a ``PrivilegedEncoder`` with ``observation="privileged"``).
        feature_dim: F, the image feature size.
    """

    def __init__(self, cfg: HSNConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or HSNConfig()
        _check(cfg)
        self.cfg = cfg
        if cfg.observation == "privileged":
            enc = PrivilegedEncoder(cfg.feature_dim)
        elif cfg.encoder == "resnet18":
            enc = ResNet18()
            if cfg.pretrained_weights:
                load_pretrained(enc, cfg.pretrained_weights)
        else:
            enc = ConvEncoder(cfg.feature_dim, tuple(cfg.conv_channels), tuple(cfg.conv_strides), cfg.conv_pool)
        if cfg.views > 1 and cfg.observation == "image":
            enc = MultiViewEncoder(enc, cfg.views)
        self.image_encoder: nn.Module = enc
        self.feature_dim = int(enc.out_dim)
        self._set_encoder_grad()
        cond = self.feature_dim if cfg.decoder_closed_loop else 0
        self.normalizer = Normalizer(cfg.state_dim, cfg.action_dim)
        def skill_encoder() -> nn.Module:
            return SkillEncoder(cfg.action_dim, cfg.nz, cfg.encoder_rnn_hidden, cond, cfg.log_std_min, cfg.log_std_max)

        def decoder() -> nn.Module:
            return SkillDecoder(cfg.nz, cfg.horizon, cfg.action_dim, cfg.decoder_hidden, cfg.decoder_layers, cond)

        by_mode = cfg.skills_by_mode
        self.skill_encoder: nn.Module = ModeRouted(skill_encoder, len(MODES)) if by_mode else skill_encoder()
        self.decoder: nn.Module = ModeRouted(decoder, len(MODES)) if by_mode else decoder()
        self.history_dim = cfg.action_dim if cfg.prior_history == "prev_action" else 0
        prior_args = (self.feature_dim + cfg.state_dim + self.history_dim, cfg.nz, cfg.prior_hidden, cfg.prior_layers,
                      cfg.prior_dropout, cfg.log_std_min, cfg.log_std_max)
        self.skill_prior: nn.Module = (
            PriorEnsemble(cfg.prior_heads, *prior_args, groups=len(MODES) if cfg.prior_by_mode else 1)
            if cfg.prior_heads > 1 else SkillPrior(*prior_args))
        self.mode_head: nn.Module | None = None
        if cfg.mode_head:
            self.mode_head = nn.Sequential(
                nn.Linear(self.feature_dim + cfg.state_dim + self.history_dim, 64), nn.LeakyReLU(0.2), nn.Linear(64, 2)
            )
        self.register_buffer("img_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("img_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _set_encoder_grad(self) -> None:
        """The image encoder's parameters train unless ``cfg.encoder_frozen``."""
        for p in self.image_encoder.parameters():
            p.requires_grad_(not self.cfg.encoder_frozen)

    def set_encoder_frozen(self, frozen: bool) -> None:
        """Freeze (or unfreeze) the image encoder of this model and record it in ``cfg``."""
        self.cfg = replace(self.cfg, encoder_frozen=bool(frozen))
        self._set_encoder_grad()
        self.train(self.training)

    def train(self, mode: bool = True) -> HSN:
        """Like ``nn.Module.train``, but a frozen image encoder always stays in eval mode."""
        super().train(mode)
        if self.cfg.encoder_frozen:
            self.image_encoder.eval()
        return self

    # ---- images -------------------------------------------------------------------------------
    def preprocess(self, image: Tensor) -> Tensor:
        """(B, 3, H, W) uint8 RGB or float in [0, 1] -> float (B, 3, h, w) in [0, 1] at ``cfg.image_size``."""
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"images must be (B, 3, h, w) RGB, got shape {tuple(image.shape)}")
        x = image.to(self.img_mean.device)
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        if tuple(x.shape[-2:]) != tuple(self.cfg.image_size):
            x = F.interpolate(x, size=tuple(self.cfg.image_size), mode="bilinear", antialias=True, align_corners=False)
        return x

    #: dtype the image encoder's convolutions run in under autocast (``TrainConfig.precision``), float32 when None.
    #: Training sets it for its own run only; a loaded checkpoint, calibration and rollouts run in float32.
    encoder_autocast: torch.dtype | None = None

    def run_image_encoder(self, x: Tensor) -> Tensor:
        """The image encoder on normalised images (B, 3, h, w) -> float32 features (B, F), under
        ``encoder_autocast`` where set."""
        if self.encoder_autocast is None:
            return self.image_encoder(x)
        with torch.autocast(x.device.type, dtype=self.encoder_autocast):
            return self.image_encoder(x).float()

    def encode_image(self, image: Tensor) -> Tensor:
        """(B, 3, h, w) uint8 RGB or float in [0, 1] -> image feature (B, F) (ImageNet normalisation inside)."""
        if self.cfg.observation == "privileged":
            raise ValueError("this HSN sees the privileged observation, not images: use encode_privileged")
        x = (self.preprocess(image) - self.img_mean) / self.img_std
        if self.cfg.encoder_frozen:
            with torch.no_grad():
                return self.run_image_encoder(x)
        return self.run_image_encoder(x)

    def encode_privileged(self, priv: Tensor, state: Tensor) -> Tensor:
        """(B, 6) ``[object xyz, target xyz]`` [m] and the raw state (B, 16) (:mod:`teleskill.skills.privileged`)
        -> feature (B, F)."""
        if self.cfg.observation != "privileged":
            raise ValueError("this HSN sees images (model.observation='image'), not the privileged observation")
        dev = self.img_mean.device
        return self.image_encoder(privileged_features(priv.to(dev).float(), state.to(dev).float()))

    def encode_observation(self, image: Tensor | None = None, priv: Tensor | None = None,
                           state: Tensor | None = None) -> Tensor:
        """The prior's observation feature (B, F): from ``priv`` (with the raw ``state``) or ``image``, as
        ``cfg.observation`` says."""
        if self.cfg.observation == "privileged":
            if priv is None or state is None:
                raise ValueError("this HSN sees the privileged observation: pass priv (B, 6) and the raw state")
            return self.encode_privileged(priv, state)
        if image is None:
            raise ValueError("pass the images or their precomputed features")
        return self.encode_image(image)

    def prior_state(self, state: Tensor, prev_action: Tensor | None = None, noise_std: float = 0.0) -> Tensor:
        """The prior's state input: the normalised raw state (B, 16), followed with
        ``prior_history="prev_action"`` by the normalised raw previous action (B, 9) (plus Gaussian noise of
        ``noise_std`` in normalised units; :func:`teleskill.spaces.start_action` where ``prev_action`` is None)."""
        s = self.normalizer.normalize_state(state)
        if not self.history_dim:
            return s
        if prev_action is None:
            prev_action = torch.as_tensor(start_action(), dtype=s.dtype, device=s.device).expand(s.shape[0], -1)
        a = self.normalizer.normalize_actions(prev_action.to(s.device, s.dtype))
        if noise_std > 0.0:
            a = a + noise_std * torch.randn_like(a)
        return torch.cat([s, a], dim=-1)

    # ---- the three heads ----------------------------------------------------------------------
    def prior(self, feat: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """Skill prior on :meth:`prior_state` (B, 16 [+ 9]) -> mu, log_std (B, nz), or (M, B, nz) per member with
        ``cfg.prior_heads`` = M > 1; dropout follows ``self.training``."""
        x = torch.cat([feat, state], dim=-1)
        group = self.prior_group(state)
        return self.skill_prior(x) if group is None else self.skill_prior(x, group=group)

    def prior_group(self, state: Tensor) -> Tensor | None:
        """With ``cfg.prior_by_mode``: :meth:`state_mode` of the prior's state input; None otherwise."""
        return self.state_mode(state) if self.cfg.prior_by_mode else None

    def skill_group(self, state: Tensor) -> Tensor | None:
        """With ``cfg.skills_by_mode``: :meth:`state_mode` of the prior's state input, the ``group`` that
        :meth:`posterior` and :meth:`decode` need; None otherwise."""
        return self.state_mode(state) if self.cfg.skills_by_mode else None

    def state_mode(self, state: Tensor) -> Tensor:
        """The configuration mode (B,) long (0 = forward, 1 = downward) of each row of the prior's state input
        (B, 16 [+ 9]) from :meth:`prior_state` (normalised: the raw mode one-hot is recovered first)."""
        sl = STATE_SLICES["mode"]
        mode = state[..., sl] * self.normalizer.state_std[sl] + self.normalizer.state_mean[sl]
        return mode.argmax(dim=-1)

    def mode_logits(self, feat: Tensor, state: Tensor) -> Tensor:
        """Logits (B, 2) of the configuration mode wanted now, ``[forward, downward]`` (the order of
        :data:`teleskill.spaces.MODES`), from the image feature and :meth:`prior_state`; needs ``cfg.mode_head``."""
        if self.mode_head is None:
            raise ValueError("this HSN has no mode head (model.mode_head = false)")
        return self.mode_head(torch.cat([feat, state], dim=-1))

    def sample_dropout_masks(self, k: int, b: int, generator: torch.Generator | None = None) -> list[Tensor]:
        """Dropout masks for :meth:`prior_mc`: one per prior hidden layer, each (k, b, width), 0 or 1/(1-p)."""
        return self.skill_prior.sample_masks((k, b), generator=generator)

    def prior_mc(
        self,
        feat: Tensor,
        state: Tensor,
        k: int,
        masks: list[Tensor] | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor]:
        """K MC-dropout passes of the prior in ONE batched forward (dropout on even in eval mode).

        Args:
            feat: image features (B, F).
            state: the prior's state input (B, 16 [+ 9]) from :meth:`prior_state`.
            k: number of passes K.
            masks: optional dropout masks from :meth:`sample_dropout_masks` (k, B, width) for reproducible
                passes; otherwise drawn from ``generator`` (or torch's global generator).
            generator: random source for the masks.

        Returns:
            mu, log_std, each (K, B, nz).
        """
        x = torch.cat([feat, state], dim=-1)
        x = x.unsqueeze(0).expand(k, *x.shape)
        if masks is None:
            masks = self.skill_prior.sample_masks((k, x.shape[1]), generator=generator, device=x.device)
        for m in masks:
            if tuple(m.shape[:2]) != (k, x.shape[1]):
                raise ValueError(f"dropout masks must be (k={k}, B={x.shape[1]}, width), got {tuple(m.shape)}")
        group = self.prior_group(state)
        if group is None:
            return self.skill_prior(x, masks)
        return self.skill_prior(x, masks, group=group.unsqueeze(0).expand(k, -1))

    def posterior(self, actions: Tensor, feat: Tensor | None = None,
                  group: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Skill posterior q(z | a) of normalised actions (B, H, 9) -> mu, log_std (B, nz).
        ``feat`` (B, F) is required with ``decoder_closed_loop``, ``group`` (B,) (:meth:`skill_group`, each row's
        mode) with ``skills_by_mode``."""
        f = feat if self.cfg.decoder_closed_loop else None
        if self.cfg.skills_by_mode:
            return self.skill_encoder(actions, f, group=group)
        return self.skill_encoder(actions, f)

    def decode(self, z: Tensor, feat: Tensor | None = None, group: Tensor | None = None) -> Tensor:
        """Skill z (B, nz) -> normalised actions (B, H, 9); grip & mode dims tanh-bounded to [-1, 1].
        ``feat`` (B, F) is required with ``decoder_closed_loop``, ``group`` (B,) (:meth:`skill_group`, each row's
        mode) with ``skills_by_mode``."""
        f = feat if self.cfg.decoder_closed_loop else None
        if self.cfg.skills_by_mode:
            return self.decoder(z, f, group=group)
        return self.decoder(z, f)

    # ---- training objective -------------------------------------------------------------------
    def forward(
        self,
        state: Tensor,
        actions: Tensor,
        mask: Tensor,
        weight: Tensor,
        image: Tensor | None = None,
        feat: Tensor | None = None,
        sample: bool = True,
        priv: Tensor | None = None,
        prev_action: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Loss terms of one batch (scalars): ``loss`` (total), ``recon``, ``kl``, ``prior`` and, in eval
        mode or with ``prior_action_weight``, ``prior_recon`` (reconstruction error when decoding the prior mean,
        added to ``loss`` with that weight in training).

        Args:
            state: raw states (B, 16).
            actions: raw action chunks (B, H, 9).
            mask: (B, H), 1 = real step, 0 = end-of-episode padding.
            weight: per-sample weights (B,).
            image: images (B, 3, h, w) (already augmented, if at all); or give ``feat``.
            feat: precomputed image features (B, F) (frozen encoder with cached features).
            sample: decode a reparameterised sample of q (True) or its mean.
            priv: privileged observations (B, 6) with ``cfg.observation == "privileged"`` (instead of images).
            prev_action: raw action of the tick before each chunk (B, 9), used with ``prior_history``.
        """
        if feat is None:
            feat = self.encode_observation(image, priv, state)
        s = self.prior_state(state, prev_action, self.cfg.history_noise_std if self.training else 0.0)
        a = self.normalizer.normalize_actions(actions)
        group = self.skill_group(s)
        mu_q, ls_q = self.posterior(a, feat, group)
        z = mu_q + torch.randn_like(mu_q) * torch.exp(ls_q) if sample else mu_q
        pred = self.decode(z, feat, group)
        mu_p, ls_p = self.prior(feat, s)
        mu_sg, ls_sg = mu_q.detach(), ls_q.detach()
        if self.cfg.prior_loss == "kl":
            prior_term = losses.kl_gaussians(mu_sg, ls_sg, mu_p, ls_p)
        else:
            prior_term = losses.gaussian_nll(z.detach(), mu_p, ls_p)
        if mu_p.ndim == 3:  # an ensemble: each member fits the posterior; its mean is what runs
            prior_term, mu_p = prior_term.mean(dim=0), mu_p.mean(dim=0)
        terms = {
            "recon": losses.weighted_mean(losses.masked_recon(pred, a, mask), weight),
            "kl": losses.weighted_mean(losses.kl_standard_normal(mu_q, ls_q), weight),
            "prior": losses.weighted_mean(prior_term, weight),
        }
        terms["loss"] = terms["recon"] + self.cfg.kl_weight * terms["kl"] + terms["prior"]
        if self.mode_head is not None:
            current, wanted = wanted_mode(state, actions, mask)
            ce = F.cross_entropy(self.mode_logits(feat, s), wanted, reduction="none")
            balance = torch.where(wanted != current, self.cfg.mode_mismatch_weight, 1.0).to(ce.dtype)
            terms["mode"] = losses.weighted_mean(ce * balance, weight)
            terms["loss"] = terms["loss"] + terms["mode"]
        w_act = self.cfg.prior_action_weight
        if w_act > 0.0 or not self.training:
            pred_p = self.decode(mu_p, feat, group)
            terms["prior_recon"] = losses.weighted_mean(losses.masked_recon(pred_p, a, mask), weight)
            if w_act > 0.0 and self.training:
                terms["loss"] = terms["loss"] + w_act * terms["prior_recon"]
        return terms
