"""Headless, parallel, resumable collection of scripted demonstrations into a repository.

Each worker (a local process or a Ray actor, :mod:`teleskill.parallel`) builds its own simulated
workcell once and runs whole episodes: ``workcell.reset(seed)``, a :class:`ScriptedOperator` driving a
:class:`teleskill.teleop.session.TeleopSession` (so every demonstration passes through the real
teleop step), camera images rendered at record time. Episode ``i`` uses seed ``base_seed + i``, so a
collection is deterministic for its seed; seeds already in the repository (same task, source
``scripted``) are skipped, so an interrupted run continues where it stopped.

One writer per repository: a worker records each episode into a private scratch repository and sends
the finished file back; the calling process (the driver) alone writes the repository and its catalog
(:func:`teleskill.data.adopt.adopt_episode`), as each episode arrives, so Ctrl-C keeps every episode
that finished and a worker that dies mid-episode leaves nothing behind (its episode is re-run).
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from teleskill.config import Config, num
from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.planner import PlannerConfig
from teleskill.sim.config import SimConfig


@dataclass
class CollectConfig(Config):
    """What to collect.

    Attributes:
        task: ``pouring``, ``pick_place`` or ``multi_skill``.
        episodes: episodes wanted (seeds ``seed .. seed + episodes - 1``).
        workers: parallel worker processes (Ray: actors of one CPU).
        backend: ``local`` (processes on this machine) or ``ray`` (:mod:`teleskill.parallel`).
        ray_address: ``ray`` only: ``auto`` joins a running cluster; empty starts a local Ray runtime.
        seed: base seed.
        dynamic: moving-object disturbances on.
        image_size: side of the square rear and front camera images [px].
        cameras: cameras to record.
        keep_failed: save failed episodes (success False, reason in metadata); False: skip them.
        max_episode_s: simulated time cap of one episode [s].
        factors: the operator's :class:`HumanFactors`.
        planner: the operator's task plan (:class:`PlannerConfig`: waypoints, dwell times).
        sim: simulator settings (``--set sim.pick_place.fruit_x=[0.3, 0.34]``).
    """

    task: str = "pouring"
    episodes: int = num(10, ge=1, le=1_000_000)
    workers: int = num(2, ge=1, le=256)
    backend: str = "local"
    ray_address: str = ""
    seed: int = num(0, ge=0)
    dynamic: bool = False
    image_size: int = num(96, ge=8, le=4096)
    cameras: tuple[str, ...] = ("rear", "front")
    keep_failed: bool = True
    max_episode_s: float = num(25.0, gt=0.0, le=86400.0)
    factors: HumanFactors = field(default_factory=HumanFactors)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    sim: SimConfig = field(default_factory=SimConfig)


@dataclass
class EpisodeSummary:
    """Outcome of one scripted episode (JSON-friendly).

    Attributes:
        seed: episode seed.
        success: task success per the simulator's evaluator.
        episode_id: repository id, or None when not saved.
        steps: recorded steps.
        sim_time_s: simulated duration [s].
        safety_events: number of safety events the simulator raised.
        reason: how the episode ended (``operator``, ``timeout``, ``failed``).
        failure: failure flags of the evaluator (names), empty on success.
        mistake: the operator's mistake kind, or None.
        wall_s: wall-clock duration [s].
    """

    seed: int
    success: bool
    episode_id: int | None
    steps: int
    sim_time_s: float
    safety_events: int
    reason: str
    failure: list[str]
    mistake: str | None
    wall_s: float


@dataclass
class CollectReport:
    """A collection run: the episodes run now, the seeds found already present, and the episodes re-run
    because their worker died."""

    episodes: list[EpisodeSummary]
    skipped_seeds: list[int]
    wall_s: float
    retries: int = 0

    def success_rate(self) -> float:
        return sum(e.success for e in self.episodes) / max(len(self.episodes), 1)

    def safety_rate(self) -> float:
        return sum(e.safety_events > 0 for e in self.episodes) / max(len(self.episodes), 1)

    def episodes_per_minute(self) -> float:
        return 60.0 * len(self.episodes) / max(self.wall_s, 1e-9)

    def as_dict(self) -> dict[str, Any]:
        return {
            "episodes": len(self.episodes),
            "skipped_seeds": len(self.skipped_seeds),
            "success_rate": self.success_rate(),
            "safety_event_rate": self.safety_rate(),
            "episodes_per_minute": self.episodes_per_minute(),
            "mean_sim_time_s": sum(e.sim_time_s for e in self.episodes) / max(len(self.episodes), 1),
            "wall_s": self.wall_s,
            "retries": self.retries,
        }


def evaluation_info(workcell: Any) -> tuple[bool, dict[str, Any]]:
    """``(success, info)`` of the workcell's task now: evaluator flags and safety events (JSON-friendly)."""
    status = workcell.evaluate()
    info: dict[str, Any] = {}
    if dataclasses.is_dataclass(status):
        for k, v in dataclasses.asdict(status).items():
            if isinstance(v, bool | int | float | str) and not (isinstance(v, float) and math.isnan(v)):
                info[k] = v
    failures = getattr(getattr(workcell, "task", None), "failure_flags", ())
    info["failure_flags"] = sorted(k for k, v in (getattr(status, "flags", None) or {}).items()
                                   if v and k in failures)
    events = list(getattr(workcell, "safety_events", []))
    info["safety_events"] = [str(e) for e in events]
    return bool(status.success), info


