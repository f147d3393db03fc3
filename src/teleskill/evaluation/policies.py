"""The two inference arms of an evaluation: CSI on (ours) and CSI off (the paper's ablation).

CSI on is :class:`teleskill.inference.policy.ConservativeSkillPolicy` as configured. CSI off follows the
paper's stability study: dropout disabled at inference (every MC pass uses the full network, so the K
passes are identical: one deterministic pass), no skill blending, no speed scaling and no help
requests. The deterministic prior is a thin wrapper around the trained HSN, so both arms run the same
weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch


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


def build_policy(checkpoint: str, csi: bool, help_requests: bool, overrides: Sequence[str] = (),
                 control_hz: float = 30.0) -> Any:
    """A conservative skill policy for one arm.

    Args:
        checkpoint: checkpoint directory (``calibration.json`` beside it sets ``eps``).
        csi: True = CSI on (MC dropout, blending, slow-down); False = the CSI-off ablation.
        help_requests: raise help requests (always off with CSI off: it has no uncertainty).
        overrides: extra :class:`teleskill.inference.config.InferenceConfig` overrides (``k=16``, ...).
        control_hz: control rate [Hz].
    """
    from teleskill.inference.policy import ConservativeSkillPolicy

    ov = [*overrides, f"csi={'true' if csi else 'false'}",
          f"help_enabled={'true' if help_requests and csi else 'false'}"]
    policy = ConservativeSkillPolicy.from_checkpoint(checkpoint, overrides=ov, control_hz=control_hz)
    if not csi:
        policy.model = DeterministicPrior(policy.model)
    return policy
