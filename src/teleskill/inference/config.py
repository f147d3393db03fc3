"""Configuration of conservative skill inference (``teleskill run`` / ``sap`` / ``eval`` / ``calibrate``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class InferenceConfig:
    """Settings of :class:`teleskill.inference.policy.ConservativeSkillPolicy`.

    Attributes:
        k: number of MC-dropout passes of the skill prior per skill decision (paper 64).
        eps: normalisation scale of ``xi_hat = 1 - exp(-eps * xi)`` (paper 2e-3, authors' code 5e-3);
            ``from_checkpoint`` replaces it with the value in ``calibration.json`` unless overridden.
        measure: ``"det_std"`` = std of the K covariance determinants (the paper) or ``"logdet_std"`` =
            std of the K log-determinants.
        csi: conservative skill inference on (blend towards the previous skill, slow down). Off: the
            executed actions equal the decoder's; ``xi`` is still computed and reported.
        z_source: ``"sample_mean"`` = mean of the K samples ``mu_k + sigma_k * noise`` (the authors'
            code) or ``"mu_mean"`` = mean of the K means.
        seed: seed of the generator that draws dropout masks and sample noise.
        help_threshold: ``xi_hat`` above which the help monitor starts counting.
        help_dwell_s: how long ``xi_hat`` must stay above the threshold before help is requested [s].
        help_enabled: raise help requests at all.
        mode_deadband: ``|mode_change|`` below this executes as 0 (no configuration switch).
        torch_threads: upper bound on torch intra-op threads while the policy runs.
        execute_steps: actions of each decoded skill executed before the next skill is planned (receding
            horizon); 0 = all H (the paper). Fewer means more frequent re-planning from fresh images.
    """

    k: int = 64
    eps: float = 2e-3
    measure: Literal["det_std", "logdet_std"] = "det_std"
    csi: bool = True
    z_source: Literal["sample_mean", "mu_mean"] = "sample_mean"
    seed: int = 0
    help_threshold: float = 0.5
    help_dwell_s: float = 1.0
    help_enabled: bool = True
    mode_deadband: float = 0.5
    torch_threads: int = 2
    execute_steps: int = 0
