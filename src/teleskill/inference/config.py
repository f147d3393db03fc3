"""Configuration of conservative skill inference (``teleskill run`` / ``sap`` / ``eval`` / ``calibrate``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from teleskill.config import Config, num

#: the paper's ``eps``, used when neither the config nor a calibration file gives one.
DEFAULT_EPS = 2e-3


@dataclass
class InferenceConfig(Config):
    """Settings of :class:`teleskill.inference.policy.ConservativeSkillPolicy`.

    Attributes:
        k: number of MC-dropout passes of the skill prior per skill decision (paper 64).
        eps: normalisation scale of ``xi_hat = 1 - exp(-eps * xi)`` (paper 2e-3, authors' code 5e-3);
            None (the default) = the checkpoint's ``calibration.json`` when it has one, else :data:`DEFAULT_EPS`.
            A number given here wins over the calibration. det_std is a product of ``nz`` standard deviations, so
            a prior that dropout barely moves calibrates to a huge eps (7e18 measured); any finite value is allowed.
        measure: the uncertainty that drives blending, slow-down and help requests: ``"auto"`` (the default) =
            the measure ``calibration.json`` selected on held-out rollouts (``teleskill calibrate --alpha``,
            ``teleskill experiment uncertainty``), else the paper's ``"det_std"`` (std of the K covariance
            determinants); or one of :data:`teleskill.inference.measures.MEASURES` (``"rnd"``, ``"state_knn"``,
            ``"grip_knn"`` and ``"state_grip_knn"`` need ``teleskill novelty``). Every measure is logged per
            decision anyway.
        csi: conservative skill inference on (blend towards the previous skill, slow down). Off: the
            executed actions equal the decoder's; ``xi`` is still computed and reported.
        blend: with ``csi`` on, blend the planned skill toward the previous one (the paper's conservative skill).
            Off: CSI slows down only. An ablation switch: it separates what the blend and the slow-down cost.
        slow_down: with ``csi`` on, slow the robot by the factor ``s = 1 / (1 + xi_hat)``. Off: CSI blends only.
        slow_down_mode: how: ``"scale"`` (the paper) executes each decoded action, scaled by ``s``, on one tick, so
            a slowed skill also travels only ``s`` of its path; ``"stretch"`` plays the skill back at ``s`` of its
            speed (each action scaled by ``s`` for ``1 / s`` ticks on average), so the path, and where the gripper
            closes along it, stay those of the decoded skill and only the time grows. An ablation switch: on the
            demo's pouring policies (tuning seeds, 60 trials, CSI on) stretch gave 44/60 against 45/60 and 46/60
            against 51/60 (docs/results.md, fourteenth session).
        history: the previous action a prior with ``prior_history="prev_action"`` sees: ``"planned"`` (default: the
            decoded action before the slow-down, so CSI's slow-down never looks to the prior like the deceleration
            before a grasp) or ``"executed"`` (what the rollout records: slowed by CSI). Pouring, tuning seeds, 60
            trials, CSI on: planned 30/60 against executed 16/60 at the common calibration, 34 against 30 at the
            demo's soft one, 27 against 21 on a second checkpoint. A human's hand-back action is fed either way.
        blend_with: the ``z_{t-1}`` of the blend ``(1 - xi_hat) z_t + xi_hat z_{t-1}``: ``"predicted"`` = the
            previous decision's own skill before blending (default), ``"executed"`` = the previously executed,
            already blended skill. ``"executed"`` makes the blend a recursive filter that locks at xi_hat = 1:
            the robot then repeats one skill forever whatever the prior says (in the demo's pick-and-place,
            4 of the 6 CSI-on timeouts sat at xi_hat = 1 from a missed grasp to the end of the trial).
        z_source: ``"mu_mean"`` = mean of the K MC-dropout means (default) or ``"sample_mean"`` = mean of the
            K samples ``mu_k + sigma_k * noise`` (the authors' code). The prior's sigma is the natural spread
            of the skills, so a sample adds aleatoric noise to every planned skill: on the 30 tuning scenes of
            the pick-and-place ladder (docs/results.md) ``mu_mean`` gave 21/30 against 18/30 (image policy)
            and 16/30 against 13/30 (privileged prior), with MC dropout, blending and slow-down unchanged.
            ``"deterministic"`` = the prior's mean without dropout (with an ensemble: the members' mean), as the
            CSI-off policy plans (it sets this); the K MC-dropout passes then serve the uncertainty measures only.
        seed: seed of the generator that draws dropout masks and sample noise.
        help_threshold: ``xi_hat`` above which the help monitor starts counting.
        help_dwell_s: how long ``xi_hat`` must stay above the threshold before help is requested [s].
        help_enabled: raise help requests at all.
        mode_deadband: ``|mode_change|`` below this executes as 0 (no configuration switch).
        torch_threads: upper bound on torch intra-op threads while the policy runs.
        execute_steps: actions of each decoded skill executed before the next skill is planned (receding
            horizon); 0 = all H (the paper). Fewer means more frequent re-planning from fresh images.
        ensemble_weight: temporal ensembling of overlapping chunks (:mod:`teleskill.inference.ensemble`): with a
            receding horizon (``execute_steps`` < H) each of a new chunk's first actions is mixed with what the
            previous chunk planned for the same tick, this being the older prediction's weight; 0 (the default)
            executes the new chunk as decoded. Needs ``execute_steps`` > 0. An ablation switch, off by default: on
            the demo's pouring policy (tuning seeds, 60 trials) re-planning after 5 gave 45/60 as decoded, 36/60 and
            39/60 at weights 0.5 and 0.3; after 3, 34/60 as decoded (12 stalls) and 46/60 at 0.5 (docs/results.md).
        score_window_s: the running score a conformal help request thresholds is the mean of the decision
            scores of the last ``score_window_s`` seconds [s] (``teleskill calibrate --alpha``); 0 = each
            decision's own score, the default since 2026-12-25. A 1 s mean delays an alarm: on pouring's tuning
            rollouts window 0 caught all 7 failures 0.5-10.9 s ahead and 1 s caught the drops 0.17 s ahead; on
            pick-and-place calibration seeds the band's lead was 0.43 s against 0.10 s (docs/uncertainty.md). A
            conformal calibration's own window replaces it (its thresholds hold for that one).
        help_band: with a conformal calibration that holds a time-varying band (``teleskill calibrate --alpha``
            fits one), a help request fires when the running score crosses the band at the time since the
            episode start (:mod:`teleskill.inference.conformal_band`); False = the single conformal threshold
            (the highest running score a successful calibration episode reaches at any time).
    """

    k: int = num(64, ge=2, le=4096)
    eps: float | None = num(None, ge=0.0, le=1e300)
    measure: Literal["auto", "det_std", "logdet_std", "mean_spread", "mixture_mi", "tcp_spread", "chunk_shift",
                     "rot_spread", "grip_spread", "rnd", "state_knn", "grip_knn",
                     "state_grip_knn"] = "auto"
    csi: bool = True
    blend: bool = True
    slow_down: bool = True
    slow_down_mode: Literal["scale", "stretch"] = "scale"
    history: Literal["planned", "executed"] = "planned"
    z_source: Literal["sample_mean", "mu_mean", "deterministic"] = "mu_mean"
    blend_with: Literal["predicted", "executed"] = "predicted"
    seed: int = num(0, ge=0)
    help_threshold: float = num(0.5, ge=0.0, le=1.0)
    help_dwell_s: float = num(1.0, ge=0.0, le=3600.0)
    help_enabled: bool = True
    mode_deadband: float = num(0.5, ge=0.0, le=1.0)
    torch_threads: int = num(2, ge=1, le=1024)
    execute_steps: int = num(0, ge=0, le=1000)
    ensemble_weight: float = num(0.0, ge=0.0, le=0.95)
    score_window_s: float = num(0.0, ge=0.0, le=3600.0)
    help_band: bool = True


def task_inference_config(base: InferenceConfig, task: str, execute_steps: dict[str, int],
                          horizon: int | None = None) -> InferenceConfig:
    """A per-task recipe's inference settings: ``base`` with ``execute_steps[task]`` applied where given.

    Args:
        base: the settings every task shares.
        task: the task whose rollouts these are.
        execute_steps: task -> ``InferenceConfig.execute_steps`` (the demo's and the experiment's per-task table).
        horizon: the policy's H, when known: a value above it is refused here, before anything runs, instead of
            when the policy is built.
    """
    from dataclasses import replace

    from teleskill.errors import ConfigError

    if task not in execute_steps:
        return base
    n = int(execute_steps[task])
    if horizon is not None and n > horizon:
        raise ConfigError(f"execute_steps.{task} = {n}: must be 0 (all) .. H = {horizon}, the skill horizon")
    return replace(base, execute_steps=n)
