"""``teleskill sap``: shared autonomy with policy updates (paper Algorithm 2, human-gated DAgger).

Round ``r = 0 .. L-1``:

1. run M rollouts of the current policy with the supervisor (:class:`teleskill.autonomy.rollout.Rollout`)
   and record them: frames under operator control are ``correction`` frames (``intervention``), the
   robot's frames ``robot``; an episode with a takeover has source ``correction``, else ``autonomous``;
2. fine-tune the policy (:func:`teleskill.skills.train.train` with ``init`` = the current checkpoint) on
   the aggregate: the initial demonstrations (``demo_sources``) plus every correction episode so far.
   As in HG-DAgger only human-labelled frames are training targets: robot frames get weight 0
   (:class:`teleskill.data.dataset.SkillDataset` ``exclude_actors``); corrections are weighted by
   ``correction_weight``;
   A round without any correction keeps the policy as it is (``SapConfig.keep_without_corrections``);
3. log the round's :class:`RoundMetrics` (a JSON line in ``OUT/sap_metrics.jsonl``).

The inference ``eps`` of the initial checkpoint (its calibration) is kept for every round, unless
``SapConfig.recalibrate``: then each fine-tuned checkpoint is calibrated as the initial one was (its
``calibration.json`` settings, on the round's repository) and the next round runs with its own eps, so that a
fine-tuning that widens the dropout spread does not turn into more help requests and slow-downs.
Return on Human Effort: ``ROHE = successes / (correction seconds + 1)``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from teleskill.autonomy.config import SapConfig


@dataclass
class RoundMetrics:
    """Figures of one shared-autonomy round (the policy *before* this round's fine-tuning acted).

    Attributes:
        round: round index.
        policy: checkpoint that ran the rollouts.
        checkpoint: the fine-tuned checkpoint this round produced.
        rollouts: episodes run.
        successes: successful episodes.
        success_rate: successes / rollouts.
        interventions_per_episode: takeovers per episode.
        human_action_ratio: correction ticks / all ticks.
        correction_s: time under human control, all episodes [s].
        help_requests: robot help requests, all episodes.
        mean_response_delay_s: mean request -> takeover delay of answered requests [s] (NaN: none).
        safety_events: safety events, all episodes.
        rohe: successes / (correction_s + 1).
        correction_episodes: episodes recorded with source ``correction``.
        train_items: training windows of the fine-tuning (human-labelled and demonstration frames).
        rollout_wall_s: wall time of the rollouts [s].
        finetune_wall_s: wall time of the fine-tuning [s].
        eps: the CSI eps this round's rollouts ran with (NaN: the inference default).
    """

    round: int
    policy: str
    checkpoint: str
    rollouts: int
    successes: int
    success_rate: float
    interventions_per_episode: float
    human_action_ratio: float
    correction_s: float
    help_requests: int
    mean_response_delay_s: float
    safety_events: int
    rohe: float
    correction_episodes: int
    train_items: int
    rollout_wall_s: float
    finetune_wall_s: float
    eps: float = math.nan

    def to_json(self) -> str:
        d = asdict(self)
        return json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()})


def round_metrics(results: list, round_index: int, policy: str) -> RoundMetrics:
    """The rollout part of a round's metrics (checkpoint and fine-tuning fields left empty)."""
    n = len(results)
    successes = sum(bool(r.success) for r in results)
    ticks = sum(r.steps for r in results)
    corr_ticks = sum(r.correction_steps for r in results)
    corr_s = sum(r.correction_s for r in results)
    delays = [d for r in results for d in r.response_delays_s]
    return RoundMetrics(
        round=round_index, policy=policy, checkpoint="", rollouts=n, successes=successes,
        success_rate=successes / max(n, 1), interventions_per_episode=sum(r.takeovers for r in results) / max(n, 1),
        human_action_ratio=corr_ticks / max(ticks, 1), correction_s=corr_s,
        help_requests=sum(r.help_requests for r in results),
        mean_response_delay_s=sum(delays) / len(delays) if delays else math.nan,
        safety_events=sum(len(r.safety_events) for r in results), rohe=successes / (corr_s + 1.0),
        correction_episodes=sum(r.source == "correction" for r in results), train_items=0,
        rollout_wall_s=0.0, finetune_wall_s=0.0,
    )


def finetune(cfg: SapConfig, repository: Any, init: str | Path, out_dir: Path, image_size: tuple[int, int],
             horizon: int, model_cfg: Any, progress: bool = False) -> tuple[Path, int]:
    """Fine-tune ``init`` on the demonstrations + corrections of ``repository``; returns (checkpoint, items)."""
    from teleskill.data.dataset import SkillDataset
    from teleskill.skills.train import train

    task = None if cfg.run.task == "multi_skill" else cfg.run.task
    dataset = SkillDataset(
        repository, horizon=horizon, image_size=image_size, camera=cfg.run.rollout.camera, task=task,
        sources=[*cfg.demo_sources, "correction"], correction_weight=cfg.correction_weight,
        cache_dir=out_dir.parent / "cache", exclude_actors=tuple(cfg.train.exclude_actors),
        skip_failed=cfg.train.skip_failed,
    )
    tcfg = replace(cfg.train, steps=cfg.finetune_steps, epochs=0, correction_weight=cfg.correction_weight,
                   correction_share=cfg.correction_share or cfg.train.correction_share, model=model_cfg)
    result = train(tcfg, dataset, out_dir, init=init, progress=progress)
    return Path(result.checkpoint), len(dataset)


def run_sap(cfg: SapConfig, policy: str | Path, repository: Any, out_dir: str | Path,
            hub: Any = None, display: Any = None,
            progress: bool = False, on_round: Any = None) -> list[RoundMetrics]:
    """Run Algorithm 2 (see the module docstring) and return one :class:`RoundMetrics` per round.

    Args:
        cfg: rounds, rollouts, fine-tuning and the rollouts' :class:`RunConfig`.
        policy: the initial checkpoint (trained on the demonstrations in ``repository``).
        repository: a :class:`teleskill.data.repository.Repository` holding the demonstrations; the
            rollouts are recorded into it.
        out_dir: where each round's checkpoint (``round_NN/final``) and ``sap_metrics.jsonl`` go.
        hub: a console hub fed by the rollouts, or None.
        display: a live display, or None.
        progress: show the fine-tuning progress bar.
        on_round: called with each :class:`RoundMetrics` as soon as it is complete.
    """
    from teleskill.autonomy.run import build_session, load_policy, run_episodes

    cfg = replace(cfg, run=cfg.run.for_checkpoint(policy))  # the policy camera: the checkpoint's unless told
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "sap_metrics.jsonl"
    run_cfg = replace(cfg.run, episodes=cfg.rollouts)
    current = Path(policy)
    pol = load_policy(current, run_cfg)
    run_cfg = replace(run_cfg, inference=replace(run_cfg.inference, eps=pol.cfg.eps))  # keep eps every round
    initial_cal = _calibration_of(current) if cfg.recalibrate else None
    metrics: list[RoundMetrics] = []
    for r in range(cfg.rounds):
        if r > 0:
            pol = load_policy(current, run_cfg)
        session = build_session(replace(run_cfg, seed=cfg.run.seed + r * cfg.rollouts), pol, repository, hub, display)
        t0 = time.perf_counter()
        try:
            results = run_episodes(session, round_index=r)
        finally:
            session.close()
        m = round_metrics(results, r, str(current))
        m.rollout_wall_s = time.perf_counter() - t0
        m.eps = float(run_cfg.inference.eps) if run_cfg.inference.eps is not None else math.nan
        t1 = time.perf_counter()
        model = pol.model
        if m.correction_episodes == 0 and cfg.keep_without_corrections:
            # nothing new to learn: fine-tuning on the same demonstrations only perturbs the policy (the demo's
            # round without a takeover took pick-and-place from 15/20 to 12/20 on the held-out seeds)
            ckpt, items = current, 0
        else:
            ckpt, items = finetune(cfg, repository, current, out / f"round_{r:02d}", tuple(model.cfg.image_size),
                                   int(model.cfg.horizon), model.cfg, progress)
        if initial_cal is not None and ckpt != current:
            eps = _recalibrate(ckpt, repository, initial_cal, cfg)
            run_cfg = replace(run_cfg, inference=replace(run_cfg.inference, eps=eps))
        m.finetune_wall_s = time.perf_counter() - t1
        m.checkpoint, m.train_items = str(ckpt), items
        with open(log_path, "a") as f:
            f.write(m.to_json() + "\n")
        metrics.append(m)
        if on_round is not None:
            on_round(m)
        current = ckpt
    return metrics


def _calibration_of(ckpt: Path) -> dict | None:
    """The eps calibration settings in ``ckpt/calibration.json``, or None (no file: nothing to repeat)."""
    from teleskill.inference.calibrate import CALIBRATION_FILE

    path = Path(ckpt) / CALIBRATION_FILE
    if not path.exists():
        return None
    d = json.loads(path.read_text())
    return d if "eps" in d and "quantile" in d else None


def _recalibrate(ckpt: Path, repository: Any, initial: dict, cfg: SapConfig) -> float:
    """Calibrate ``ckpt`` as the initial checkpoint was (``initial``: its calibration.json) on ``repository``;
    writes ``ckpt/calibration.json`` (and the state kNN beside it) and returns the new eps."""
    from teleskill.inference.calibrate import calibrate_checkpoint
    from teleskill.inference.state_novelty import fit_state_knn_or_warn

    result, _ = calibrate_checkpoint(
        ckpt, repository.root, quantile=float(initial["quantile"]), level=float(initial["level"]),
        median_max=initial.get("median_max"), n_samples=int(initial.get("n_samples", 256)),
        k=int(initial.get("k", 64)), measure=str(initial.get("measure", "det_std")), camera=cfg.run.rollout.camera,
        task=None if cfg.run.task == "multi_skill" else cfg.run.task)
    fit_state_knn_or_warn(ckpt, repository.root, task=None if cfg.run.task == "multi_skill" else cfg.run.task)
    return float(result.eps)


def metrics_table(metrics: list[RoundMetrics]) -> Any:
    """A rich table of the rounds (success, interventions, human-action ratio, help, safety, ROHE)."""
    from rich.table import Table

    t = Table(title="shared autonomy rounds")
    for col in ("round", "success", "interv./ep", "human ratio", "help req.", "resp. delay s", "safety", "ROHE",
                "checkpoint"):
        t.add_column(col)
    for m in metrics:
        delay = "-" if math.isnan(m.mean_response_delay_s) else f"{m.mean_response_delay_s:.2f}"
        t.add_row(str(m.round), f"{m.successes}/{m.rollouts}", f"{m.interventions_per_episode:.2f}",
                  f"{m.human_action_ratio:.2f}", str(m.help_requests), delay, str(m.safety_events),
                  f"{m.rohe:.3f}", m.checkpoint)
    return t
