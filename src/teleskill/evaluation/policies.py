"""The two inference arms of an evaluation: CSI on (ours) and CSI off (the paper's ablation).

CSI on is :class:`teleskill.inference.policy.ConservativeSkillPolicy` as configured. CSI off follows the
paper's stability study: dropout disabled at inference (every MC pass uses the full network, so the K
passes are identical: one deterministic pass), no skill blending, no speed scaling and no help
requests. The deterministic prior is a thin wrapper around the trained HSN, so both arms run the same
weights.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import torch

from teleskill.inference.config import InferenceConfig


class DeterministicPrior:
    """An HSN whose :meth:`prior_mc` runs without dropout (all-ones masks); everything else delegates.

    Args:
        model: a :class:`teleskill.skills.hsn.HSN`.
    """

    def __init__(self, model: Any) -> None:
        self._model = model

    def __getattr__(self, name: str) -> Any:
        return getattr(self._model, name)

    def eval(self) -> DeterministicPrior:
        self._model.eval()
        return self

    def prior_mc(self, feat: torch.Tensor, state: torch.Tensor, k: int, masks: Any = None,
                 generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """K identical dropout-free passes: mu, log_std each (K, B, nz)."""
        ones = [torch.ones_like(m) for m in self._model.sample_dropout_masks(k, feat.shape[0])]
        return self._model.prior_mc(feat, state, k, masks=ones)


class PrivilegedObservationPolicy:
    """A policy trained on the privileged observation (:mod:`teleskill.skills.privileged`), fed from the
    simulated workcell: the object/target positions are read at the first tick after each ``reset`` (the
    seeded start scene) and passed to every ``act``. Everything else delegates to the wrapped policy.

    Args:
        policy: a :class:`teleskill.inference.policy.ConservativeSkillPolicy` whose model has
            ``observation="privileged"``.
        workcell: the simulated workcell the policy runs in.
    """

    def __init__(self, policy: Any, workcell: Any) -> None:
        self._policy = policy
        self._workcell = workcell
        self._start: Any = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)

    def reset(self, seed: int | None = None) -> None:
        self._start = None
        self._policy.reset(seed)

    def act(self, image: Any, state: Any) -> Any:
        if self._start is None:
            from teleskill.skills.privileged import object_target_positions

            self._start = object_target_positions(self._workcell)
        return self._policy.act(image, state, privileged=self._start)


def build_policy(checkpoint: str, csi: bool, help_requests: bool, inference: InferenceConfig | None = None,
                 control_hz: float = 30.0, workcell: Any = None) -> Any:
    """A conservative skill policy for one arm.

    Args:
        checkpoint: checkpoint directory (``calibration.json`` beside it sets ``eps``).
        csi: True = CSI on (MC dropout, blending, slow-down); False = the CSI-off ablation.
        help_requests: raise help requests (always off with CSI off: it has no uncertainty).
        inference: the inference settings (``k``, ``eps``, ...; defaults when None); ``csi`` and
            ``help_enabled`` are set from the two flags above.
        control_hz: control rate [Hz].
        workcell: the simulated workcell; required for a checkpoint trained on the privileged observation.
    """
    from teleskill.errors import ConfigError
    from teleskill.inference.policy import ConservativeSkillPolicy

    cfg = replace(inference or InferenceConfig(), csi=csi, help_enabled=help_requests and csi)
    policy = ConservativeSkillPolicy.from_checkpoint(checkpoint, cfg=cfg, control_hz=control_hz)
    if not csi:
        policy.model = DeterministicPrior(policy.model)
    if getattr(policy.model.cfg, "observation", "image") == "privileged":
        if workcell is None:
            raise ConfigError(f"{checkpoint} sees the privileged observation: it runs only in the simulator")
        return PrivilegedObservationPolicy(policy, workcell)
    return policy
