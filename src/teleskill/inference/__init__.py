"""Uncertainty-aware conservative skill inference (paper section III-B, Algorithm 2).

Public API:

* :func:`skill_uncertainty` (``xi``: std of the K MC-dropout covariance determinants),
  :func:`logdet_spread`, :func:`normalise_uncertainty` (``xi_hat``);
* :func:`blend_skill`, :func:`scale_action` (the pure conservative math);
* :class:`InferenceConfig`, :class:`HelpMonitor`, :func:`calibrate_eps`;
* :class:`ConservativeSkillPolicy` and :class:`PolicyStep` (import torch; loaded on first use so that
  ``import teleskill.inference`` stays light).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from teleskill.inference.calibrate import calibrate_eps
from teleskill.inference.config import InferenceConfig
from teleskill.inference.conservative import blend_skill, scale_action, speed_factor
from teleskill.inference.help_request import HelpMonitor
from teleskill.inference.uncertainty import logdet_spread, normalise_uncertainty, skill_uncertainty

if TYPE_CHECKING:
    from teleskill.inference.policy import ConservativeSkillPolicy, PolicyStep

__all__ = [
    "ConservativeSkillPolicy",
    "HelpMonitor",
    "InferenceConfig",
    "PolicyStep",
    "blend_skill",
    "calibrate_eps",
    "logdet_spread",
    "normalise_uncertainty",
    "scale_action",
    "skill_uncertainty",
    "speed_factor",
]


def __getattr__(name: str) -> Any:
    if name in ("ConservativeSkillPolicy", "PolicyStep"):
        from teleskill.inference import policy

        return getattr(policy, name)
    raise AttributeError(f"module 'teleskill.inference' has no attribute {name!r}")