def failure_flags(info: dict[str, Any]) -> list[str]:
    """Names of the task's latched failure flags that are set (e.g. ``beads_spilled``), plus the status's
    ``failure`` when it is not one of them."""
    flags = list(info.get("failure_flags", []))
    failure = info.get("failure")
    if isinstance(failure, str) and failure not in flags:
        flags.append(failure)
    return sorted(flags)


class EpisodeRunner:
    """One workcell, one scripted operator, one session: runs seeded episodes back to back.

    Args:
        config: :class:`CollectConfig`.
        repository: a :class:`teleskill.data.repository.Repository`, or None to record nothing.
    """

    def __init__(self, config: CollectConfig, repository: Any = None):
        from teleskill.operator.demonstrator import ScriptedOperator
        from teleskill.sim import make_workcell
        from teleskill.teleop.session import SessionConfig, SimImageSource, TeleopSession

        self.config = config
        self._metadata: dict[str, Any] = {}  # the running episode's metadata (``run``), completed by ``_reset``
        self.workcell = make_workcell(config.task, config=config.sim, seed=config.seed,
                                      dynamic=config.dynamic)
        self.operator = ScriptedOperator(self.workcell, config.task, config.factors, seed=config.seed,
                                         planner_config=config.planner)
        size = (config.image_size, config.image_size)
        images = SimImageSource(self.workcell, {c: size for c in config.cameras}) if repository is not None else None
        self.session = TeleopSession(
            self.workcell.robot, self.operator, images, repository, config.task,
            SessionConfig(max_episode_s=config.max_episode_s, source="scripted", keep_failed=config.keep_failed,
                          status_line=False),
            reset_fn=self._reset, evaluate_fn=lambda: evaluation_info(self.workcell),
        )

    def _reset(self, seed: int | None) -> None:
        self.workcell.reset(seed)
        self.operator.reset(int(seed or 0))
        # the sub-task is drawn by this reset, which the session runs before it opens the episode (and copies
        # the metadata): read before, it named the previous episode's sub-task
        self._metadata["sub_task"] = getattr(self.workcell, "task_name", None)

    def run(self, seed: int) -> EpisodeSummary:
        """Run and (when a repository is set) record the episode of ``seed`` (its metadata holds the sim config)."""
        from teleskill.config import to_dict

        t0 = time.perf_counter()
        self._metadata = {"seed": seed, "dynamic": self.config.dynamic, "sub_task": None,
                          "sim": to_dict(self.config.sim)}
        res = self.session.run_episode(seed=seed, metadata=self._metadata)
        info = res.metadata.get("evaluation", {})
        mistake = self.operator.log.mistake
        return EpisodeSummary(
            seed=seed, success=bool(res.success), episode_id=res.episode_id, steps=res.steps,
            sim_time_s=res.duration_s, safety_events=len(info.get("safety_events", [])), reason=res.reason,
            failure=failure_flags(info), mistake=mistake.kind if mistake else None,
            wall_s=time.perf_counter() - t0,
        )


