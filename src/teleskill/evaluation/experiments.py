"""The paper's experiments from one configuration file (``teleskill experiment paper``).

Pipeline: collect scripted demonstrations per task (:func:`teleskill.operator.collect.collect`), train
one policy per task (:func:`teleskill.skills.train.train`) or reuse given checkpoints, calibrate
``eps`` (:func:`teleskill.inference.calibrate.calibrate_checkpoint`), then the parts

``table2``       static and dynamic success per task, configuration-transition success (multi-skill);
``csi``          CSI on vs off on the same seeds: divergences, success, slow-down at high uncertainty;
``delay``        supervisor reaction delay sweep, CSI on vs off: failures and divergences;
``uncertainty``  AUROC of xi_hat for trouble within the next second and for static vs dynamic states;
``sap``          shared-autonomy rounds (:func:`teleskill.autonomy.sap.run_sap`): success and effort per round;
``rotation``     rotation-constraint validation (Fig. 5).

Every evaluation arm writes ``DIR/arms/<arm>/results.json`` and is skipped when that file exists, so
an interrupted run resumes; finished parts are kept in ``DIR/results.json`` (with the configuration and
software versions) and skipped on the next run unless ``force``. ``DIR/report.md`` / ``report.html``
are rewritten at the end from whatever parts exist.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from teleskill.autonomy.config import SapConfig
from teleskill.cameras.views import view_names
from teleskill.config import Config, num, to_dict
from teleskill.errors import ConfigError
from teleskill.evaluation.harness import EvalConfig, evaluate
from teleskill.evaluation.results import EvalResult, read_json, software_info, write_json
from teleskill.evaluation.rotation_validation import RotationSweepConfig
from teleskill.evaluation.stats import wilson_interval
from teleskill.inference.config import InferenceConfig, task_inference_config
from teleskill.sim.config import SimConfig
from teleskill.sim.tasks.registry import SCENE_TASKS, TASK_NAMES
from teleskill.skills.config import TrainConfig, demo_config, task_hsn_config

log = logging.getLogger(__name__)

PART_NAMES = ("table2", "csi", "delay", "uncertainty", "sap", "rotation")


def check_task_names(names: Any, where: str) -> None:
    """Refuse task names (dict keys or list items) outside the task registry, naming the setting."""
    bad = set(names) - set(TASK_NAMES)
    if bad:
        raise ConfigError(f"{where}: unknown task(s) {sorted(bad)}; use {', '.join(TASK_NAMES)}")


@dataclass
class CollectSection(Config):
    """Scripted demonstrations per task (seeds ``seed + 10000 * task_index + i``).

    Attributes:
        episodes: demonstrations per task (the paper's CSI study: a 70-trajectory core dataset).
        episodes_per_task: per-task demonstration counts (a task missing here gets ``episodes``).
        seed: base seed.
        image_size: camera image side [px].
        max_episode_s: time cap of a demonstration [s].
    """

    episodes: int = num(70, ge=1, le=1_000_000)
    episodes_per_task: dict[str, int] = num({}, ge=1, le=1_000_000)
    seed: int = num(100000, ge=0)

    def check(self) -> None:
        check_task_names(self.episodes_per_task, "collect.episodes_per_task")

    def episodes_for(self, task: str) -> int:
        return int(self.episodes_per_task.get(task, self.episodes))
    image_size: int = num(96, ge=8, le=4096)
    max_episode_s: float = num(25.0, gt=0.0, le=86400.0)


@dataclass
class PoliciesSection(Config):
    """Checkpoints to reuse instead of training (empty = train)."""

    pouring: str = ""
    pick_place: str = ""
    multi_skill: str = ""


@dataclass
class CalibrateSection(Config):
    """``eps`` calibration on the demonstrations (see :mod:`teleskill.inference.calibrate`).

    ``task_level`` gives a task its own ``level`` (as the demo's ``task_calibrate_level``).
    """

    enabled: bool = True
    quantile: float = num(0.95, gt=0.0, lt=1.0)
    level: float = num(0.5, gt=0.0, lt=1.0)
    task_level: dict[str, float] = num({}, gt=0.0, lt=1.0)
    median_max: float = num(0.1, ge=0.0, le=1.0)
    n_samples: int = num(256, ge=2, le=1_000_000)

    def check(self) -> None:
        check_task_names(self.task_level, "calibrate.task_level")


@dataclass
class SelectSection(Config):
    """Train several candidates of a task's policy and keep the one that succeeds most often on selection seeds.

    One recipe's training runs differ a lot (pouring, 60 tuning trials: 42 and 18 successes for two training
    seeds of one recipe). Candidate i trains with ``train.seed + i``; each is calibrated and run ``trials`` static,
    CSI-on rollouts on seeds ``seed`` .. ``seed + trials - 1``, a range no report and no tuning uses; the one with
    the most successes (the first on a tie) becomes the task's policy. Every candidate's figure is kept in
    ``results.json`` (``pipeline.select_<task>``).

    Attributes:
        candidates: per task, how many to train (a task missing here trains one).
        trials: selection rollouts per candidate.
        seed: seed of the first selection rollout.
    """

    candidates: dict[str, int] = num({}, ge=1, le=16)
    trials: int = num(20, ge=1, le=1_000_000)
    seed: int = num(90000, ge=0)

    def check(self) -> None:
        check_task_names(self.candidates, "select.candidates")


@dataclass
class Table2Section(Config):
    """Table II: trials per cell, the tasks, and whether a supervisor watches (paper: fully autonomous)."""

    trials: int = num(50, ge=1, le=1_000_000)
    tasks: list[str] = field(default_factory=lambda: list(TASK_NAMES))
    supervisor: bool = False

    def check(self) -> None:
        check_task_names(self.tasks, "table2.tasks")


@dataclass
class CsiSection(Config):
    """CSI stability study: validation rollouts per arm on the task's policy."""

    trials: int = num(30, ge=1, le=1_000_000)
    task: Literal[TASK_NAMES] = "pouring"  # the task registry's names
    dynamic: bool = False
    supervisor: bool = False


@dataclass
class DelaySection(Config):
    """Reaction-delay sweep with the supervisor on."""

    delays_s: list[float] = num([0.0, 0.3, 0.6, 1.0], ge=0.0, le=60.0)
    trials: int = num(20, ge=1, le=1_000_000)
    task: Literal[TASK_NAMES] = "pick_place"  # the task registry's names
    dynamic: bool = True


def _keep_first_demonstrations(repo_dir: Path, task: str, n: int) -> None:
    """Delete from the repository at ``repo_dir`` every episode of ``task`` but its first ``n`` demonstrations (by
    catalog id; corrections and autonomous rollouts of ``task`` go too); other tasks' episodes stay."""
    import shutil

    from teleskill.data.repository import Repository
    from teleskill.errors import ConfigError

    with Repository(repo_dir) as repo:
        rows = repo.episodes(task=task)
        demos = [r for r in rows if r.source in ("scripted", "teleop")][:n]
        if len(demos) < n:
            raise ConfigError(f"sap.start_demonstrations = {n}, but the repository holds {len(demos)} {task} "
                              "demonstrations")
        keep = {r.id for r in demos}
        for r in rows:
            if r.id not in keep:
                repo.delete(r.id)
    shutil.rmtree(Path(repo_dir) / "trash", ignore_errors=True)
    shutil.rmtree(Path(repo_dir) / "cache", ignore_errors=True)  # feature caches of the full set


@dataclass
class UncertaintySection(Config):
    """AUROC labels: trouble within the next ``horizon_s`` seconds."""

    horizon_s: float = num(1.0, gt=0.0, le=3600.0)


@dataclass
class SapSection(Config):
    """Shared-autonomy rounds (``enabled`` false skips the part); ``sap.run.task`` picks the policy.

    Attributes:
        enabled: run the part.
        sap: the rounds (:class:`teleskill.autonomy.config.SapConfig`).
        autonomy_trials: static autonomous trials (CSI on, no supervisor, the evaluation seeds) of the policy before
            the first round and of the last round's checkpoint (the target: no lower after than before); 0 skips.
        supervised_trials: static *supervised* trials (the simulated supervisor with its default thresholds and
            the rounds' reaction delay and help requests; the evaluation seeds) of the policy before the first round and of the last round's checkpoint: the human-action ratio
            of both on the same scenes. Each round draws new scenes, so the rounds' own ratios mix what the policy
            learnt with how hard its scenes were (the initial pick-and-place policy alone gave 20.8 %, 7.6 % and
            3.6 % on the three rounds' seeds, docs/results.md); this pair holds the scenes fixed. 0 skips.
        start_demonstrations: > 0: the rounds start from a policy trained (the task's recipe) on the task's first
            N demonstrations only, and the round repository keeps only those N of the task's demonstrations, so
            the rounds' corrections are the only data the start policy never saw (the paper: the first half of the
            data teleoperated, the second half corrections). "Before" in ``autonomy`` and ``supervised`` is that
            policy. 0 = the task's own policy (every demonstration; the Table II policy).
    """

    enabled: bool = True
    sap: SapConfig = field(default_factory=SapConfig)
    autonomy_trials: int = num(50, ge=0, le=1_000_000)
    supervised_trials: int = num(50, ge=0, le=1_000_000)
    start_demonstrations: int = num(0, ge=0, le=1_000_000)


@dataclass
class SceneSection(Config):
    """What the policies see and where the objects start, for every part.

    Attributes:
        camera: the policy camera of tasks not in ``task_cameras`` (``rear`` = the paper's observation camera;
            ``front`` = not occluded by the arm).
        task_cameras: per-task policy camera (``{pick_place = "wrist"}``: the demo's choice).
        record_cameras: cameras each task's demonstrations record beside its policy camera's views (none by
            default: nothing after collection reads another camera, and each rendered camera costs collection time;
            what the operator does does not depend on it).
        sim: simulator settings for collection, training data, every arm and sap (``[scene.sim.pick_place]`` ...).
    """

    camera: str = "rear"
    task_cameras: dict[str, str] = field(default_factory=dict)
    record_cameras: list[str] = field(default_factory=list)
    sim: SimConfig = field(default_factory=SimConfig)

    def camera_for(self, task: str) -> str:
        """The policy camera of ``task``: ``task_cameras[task]``, else ``camera``."""
        return self.task_cameras.get(task, self.camera)

    def check(self) -> None:
        from teleskill.sim.scene import check_camera_names

        check_camera_names(self.record_cameras, "scene.record_cameras")

    def recorded_cameras(self, task: str, trained: tuple[str, ...] | list[str] = ()) -> tuple[str, ...]:
        """The cameras ``task``'s collection records: the policy camera views
        (:func:`teleskill.cameras.views.view_names`) of every policy that trains on ``task``'s episodes, then
        ``record_cameras``. ``trained``: the tasks whose policies the run trains; the multi-skill policy trains on
        every scene task's episodes too, so with ``multi_skill`` among them a pick-and-place or pouring
        collection also records multi-skill's views (else its training finds no wrist view in pouring's episodes).
        """
        users = [task, *(["multi_skill"] if "multi_skill" in trained and task in SCENE_TASKS else [])]
        views = [v for t in users for v in view_names(self.camera_for(t))]
        return tuple(dict.fromkeys((*views, *self.record_cameras)))


@dataclass
class PaperExperimentConfig(Config):
    """Every number of ``teleskill experiment paper`` (see ``configs/experiment_paper.toml``).

    Attributes:
        train: the training of every policy (``task`` and ``camera`` are set per policy from the task and
            ``scene``); default: the 64x64 conv-encoder preset (:func:`teleskill.skills.config.demo_config`).
        train_steps: per-task optimisation steps (a task missing here gets ``train.steps``).
        task_model: per-task changes to ``train.model`` (HSNConfig field -> value), as in the demo's
            :class:`teleskill.demo.DemoConfig`: e.g. ``{pouring = {prior_history = "prev_action"}}``.
        encoder_pretrain_steps: per task, keyframe pretraining steps of a frozen encoder (as in the demo).
        prior_heads: per task, the size of the prior ensemble (``HSNConfig.prior_heads``; as in the demo).
        execute_steps: per task, ``inference.execute_steps`` of its policy in every rollout of the experiment (the
            arms, candidate selection and SAP; a task missing here gets ``eval.inference``'s), as in the demo.
        eval: the settings every evaluation arm shares (:class:`EvalConfig`); ``policy``, ``task``, ``trials``,
            ``dynamic``, ``csi``, ``supervisor`` (and ``reaction_delay_s`` in the delay sweep) are set per arm by
            the parts, ``camera`` and ``sim`` come from ``scene``.
    """

    scene: SceneSection = field(default_factory=SceneSection)
    collect: CollectSection = field(default_factory=CollectSection)
    train: TrainConfig = field(default_factory=demo_config)
    train_steps: dict[str, int] = num({}, ge=1)
    task_model: dict[str, dict[str, Any]] = field(default_factory=dict)
    encoder_pretrain_steps: dict[str, int] = num({}, ge=0, le=10_000_000)
    prior_heads: dict[str, int] = num({}, ge=1, le=64)
    execute_steps: dict[str, int] = num({}, ge=0, le=1000)
    policies: PoliciesSection = field(default_factory=PoliciesSection)
    calibrate: CalibrateSection = field(default_factory=CalibrateSection)
    select: SelectSection = field(default_factory=SelectSection)
    eval: EvalConfig = field(default_factory=EvalConfig)
    table2: Table2Section = field(default_factory=Table2Section)
    csi: CsiSection = field(default_factory=CsiSection)
    delay: DelaySection = field(default_factory=DelaySection)
    uncertainty: UncertaintySection = field(default_factory=UncertaintySection)
    sap: SapSection = field(default_factory=SapSection)
    rotation: RotationSweepConfig = field(default_factory=RotationSweepConfig)

    def check(self) -> None:
        for name in (*self.train_steps, *self.task_model, *self.encoder_pretrain_steps, *self.prior_heads,
                     *self.execute_steps, *self.scene.task_cameras):
            if name not in TASK_NAMES:
                raise ConfigError(f"unknown task {name!r} in train_steps / task_model / encoder_pretrain_steps / prior_heads / "
                                  "execute_steps / scene.task_cameras; "
                                  f"use {', '.join(TASK_NAMES)}")
        for task in {*self.task_model, *self.encoder_pretrain_steps, *self.prior_heads}:
            self.train_for(task)  # a bad field or value is refused here, before anything runs
        for task in self.execute_steps:
            task_inference_config(self.eval.inference, task, self.execute_steps, self.train_for(task).model.horizon)

    def inference_for(self, task: str) -> InferenceConfig:
        """The inference settings of ``task``'s rollouts: ``eval.inference`` with ``execute_steps[task]`` where given."""
        return task_inference_config(self.eval.inference, task, self.execute_steps)

    def train_for(self, task: str) -> TrainConfig:
        """The training of ``task``'s policy: ``train`` with that task's steps, model changes and camera."""
        return replace(self.train, task="all" if task == "multi_skill" else task, camera=self.scene.camera_for(task),
                       steps=int(self.train_steps.get(task, self.train.steps)),
                       model=task_hsn_config(self.train.model, task, self.task_model, self.encoder_pretrain_steps,
                                              self.prior_heads))


class PaperExperiment:
    """Runs the parts of :class:`PaperExperimentConfig` into ``out_dir``.

    Args:
        cfg: the configuration.
        out_dir: output folder.
        only: parts to run (empty = all of :data:`PART_NAMES`).
        force: re-run parts already in ``results.json`` (arms whose files exist are still reused).
        progress: progress bars.
    """

    def __init__(self, cfg: PaperExperimentConfig, out_dir: str | Path, only: list[str] | None = None,
                 force: bool = False, progress: bool = True) -> None:
        bad = set(only or []) - set(PART_NAMES)
        if bad:
            raise ConfigError(f"unknown part(s) {sorted(bad)}; choose from {', '.join(PART_NAMES)}")
        self.cfg, self.out, self.force, self.progress = cfg, Path(out_dir), force, progress
        self.only = list(only or PART_NAMES)
        self.results_path = self.out / "results.json"
        self.results: dict[str, Any] = read_json(self.results_path) if self.results_path.exists() else {}
        self.results["config"] = to_dict(cfg)
        self.results["software"] = software_info()
        self.results.setdefault("parts", {})
        self.results.setdefault("pipeline", {})
        self._policies: dict[str, str] = {}

    # -- pipeline: data, policies, calibration --------------------------------------------------------
    @property
    def repo_dir(self) -> Path:
        return self.out / "data" / "repo"

    def _collect(self, task: str) -> None:
        from teleskill.operator.collect import CollectConfig, collect

        c = self.cfg.collect
        cc = CollectConfig(task=task, episodes=c.episodes_for(task), workers=self.cfg.eval.workers,
                           backend=self.cfg.eval.backend, ray_address=self.cfg.eval.ray_address,
                           seed=c.seed + 10000 * TASK_NAMES.index(task), image_size=c.image_size,
                           cameras=self.cfg.scene.recorded_cameras(task, self.trained_tasks()),
                           max_episode_s=c.max_episode_s,
                           sim=self.cfg.scene.sim)
        t0 = time.perf_counter()
        rep = collect(self.repo_dir, cc, progress=self.progress)
        key, record = f"collect_{task}", {**rep.as_dict(), "wall_s": time.perf_counter() - t0}
        # a later call for a policy that also trains on this task's episodes finds them all recorded: keep the
        # record of the collection that made them
        if record.get("episodes") == 0 and key in self.results["pipeline"]:
            self.results["pipeline"][key]["rechecked"] = self.results["pipeline"][key].get("rechecked", 0) + 1
        else:
            self.results["pipeline"][key] = record

    def trained_tasks(self) -> tuple[str, ...]:
        """The tasks whose policies the configured parts train: those every part uses (not only the parts of this
        invocation, so that a later ``--only`` on the same output finds the views it needs), less those given in
        ``policies`` (a collection must record the camera views of every policy that will train on it)."""
        c = self.cfg
        used = {"table2": list(c.table2.tasks), "csi": [c.csi.task], "delay": [c.delay.task],
                "uncertainty": [], "sap": [c.sap.sap.run.task] if c.sap.enabled else [], "rotation": []}
        tasks = [t for part in PART_NAMES for t in used.get(part, [])]
        return tuple(t for t in dict.fromkeys(tasks) if not getattr(c.policies, t))

    def policy(self, task: str) -> str:
        """The checkpoint of ``task``: given, trained before, or collected + trained + calibrated now."""
        if task in self._policies:
            return self._policies[task]
        given = getattr(self.cfg.policies, task)
        if given:
            self._policies[task] = given
            return given
        done = self.out / "policies" / task / "checkpoint.txt"
        if done.exists():
            self._policies[task] = done.read_text().strip()
            return self._policies[task]
        for sub in (tuple(SCENE_TASKS) if task == "multi_skill" else (task,)):
            self._collect(sub)
        if task == "multi_skill":
            self._collect("multi_skill")
        tcfg = self.cfg.train_for(task)
        n = int(self.cfg.select.candidates.get(task, 1))
        if n > 1:
            ckpt = self._select(task, tcfg, n)
        else:
            ckpt = self._train_one(task, tcfg, self.out / "policies" / task, f"train_{task}")
        done.write_text(ckpt)
        self._save()
        self._policies[task] = ckpt
        return ckpt

    def _train_one(self, task: str, tcfg: Any, out_dir: Path, key: str, repo_dir: Path | None = None) -> str:
        """Train (and calibrate) one policy of ``task`` into ``out_dir`` on ``repo_dir`` (default: the experiment's
        repository); its figures go to ``pipeline[key]``."""
        from teleskill.skills.train import train

        repo_dir = repo_dir or self.repo_dir
        t0 = time.perf_counter()
        res = train(tcfg, repo_dir, out_dir, progress=self.progress)
        info: dict[str, Any] = {"checkpoint": str(res.checkpoint), "steps": res.steps, "metrics": res.metrics,
                                "wall_s": time.perf_counter() - t0, "seed": tcfg.seed}
        if self.cfg.calibrate.enabled:
            info["eps"] = self._calibrate(res.checkpoint, task, repo_dir)
        self.results["pipeline"][key] = info
        self._save()
        return str(res.checkpoint)

    def _select(self, task: str, tcfg: Any, n: int) -> str:
        """Train ``n`` candidates of ``task`` and return the checkpoint of the best on the selection seeds."""
        sel = self.cfg.select
        rows: list[dict[str, Any]] = self.results["pipeline"].setdefault(f"select_{task}", [])
        for i in range(n):
            cand = self.out / "policies" / task / f"candidate_{i}"
            if i < len(rows) and Path(rows[i]["checkpoint"]).exists():
                continue  # resumed: trained and selected before
            ckpt = self._train_one(task, replace(tcfg, seed=tcfg.seed + i), cand, f"train_{task}_candidate_{i}")
            ecfg = replace(self.cfg.eval, policy=ckpt, task=task, trials=sel.trials, seed=sel.seed, dynamic=False,
                           csi=True, supervisor=False, videos=[], progress=self.progress,
                           camera=self.cfg.scene.camera_for(task), sim=self.cfg.scene.sim,
                           inference=self.cfg.inference_for(task))
            res = evaluate(ecfg, cand / "select")
            rows[i:] = [{"candidate": i, "seed": tcfg.seed + i, "checkpoint": ckpt,
                         "successes": res.summary.successes, "trials": res.summary.trials}]
            self._save()
        best = max(range(n), key=lambda i: (rows[i]["successes"], -i))
        log.info("%s: candidate %d of %d selected (%s successes on the selection seeds)", task, best, n,
                 ", ".join(f"{r['successes']}/{r['trials']}" for r in rows))
        pipe = self.results["pipeline"]
        pipe[f"train_{task}"] = {**pipe.get(f"train_{task}_candidate_{best}", {}), "selected_candidate": best}
        return str(rows[best]["checkpoint"])

    def _calibrate(self, ckpt: str | Path, task: str, repo_dir: Path) -> float:
        """eps of ``ckpt`` from ``repo_dir``'s demonstrations (``calibrate`` section; written beside the checkpoint),
        and the state kNN of measure ``state_knn`` beside it (logged in every rollout; seconds)."""
        from teleskill.inference.calibrate import calibrate_checkpoint
        from teleskill.inference.state_novelty import fit_state_knn_or_warn

        c = self.cfg.calibrate
        only = None if task == "multi_skill" else task
        cal, _ = calibrate_checkpoint(ckpt, repo_dir, c.quantile, c.task_level.get(task, c.level), c.median_max, c.n_samples,
                                      k=self.cfg.eval.inference.k, task=only, camera=self.cfg.scene.camera_for(task))
        fit_state_knn_or_warn(ckpt, repo_dir, task=only)
        return float(cal.eps)

    # -- arms -----------------------------------------------------------------------------------------
    def arm(self, name: str, task: str, policy: str | None = None, **kw: Any) -> EvalResult:
        """Run (or reuse) the evaluation arm ``name`` of ``task``'s policy (or of checkpoint ``policy``); ``kw`` sets
        :class:`EvalConfig` fields."""
        path = self.out / "arms" / name / "results.json"
        if path.exists():
            return EvalResult.from_dict(read_json(path))
        kw.setdefault("inference", self.cfg.inference_for(task))
        cfg = replace(self.cfg.eval, policy=policy or self.policy(task), task=task, progress=self.progress,
                      camera=self.cfg.scene.camera_for(task), sim=self.cfg.scene.sim, **kw)
        return evaluate(cfg, path.parent)

    def _arm_entry(self, name: str, res: EvalResult) -> dict:
        from dataclasses import asdict

        return {"summary": asdict(res.summary), "result_file": f"arms/{name}/results.json",
                "trials_per_minute": res.trials_per_minute, "wall_s": res.wall_s, "videos": res.videos,
                "retries": res.retries}

    # -- parts ----------------------------------------------------------------------------------------
    def part_table2(self) -> dict:
        t = self.cfg.table2
        cells, arms, trans = [], {}, {"needed": 0, "ok": 0}
        for task in t.tasks:
            for cond in ("static", "dynamic"):
                name = f"table2_{task}_{cond}"
                res = self.arm(name, task, trials=t.trials, dynamic=cond == "dynamic", supervisor=t.supervisor)
                s = res.summary
                cells.append({"task": task, "condition": cond, "successes": s.successes, "trials": s.trials,
                              "rate": s.success_rate, "ci95": s.success_ci95})
                arms[name] = self._arm_entry(name, res)
                if task == "multi_skill":
                    trans["needed"] += s.transitions_needed
                    trans["ok"] += s.transitions_ok
        out: dict[str, Any] = {"cells": cells, "arms": arms}
        if "multi_skill" in t.tasks:
            n, k = trans["needed"], trans["ok"]
            out["transition"] = {**trans, "rate": k / n if n else float("nan"), "ci95": wilson_interval(k, n)}
        return out

    def part_csi(self) -> dict:
        c = self.cfg.csi
        arms = {}
        for csi in (True, False):
            name = f"csi_{'on' if csi else 'off'}"
            arms[name] = self._arm_entry(name, self.arm(name, c.task, trials=c.trials, csi=csi, dynamic=c.dynamic,
                                                        supervisor=c.supervisor))
        return {"arms": arms}

    def part_delay(self) -> dict:
        d = self.cfg.delay
        points, arms = [], {}
        for delay in d.delays_s:
            for csi in (True, False):
                name = f"delay_{delay:g}s_csi_{'on' if csi else 'off'}"
                res = self.arm(name, d.task, trials=d.trials, csi=csi, dynamic=d.dynamic, supervisor=True,
                               reaction_delay_s=float(delay))
                s = res.summary
                points.append({"delay_s": float(delay), "csi": csi, "trials": s.trials,
                               "failure_rate": 1.0 - s.success_rate, "divergences": s.divergences,
                               "safety_events_per_trial": s.safety_events_per_trial,
                               "takeovers_per_trial": s.takeovers_per_trial})
                arms[name] = self._arm_entry(name, res)
        return {"points": points, "arms": arms}

    def part_uncertainty(self) -> dict:
        from teleskill.evaluation.uncertainty_quality import measure_rows, predictive_auroc, shift_auroc

        h = self.cfg.uncertainty.horizon_s
        rows = []
        arm_dir = self.out / "arms"

        def load(name: str) -> list | None:
            p = arm_dir / name / "results.json"
            return EvalResult.from_dict(read_json(p)).trials if p.exists() else None

        names = sorted(p.name for p in arm_dir.iterdir()) if arm_dir.exists() else []
        for name in names:
            if name.endswith("csi_off"):  # no uncertainty without dropout
                continue
            trials = load(name) or []
            for kind in ("failure", "takeover"):
                r = predictive_auroc(trials, kind, h)
                if r["positives"]:
                    rows.append({"source": name, **r})
        measures: dict[str, list[dict]] = {}  # every logged measure on the Table II rollouts (issue 16)
        for task in self.cfg.table2.tasks:
            st, dy = load(f"table2_{task}_static"), load(f"table2_{task}_dynamic")
            if st is not None and dy is not None:
                rows.append({"source": f"table2_{task}", **shift_auroc(st, dy)})
                measures[f"table2_{task}"] = measure_rows(st + dy, horizons_s=(h, 3.0), n_boot=200, lead_s=0.5)
        return {"rows": rows, "horizon_s": h, "measures": measures}

    def part_sap(self) -> dict:
        s = self.cfg.sap
        if not s.enabled:
            return {"unavailable": "disabled in the configuration (sap.enabled = false)"}
        from teleskill.autonomy.sap import run_sap
        from teleskill.data.repository import Repository

        task = s.sap.run.task
        sap_repo = self.out / "sap" / "repo"
        ckpt = self.policy(task)  # also collects the task's demonstrations
        made = sap_repo.parent / "repo_made_with.json"  # which demonstrations the round repository started from
        if sap_repo.exists() and made.exists():
            was = json.loads(made.read_text()).get("start_demonstrations", 0)
            if was != s.start_demonstrations:
                from teleskill.errors import ConfigError

                raise ConfigError(f"{sap_repo} was made with sap.start_demonstrations = {was}, not "
                                  f"{s.start_demonstrations}: move {sap_repo.parent} and {self.out / 'arms'}/sap_* "
                                  "aside to run the part with the new setting")
        if not sap_repo.exists():  # a copy: the rounds' rollouts must not leak into the other policies' data
            import shutil

            if not self.repo_dir.exists():
                self._collect("pouring" if task == "multi_skill" else task)
            tmp = sap_repo.with_name("repo.partial")
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(self.repo_dir, tmp)
            if s.start_demonstrations:
                _keep_first_demonstrations(tmp, task, s.start_demonstrations)
            tmp.rename(sap_repo)
            made.write_text(json.dumps({"start_demonstrations": s.start_demonstrations}))
        start = self._sap_start_policy(task, sap_repo) if s.start_demonstrations else None
        ckpt = start or ckpt
        sap_cfg = replace(s.sap, run=replace(s.sap.run, sim=self.cfg.scene.sim, inference=self.cfg.inference_for(task),
                                             rollout=replace(s.sap.run.rollout, camera=self.cfg.scene.camera_for(task))))
        with Repository(sap_repo) as repo:
            metrics = run_sap(sap_cfg, ckpt, repo, self.out / "sap")
        from dataclasses import asdict

        out: dict[str, Any] = {"rounds": [asdict(m) for m in metrics]}
        if start:
            out["start_policy"] = {"checkpoint": start, "demonstrations": s.start_demonstrations}
        if s.autonomy_trials and metrics:
            out["autonomy"] = self._sap_autonomy(task, Path(metrics[-1].checkpoint), s.autonomy_trials, sap_repo,
                                                 start)
        if s.supervised_trials and metrics:
            out["supervised"] = self._sap_supervised(task, Path(metrics[-1].checkpoint), s.supervised_trials, sap_repo,
                                                     start)
        return out

    def _sap_start_policy(self, task: str, repo_dir: Path) -> str:
        """The rounds' start policy with ``sap.start_demonstrations``: ``task``'s recipe trained on ``repo_dir``
        (which holds only the first N of the task's demonstrations), calibrated there; trained once (resumable)."""
        done = self.out / "sap" / "start_policy" / "checkpoint.txt"
        if done.exists():
            return done.read_text().strip()
        ckpt = self._train_one(task, self.cfg.train_for(task), done.parent, f"train_sap_start_{task}", repo_dir)
        done.parent.mkdir(parents=True, exist_ok=True)
        done.write_text(ckpt)
        return ckpt

    def _sap_supervised(self, task: str, tuned: Path, trials: int, repo_dir: Path, start: str | None = None) -> dict:
        """The human-action ratio of ``task``'s policy before the first round and of ``tuned`` after the last, each
        supervised on the same evaluation seeds (the rounds' help requests and reaction delay; the evaluation
        harness's supervisor, i.e. the default ``SupervisorConfig``)."""
        run = self.cfg.sap.sap.run
        kw = {"trials": trials, "csi": True, "dynamic": False, "supervisor": True,
              "help_requests": run.inference.help_enabled, "reaction_delay_s": run.factors.reaction_delay_s}
        before = self.arm("sap_supervised_before", task, policy=start, **kw)
        after = self._tuned_arm("sap_supervised_after", task, tuned, repo_dir, **kw)

        def row(arm: str, r: EvalResult) -> dict:
            steps = sum(t.steps for t in r.trials)
            reasons: dict[str, int] = {}
            for t in r.trials:
                first = next((e["reason"] for e in t.events if e["kind"] == "takeover"), None)
                if first is not None:
                    reasons[first] = reasons.get(first, 0) + 1
            return {"arm": arm, "trials": len(r.trials), "successes": r.summary.successes,
                    "human_action_ratio": sum(t.correction_steps for t in r.trials) / max(steps, 1),
                    "episodes_with_takeover": sum(t.takeovers > 0 for t in r.trials),
                    "help_requests": sum(t.help_requests for t in r.trials), "first_takeover_reasons": reasons}

        b, a = row("sap_supervised_before", before), row("sap_supervised_after", after)
        fall = 1.0 - a["human_action_ratio"] / b["human_action_ratio"] if b["human_action_ratio"] > 0 else math.nan
        return {"before": b, "after": a, "relative_fall": fall, "fell_by_a_third": bool(fall >= 1.0 / 3.0),
                "seeds": [self.cfg.eval.seed, self.cfg.eval.seed + trials - 1]}

    def _tuned_arm(self, name: str, task: str, tuned: Path, repo_dir: Path, **kw: Any) -> EvalResult:
        """Run (or reuse) arm ``name`` of the fine-tuned checkpoint ``tuned`` (calibrated like the first policy, on
        the round repository, unless it already is)."""
        path = self.out / "arms" / name / "results.json"
        if path.exists():
            return EvalResult.from_dict(read_json(path))
        if self.cfg.calibrate.enabled and not (tuned / "calibration.json").exists():
            self._calibrate(tuned, task, repo_dir)
        cfg = replace(self.cfg.eval, policy=str(tuned), task=task, progress=self.progress,
                      camera=self.cfg.scene.camera_for(task), sim=self.cfg.scene.sim,
                      inference=self.cfg.inference_for(task), **kw)
        return evaluate(cfg, path.parent)

    def _sap_autonomy(self, task: str, tuned: Path, trials: int, repo_dir: Path, start: str | None = None) -> dict:
        """Autonomous success (static, CSI on, no supervisor, seeds ``eval.seed``..) of ``task``'s policy before the
        first round and of ``tuned`` after the last; ``tuned`` gets its own eps, calibrated like the first policy's
        (on the round repository, which holds the corrections it was fine-tuned on). The Table II static arm is
        reused as "before" when it ran the same trials without a supervisor."""
        t2 = self.cfg.table2
        name = (f"table2_{task}_static" if trials == t2.trials and not t2.supervisor and start is None
                and (self.out / "arms" / f"table2_{task}_static" / "results.json").exists() else "sap_before")
        before = self.arm(name, task, policy=start, trials=trials, csi=True, dynamic=False, supervisor=False)
        after = self._tuned_arm("sap_after", task, tuned, repo_dir, trials=trials, csi=True, dynamic=False,
                                supervisor=False)

        def row(arm: str, r: EvalResult) -> dict:
            s = r.summary
            return {"arm": arm, "successes": s.successes, "trials": s.trials, "rate": s.success_rate,
                    "ci95": s.success_ci95}

        b, a = row(name, before), row("sap_after", after)
        return {"before": b, "after": a, "held": a["successes"] >= b["successes"],
                "seeds": [self.cfg.eval.seed, self.cfg.eval.seed + trials - 1]}

    def part_rotation(self) -> dict:
        from teleskill.evaluation.rotation_validation import rotation_validation

        return rotation_validation(self.cfg.rotation)

    # -- driver ---------------------------------------------------------------------------------------
    def _save(self) -> None:
        write_json(self.results_path, self.results)

    def run(self) -> dict:
        """Run the selected parts (skipping finished ones), save results.json and write the report."""
        from teleskill.evaluation.report import write_report

        self.out.mkdir(parents=True, exist_ok=True)
        for name in self.only:
            if name in self.results["parts"] and not self.force:
                log.info("part %s: already in %s, skipped", name, self.results_path)
                continue
            t0 = time.perf_counter()
            part = getattr(self, f"part_{name}")()
            part["wall_s"] = time.perf_counter() - t0
            self.results["parts"][name] = part
            log.info("part %s: %.1f s", name, part["wall_s"])
            self._save()
        write_report(self.results, self.out, title="teleskill: the paper's experiments in simulation")
        return self.results
