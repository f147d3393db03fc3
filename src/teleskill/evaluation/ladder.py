"""The learning ladder (``teleskill diagnose ladder``): where between the demonstrator and the learned policy
is task success lost?

Every rung runs on the same seeded scenes (seeds ``seed .. seed + trials - 1``, which no training or tuning
should have seen), so the drop from one rung to the next is the loss that rung adds:

1. ``operator``: the simulated operator itself, through the real teleop step (the ceiling); its episodes are
   recorded into ``OUT/operator_repo``;
2. ``action_replay``: each recorded 9-d action sequence executed open-loop through the same
   :class:`~teleskill.teleop.execute.ActionExecutor` from the same seed, on the recorded ticks
   (:func:`teleskill.sim.replay.replay_episode`): does the action representation reproduce the demonstration? Its TCP tracking error [m] says how deterministic a replay of the operator's
   own commands is in this simulator build, which separates simulator noise from learning loss;
3. ``skill_replay``: each H-step chunk of the demonstration encoded by q(z|a) (posterior mean) and decoded by
   the policy's skill decoder (the image policy's, else the privileged one's), executed open-loop from the same
   seed: does z hold the skill?
4. ``privileged``: a prior trained on the true object/target start positions instead of the image
   (:mod:`teleskill.skills.privileged`), closed-loop: can the rest of the policy do the task?
5. ``image_policy``: the image policy, closed-loop (what users run);
6. ``sap_round_N``: the image policy after each shared-autonomy round.

Rungs 4 and 6 run only when their checkpoints are given. Closed-loop rungs are :func:`teleskill.evaluation.
harness.run_trials` arms (CSI as configured); open-loop rungs run in this process.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.config import Config, num
from teleskill.evaluation.stats import wilson_interval
from teleskill.inference.config import InferenceConfig
from teleskill.sim.config import SimConfig


@dataclass
class LadderConfig(Config):
    """One ladder.

    Attributes:
        task: ``pick_place`` or ``pouring``.
        policy: the image policy's checkpoint (rung 5; its skill encoder/decoder also run rung 3, else those of
            ``privileged_policy``).
        privileged_policy: checkpoint of a prior trained with ``model.observation = "privileged"`` (rung 4).
        sap_policies: checkpoints after each shared-autonomy round, in order (rung 6).
        trials: scenes (seeds) per rung.
        seed: seed of the first scene; keep it outside every training and tuning range.
        camera: the camera the image policy sees (the one it was trained on).
        sim: simulator settings for every rung, the same as at recording (``--set sim.pick_place.fruit_x=[...]``).
        image_size: side of the operator's recorded images and of the policy camera's render [px].
        operator_max_s: simulated time cap of an operator episode [s].
        trial_max_s: simulated time cap of a closed-loop trial [s].
        csi: closed-loop rungs run with conservative skill inference on (else the CSI-off arm).
        inference: inference settings of the closed-loop rungs (``--set inference.k=16``).
        workers: parallel worker processes (operator and closed-loop rungs).
        backend: where those workers run: ``local`` or ``ray`` (:mod:`teleskill.parallel`).
        ray_address: ``ray`` only: ``auto`` joins a running cluster; empty starts a local Ray runtime.
    """

    task: str = "pick_place"
    policy: str = ""
    privileged_policy: str = ""
    sap_policies: list[str] = field(default_factory=list)
    trials: int = num(30, ge=1, le=100_000)
    seed: int = num(50_000, ge=0)
    camera: str = "front"
    sim: SimConfig = field(default_factory=SimConfig)
    image_size: int = num(64, ge=8, le=2048)
    operator_max_s: float = num(20.0, gt=0.0, le=3600.0)
    trial_max_s: float = num(30.0, gt=0.0, le=3600.0)
    csi: bool = True
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    workers: int = num(2, ge=1, le=1024)
    backend: str = "local"
    ray_address: str = ""


@dataclass
class Rung:
    """One rung's outcome.

    Attributes:
        name: rung name (see the module docstring).
        successes: successful scenes.
        trials: scenes run.
        success: per scene (in seed order), True/False.
        seeds: the scenes' seeds.
        detail: rung-specific figures (e.g. the replay's TCP tracking error [m], failure reasons).
    """

    name: str
    successes: int
    trials: int
    success: list[bool]
    seeds: list[int]
    detail: dict[str, Any] = field(default_factory=dict)

    @property
    def rate(self) -> float:
        return self.successes / max(self.trials, 1)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = wilson_interval(self.successes, self.trials)
        return {**dataclasses.asdict(self), "rate": self.rate, "wilson95": [lo, hi]}


# ---------------------------------------------------------------------------------------------- open loop
def skill_space_actions(model: Any, actions: np.ndarray) -> np.ndarray:
    """The demonstration's actions passed through the skill space: each H-step chunk (from step 0, H, 2H, ...)
    encoded by q(z|a) (posterior mean) and decoded by the skill decoder.

    Args:
        model: a trained :class:`teleskill.skills.hsn.HSN` (open-loop decoder: ``decoder_closed_loop`` off).
        actions: recorded actions (T, 9) in the units of :mod:`teleskill.spaces`.

    Returns:
        Reconstructed actions (T, 9); the last chunk is padded with the null action before encoding.
    """
    import torch

    from teleskill.errors import ConfigError
    from teleskill.spaces import null_action

    if model.cfg.decoder_closed_loop:
        raise ConfigError("skill-space replay needs an open-loop decoder (model.decoder_closed_loop = false)")
    if getattr(model.cfg, "skills_by_mode", False):
        raise ConfigError("skill-space replay needs one skill space (model.skills_by_mode = false)")
    h = int(model.cfg.horizon)
    t_len = len(actions)
    n = -(-t_len // h)
    chunks = np.empty((n, h, actions.shape[1]), np.float32)
    pad = null_action()
    pad[7] = actions[-1, 7]
    padded = np.concatenate([actions, np.tile(pad, (n * h - t_len, 1))]) if n * h > t_len else actions
    chunks[:] = padded.reshape(n, h, -1)
    with torch.no_grad():
        a = model.normalizer.normalize_actions(torch.as_tensor(chunks))
        mu, _ = model.posterior(a)
        out = model.normalizer.denormalize_actions(model.decode(mu))
    return out.double().numpy().reshape(n * h, -1)[:t_len]


def _replay_rungs(cfg: LadderConfig, repo: Any, episodes: dict[int, int], progress: bool) -> list[Rung]:
    """Rungs 2 (action replay) and 3 (skill-space replay, when a checkpoint is given) over the recorded episodes,
    each through :func:`teleskill.sim.replay.replay_episode` (the recorded simulator and executor configs, the
    one control tick, held ticks and the recorded clock)."""
    from tqdm import tqdm

    from teleskill.sim.replay import replay_episode

    model = None
    skill_ckpt = cfg.policy or cfg.privileged_policy  # the skill encoder/decoder do not see the observation
    if skill_ckpt:
        from teleskill.skills.checkpoint import load_checkpoint

        model = load_checkpoint(skill_ckpt)[0].eval()
    seeds = sorted(episodes)
    act_ok, act_err, skill_ok, skill_err = [], [], [], []
    for s in tqdm(seeds, desc=f"ladder {cfg.task} replay", unit="ep", disable=not progress):
        res = replay_episode(repo, episodes[s], cameras=())
        act_ok.append(res.success)
        act_err.append(np.linalg.norm(res.replayed_tcp - res.recorded_tcp, axis=1))
        if model is not None:
            ep = repo.load(episodes[s], cameras=[])
            res = replay_episode(repo, episodes[s], cameras=(), actions=skill_space_actions(model, ep.action))
            skill_ok.append(res.success)
            skill_err.append(np.linalg.norm(res.replayed_tcp - res.recorded_tcp, axis=1))

    def detail(errs: list[np.ndarray]) -> dict[str, Any]:
        means = [float(e.mean()) for e in errs]
        return {"tcp_error_mean_m": float(np.mean(means)), "tcp_error_max_m": float(max(e.max() for e in errs)),
                "tcp_error_mean_per_episode_m": means,
                "episodes_within_2mm": int(sum(m <= 0.002 for m in means))}

    rungs = [Rung("action_replay", sum(act_ok), len(act_ok), act_ok, seeds, detail(act_err))]
    if model is not None:
        rungs.append(Rung("skill_replay", sum(skill_ok), len(skill_ok), skill_ok, seeds,
                          {**detail(skill_err), "checkpoint": skill_ckpt}))
    return rungs


# -------------------------------------------------------------------------------------------- closed loop
def _closed_loop(cfg: LadderConfig, name: str, checkpoint: str, progress: bool) -> Rung:
    from collections import Counter

    from teleskill.evaluation.harness import EvalConfig, run_trials

    ec = EvalConfig(policy=checkpoint, task=cfg.task, trials=cfg.trials, seed=cfg.seed, csi=cfg.csi,
                    supervisor=False, workers=cfg.workers, inference=cfg.inference,
                    max_duration_s=cfg.trial_max_s, camera=cfg.camera, sim=cfg.sim,
                    record_size=(cfg.image_size, cfg.image_size), progress=progress, backend=cfg.backend,
                    ray_address=cfg.ray_address)
    trials = run_trials(ec)
    ok = [bool(t.success) for t in trials]
    reasons = Counter(t.failure or "none" for t in trials if not t.success)
    return Rung(name, sum(ok), len(ok), ok, [t.seed for t in trials],
                {"checkpoint": checkpoint, "failures": dict(reasons),
                 "mean_duration_s": float(np.mean([t.duration_s for t in trials]))})


# --------------------------------------------------------------------------------------------- the ladder
def run_ladder(cfg: LadderConfig, out_dir: str | Path, progress: bool = True) -> list[Rung]:
    """Run every rung that ``cfg`` allows; write ``ladder.json`` and ``ladder.png`` into ``out_dir``.

    The operator's episodes are kept in ``out_dir/operator_repo`` (a rerun reuses them).
    """
    from teleskill.data.repository import Repository
    from teleskill.operator.collect import CollectConfig, collect

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    root = out / "operator_repo"
    cc = CollectConfig(task=cfg.task, episodes=cfg.trials, workers=cfg.workers, seed=cfg.seed,
                       image_size=cfg.image_size, cameras=(cfg.camera,), keep_failed=True,
                       max_episode_s=cfg.operator_max_s, sim=cfg.sim, backend=cfg.backend,
                       ray_address=cfg.ray_address)
    collect(root, cc, progress=progress)
    seeds = list(range(cfg.seed, cfg.seed + cfg.trials))
    with Repository(root) as repo:
        rows = {r.seed: r for r in repo.episodes(task=cfg.task, source="scripted") if r.seed in seeds}
        op_ok = [bool(rows[s].success) if s in rows else False for s in seeds]
        rungs = [Rung("operator", sum(op_ok), len(seeds), op_ok, seeds,
                      {"recorded": len(rows), "repository": str(root)})]
        rungs += _replay_rungs(cfg, repo, {s: rows[s].id for s in seeds if s in rows}, progress)
    if cfg.privileged_policy:
        rungs.append(_closed_loop(cfg, "privileged", cfg.privileged_policy, progress))
    if cfg.policy:
        rungs.append(_closed_loop(cfg, "image_policy", cfg.policy, progress))
    for i, ckpt in enumerate(cfg.sap_policies, start=1):
        rungs.append(_closed_loop(cfg, f"sap_round_{i}", ckpt, progress))
    write_ladder(cfg, rungs, out, time.perf_counter() - t0)
    return rungs


def drops(rungs: list[Rung]) -> list[dict[str, Any]]:
    """Success-rate change from each rung to the next [fraction; negative = success lost]."""
    return [{"from": a.name, "to": b.name, "change": b.rate - a.rate} for a, b in zip(rungs, rungs[1:], strict=False)]


def write_ladder(cfg: LadderConfig, rungs: list[Rung], out: Path, wall_s: float) -> None:
    """``ladder.json`` (config, rungs, drops, wall time) and ``ladder.png`` (bars with Wilson intervals)."""
    from teleskill.config import to_dict
    from teleskill.evaluation.results import write_json

    write_json(out / "ladder.json", {"config": to_dict(cfg), "rungs": [r.to_dict() for r in rungs],
                                     "drops": drops(rungs), "wall_s": wall_s})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.3 * len(rungs) + 2, 3.2))
    rates = [r.rate * 100 for r in rungs]
    ci = [wilson_interval(r.successes, r.trials) for r in rungs]
    err = np.array([[max(r - lo * 100, 0.0) for r, (lo, _) in zip(rates, ci, strict=True)],
                    [max(hi * 100 - r, 0.0) for r, (_, hi) in zip(rates, ci, strict=True)]])
    ax.bar(range(len(rungs)), rates, yerr=err, capsize=4, color="#4c78a8")
    ax.set_xticks(range(len(rungs)), [r.name for r in rungs], rotation=20, ha="right")
    ax.set_ylabel("success [%]")
    ax.set_ylim(0, 105)
    ax.set_title(f"learning ladder: {cfg.task}, seeds {cfg.seed}..{cfg.seed + cfg.trials - 1}")
    fig.tight_layout()
    fig.savefig(out / "ladder.png", dpi=110)
    plt.close(fig)


def format_ladder(rungs: list[Rung]) -> str:
    """A plain-text table: rung, successes, Wilson 95 %, change from the rung above."""
    lines = [f"{'rung':<16} {'success':>9} {'Wilson 95 %':>13} {'change':>8}"]
    prev = None
    for r in rungs:
        lo, hi = wilson_interval(r.successes, r.trials)
        change = "" if prev is None else f"{(r.rate - prev.rate) * 100:+.0f} pp"
        lines.append(f"{r.name:<16} {r.successes:>4}/{r.trials:<4} {lo * 100:>5.0f}-{hi * 100:<5.0f}% {change:>8}")
        prev = r
    return "\n".join(lines)


def load_ladder(path: str | Path) -> dict[str, Any]:
    """A written ``ladder.json``."""
    return json.loads(Path(path).read_text())