@dataclass
class CollectedEpisode:
    """What a collection worker sends back: the summary and, when recorded, the finished episode file.

    Attributes:
        summary: the episode's :class:`EpisodeSummary` (``episode_id`` None until the driver records it).
        file: the episode file's bytes, or None when nothing was saved.
        success: the file's success label.
    """

    summary: EpisodeSummary
    file: bytes | None = None
    success: bool | None = None


class CollectWorker:
    """An :class:`EpisodeRunner` recording into a private scratch repository (the parallel worker of ``collect``).

    Args:
        config: what to collect.
        record: record episodes (False: run them only, nothing is sent back but the summary).
    """

    def __init__(self, config: CollectConfig, record: bool) -> None:
        from teleskill.data.repository import Repository

        self._tmp = tempfile.mkdtemp(prefix="teleskill-collect-") if record else None
        self.scratch = Repository(self._tmp) if self._tmp is not None else None
        self.runner = EpisodeRunner(config, self.scratch)

    def run(self, seed: int) -> CollectedEpisode:
        from teleskill.data.episode_file import labels_path, read_labels

        summary = self.runner.run(seed)
        if self.scratch is None or summary.episode_id is None:
            return CollectedEpisode(summary)
        path = self.scratch.path_of(summary.episode_id)
        out = CollectedEpisode(summary, path.read_bytes(), read_labels(path).get("success"))
        path.unlink()
        labels_path(path).unlink(missing_ok=True)
        self.scratch.catalog.remove(summary.episode_id)
        summary.episode_id = None
        return out

    def close(self) -> None:
        self.runner.workcell.close()
        if self.scratch is not None:
            self.scratch.close()
            shutil.rmtree(self._tmp, ignore_errors=True)


def existing_seeds(repository: Any, task: str) -> set[int]:
    """Seeds of the scripted episodes of ``task`` already in ``repository``."""
    return {r.seed for r in repository.episodes(task=task, source="scripted") if r.seed is not None}


def collect(root: str | Path | None, config: CollectConfig, progress: bool = True, backend: Any = None) -> CollectReport:
    """Collect ``config.episodes`` seeded scripted episodes into the repository at ``root``.

    Args:
        root: repository folder (created if missing), or None to run without recording (evaluation).
        config: :class:`CollectConfig`.
        progress: show a tqdm progress bar on stderr.
        backend: a :class:`teleskill.parallel.Backend` instead of ``config.backend``.

    Returns:
        A :class:`CollectReport` of the episodes run now (seeds already present are skipped).
    """
    from teleskill.parallel import WorkerSpec, make_backend, run_trials

    seeds = list(range(config.seed, config.seed + config.episodes))
    skipped: list[int] = []
    repo = None
    if root is not None:
        from teleskill.data.adopt import adopt_episode
        from teleskill.data.repository import Repository

        repo = Repository(root)  # this process is the repository's only writer; workers use scratch ones
    # Episodes are adopted in seed order whatever order the workers finish in, so that the same
    # command gives the same episode ids (and so the same training split and item order) every time.
    pending: dict[int, CollectedEpisode] = {}
    queue = list(seeds)

    def adopt_ready(flush: bool = False) -> None:
        while queue and (queue[0] in pending or flush):
            got = pending.pop(queue.pop(0), None)
            if got is not None and got.file is not None:
                got.summary.episode_id = adopt_episode(repo, got.file, got.success)

    def keep(seed: int, got: CollectedEpisode) -> EpisodeSummary:
        pending[seed] = got
        adopt_ready()
        return got.summary

    try:
        if repo is not None:
            repo.claim_writer(f"teleskill collect {config.task}")  # a second collection here is refused
            have = existing_seeds(repo, config.task)
            skipped = [s for s in seeds if s in have]
            seeds = [s for s in seeds if s not in have]
            queue[:] = seeds

        if backend is None:
            backend = make_backend(config.backend, config.workers, config.ray_address)
        run = run_trials(seeds, WorkerSpec(CollectWorker, (config, repo is not None)), backend,
                         desc=f"collect {config.task}", unit="ep", progress=progress, on_result=keep,
                         postfix=lambda out: {"success": f"{sum(r.success for r in out)}/{len(out)}"})
    finally:
        if repo is not None:
            try:
                adopt_ready(flush=True)  # seeds that never came back (or an interrupted run) block no others
            finally:
                repo.close()
    return CollectReport(run.results, skipped, run.wall_s, run.retries)
