"""The two inference arms of an evaluation: CSI on (ours) and CSI off (the paper's ablation).

CSI on is :class:`teleskill.inference.policy.ConservativeSkillPolicy` as configured. CSI off follows the
paper's stability study: the skill it executes comes from the prior without dropout
(``InferenceConfig.z_source = "deterministic"``: K all-ones-mask passes, their mean), with no skill blending, no
speed scaling and no help requests. The K MC-dropout passes still run beside it, only to be measured: a CSI-off
arm logs the same uncertainty (xi, xi_hat at the same eps, every measure) as the CSI-on arm on the same weights,
without acting on it, so the two arms' slow-down at high xi_hat and failure prediction compare like for like
(:func:`teleskill.evaluation.summary.net_slowdown`). Until 2026-12-24 the CSI-off arm ran every pass without
dropout, so it logged zero spread (single prior) or the ensemble members' disagreement only; the skills it
executed were the same ones.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from teleskill.inference.config import InferenceConfig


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
        csi: True = CSI on (MC dropout, blending, slow-down); False = the CSI-off ablation (the dropout-free
            prior's skill, no blending or slow-down; the MC-dropout uncertainty is still computed and logged).
        help_requests: raise help requests (always off with CSI off: it measures its uncertainty but does not act on it).
        inference: the inference settings (``k``, ``eps``, ...; defaults when None); ``csi`` and
            ``help_enabled`` are set from the two flags above.
        control_hz: control rate [Hz].
        workcell: the simulated workcell; required for a checkpoint trained on the privileged observation.
    """
    from teleskill.errors import ConfigError
    from teleskill.inference.policy import ConservativeSkillPolicy

    cfg = replace(inference or InferenceConfig(), csi=csi, help_enabled=help_requests and csi)
    if not csi:
        cfg = replace(cfg, z_source="deterministic")
    policy = ConservativeSkillPolicy.from_checkpoint(checkpoint, cfg=cfg, control_hz=control_hz)
    if getattr(policy.model.cfg, "observation", "image") == "privileged":
        if workcell is None:
            raise ConfigError(f"{checkpoint} sees the privileged observation: it runs only in the simulator")
        return PrivilegedObservationPolicy(policy, workcell)
    return policy
