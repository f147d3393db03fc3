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

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from teleskill.autonomy.config import SapConfig
from teleskill.config import to_dict
from teleskill.errors import ConfigError
from teleskill.evaluation.harness import EvalConfig, evaluate
from teleskill.evaluation.results import EvalResult, read_json, software_info, write_json
from teleskill.evaluation.rotation_validation import RotationSweepConfig
from teleskill.evaluation.stats import wilson_interval
from teleskill.sim.tasks.registry import SCENE_TASKS, TASK_NAMES

log = logging.getLogger(__name__)

PART_NAMES = ("table2", "csi", "delay", "uncertainty", "sap", "rotation")


@dataclass
class CollectSection:
    """Scripted demonstrations per task (seeds ``seed + 10000 * task_index + i``).

    Attributes:
        episodes: demonstrations per task (the paper's CSI study: a 70-trajectory core dataset).
        seed: base seed.
        image_size: camera image side [px].
        max_episode_s: time cap of a demonstration [s].
    """

    episodes: int = 70
    seed: int = 100000
    image_size: int = 96
    max_episode_s: float = 25.0


@dataclass
class TrainSection:
    """Policy training.

    Attributes:
        preset: ``teleskill.skills.config.PRESETS`` name (``demo`` or ``default``).
        overrides: dotted :class:`TrainConfig` overrides (``steps=1500``, ``model.image_size=[48, 48]``, ...).
    """

    preset: str = "demo"
    overrides: list[str] = field(default_factory=list)


@dataclass
class PoliciesSection:
    """Checkpoints to reuse instead of training (empty = train)."""

    pouring: str = ""
    pick_place: str = ""
    multi_skill: str = ""


@dataclass
class CalibrateSection:
    """``eps`` calibration on the demonstrations (see :mod:`teleskill.inference.calibrate`)."""

    enabled: bool = True
    quantile: float = 0.95
    level: float = 0.5
    median_max: float = 0.1
    n_samples: int = 256


@dataclass
class EvalSection:
    """Settings shared by every evaluation arm.

    Attributes:
        seed: seed of trial 0 of every arm (trial i: ``seed + i``, the same in every arm).
        workers: parallel worker processes (Ray: actors of one CPU), for collection and every arm.
        backend: ``local`` or ``ray`` (:mod:`teleskill.parallel`), for collection and every arm.
        ray_address: ``ray`` only: ``auto`` joins a running cluster; empty starts a local Ray runtime.
        checkpoint_via: ``ray`` only: ``object_store`` ships checkpoints to the workers; ``shared`` passes paths.
        inference: :class:`InferenceConfig` overrides (``k=64`` ...).
        max_duration_s: episode time cap [s].
        record_size: policy camera render size [px].
        high_xi_hat_threshold: fixed high-uncertainty threshold (0 = use ``high_quantile``).
        high_quantile: per-arm quantile of robot-tick xi_hat that defines "high uncertainty".
        help_requests: the CSI-on policy may request help.
        reaction_delay_s: supervisor reaction delay where a supervisor is used (outside the sweep) [s].
        videos: trials to film per arm (``first_success``, ``first_failure``).
    """

    seed: int = 0
    workers: int = 2
    backend: str = "local"
    ray_address: str = ""
    checkpoint_via: str = "object_store"
    inference: list[str] = field(default_factory=list)
    max_duration_s: float = 25.0
    record_size: tuple[int, int] = (96, 96)
    high_xi_hat_threshold: float = 0.0
    high_quantile: float = 0.8
    help_requests: bool = True
    reaction_delay_s: float = 0.15
    videos: list[str] = field(default_factory=list)


@dataclass
class Table2Section:
    """Table II: trials per cell, the tasks, and whether a supervisor watches (paper: fully autonomous)."""

    trials: int = 50
    tasks: list[str] = field(default_factory=lambda: list(TASK_NAMES))
    supervisor: bool = False


@dataclass
class CsiSection:
    """CSI stability study: validation rollouts per arm on the task's policy."""

    trials: int = 30
    task: str = "pouring"
    dynamic: bool = False
    supervisor: bool = False


@dataclass
class DelaySection:
    """Reaction-delay sweep with the supervisor on."""

    delays_s: list[float] = field(default_factory=lambda: [0.0, 0.3, 0.6, 1.0])
    trials: int = 20
    task: str = "pick_place"
    dynamic: bool = True


@dataclass
class UncertaintySection:
    """AUROC labels: trouble within the next ``horizon_s`` seconds."""

    horizon_s: float = 1.0


@dataclass
class SapSection:
    """Shared-autonomy rounds (``enabled`` false skips the part); ``sap.run.task`` picks the policy."""

    enabled: bool = True
    sap: SapConfig = field(default_factory=SapConfig)


@dataclass
class SceneSection:
    """What the policies see and where the objects start, for every part.

    Attributes:
        camera: the policy camera (``rear`` = the paper's observation camera; ``front`` = not occluded by the arm).
        sim: simulator overrides (``SimConfig`` dotted keys) for collection, training data and every arm.
    """

    camera: str = "rear"
    sim: list[str] = field(default_factory=list)


@dataclass
class PaperExperimentConfig:
    """Every number of ``teleskill experiment paper`` (see ``configs/experiment_paper.toml``)."""

    scene: SceneSection = field(default_factory=SceneSection)
    collect: CollectSection = field(default_factory=CollectSection)
    train: TrainSection = field(default_factory=TrainSection)
    policies: PoliciesSection = field(default_factory=PoliciesSection)
    calibrate: CalibrateSection = field(default_factory=CalibrateSection)
    eval: EvalSection = field(default_factory=EvalSection)
    table2: Table2Section = field(default_factory=Table2Section)
    csi: CsiSection = field(default_factory=CsiSection)
    delay: DelaySection = field(default_factory=DelaySection)
    uncertainty: UncertaintySection = field(default_factory=UncertaintySection)
    sap: SapSection = field(default_factory=SapSection)
    rotation: RotationSweepConfig = field(default_factory=RotationSweepConfig)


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
        cc = CollectConfig(task=task, episodes=c.episodes, workers=self.cfg.eval.workers,
                           backend=self.cfg.eval.backend, ray_address=self.cfg.eval.ray_address,
                           seed=c.seed + 10000 * TASK_NAMES.index(task), image_size=c.image_size,
                           max_episode_s=c.max_episode_s, sim=list(self.cfg.scene.sim))
        t0 = time.perf_counter()
        rep = collect(self.repo_dir, cc, progress=self.progress)
        self.results["pipeline"][f"collect_{task}"] = {**rep.as_dict(), "wall_s": time.perf_counter() - t0}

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
        from teleskill.config import apply_overrides
        from teleskill.skills.config import PRESETS
        from teleskill.skills.train import train

        for sub in (tuple(SCENE_TASKS) if task == "multi_skill" else (task,)):
            self._collect(sub)
        if task == "multi_skill":
            self._collect("multi_skill")
        preset = PRESETS.get(self.cfg.train.preset)
        if preset is None:
            raise ConfigError(f"train.preset {self.cfg.train.preset!r} is unknown; use one of {sorted(PRESETS)}")
        tcfg = apply_overrides(preset(), [*self.cfg.train.overrides, f"task={'all' if task == 'multi_skill' else task}",
                                          f"camera={self.cfg.scene.camera}"])
        t0 = time.perf_counter()
        res = train(tcfg, self.repo_dir, self.out / "policies" / task, progress=self.progress)
        info: dict[str, Any] = {"checkpoint": str(res.checkpoint), "steps": res.steps, "metrics": res.metrics,
                                "wall_s": time.perf_counter() - t0}
        if self.cfg.calibrate.enabled:
            from teleskill.inference.calibrate import calibrate_checkpoint

            c = self.cfg.calibrate
            k = next((int(o.split("=", 1)[1]) for o in self.cfg.eval.inference if o.split("=")[0].strip() == "k"), 64)
            cal, _ = calibrate_checkpoint(res.checkpoint, self.repo_dir, c.quantile, c.level, c.median_max,
                                          c.n_samples, k=k, task=None if task == "multi_skill" else task,
                                          camera=self.cfg.scene.camera)
            info["eps"] = cal.eps
        self.results["pipeline"][f"train_{task}"] = info
        done.write_text(str(res.checkpoint))
        self._save()
        self._policies[task] = str(res.checkpoint)
        return self._policies[task]

    # -- arms -----------------------------------------------------------------------------------------
    def arm(self, name: str, task: str, **kw: Any) -> EvalResult:
        """Run (or reuse) the evaluation arm ``name`` of ``task``'s policy; ``kw`` sets :class:`EvalConfig` fields."""
        path = self.out / "arms" / name / "results.json"
        if path.exists():
            return EvalResult.from_dict(read_json(path))
        e = self.cfg.eval
        cfg = EvalConfig(policy=self.policy(task), task=task, seed=e.seed, workers=e.workers, backend=e.backend,
                         ray_address=e.ray_address, checkpoint_via=e.checkpoint_via,
                         inference=list(e.inference), max_duration_s=e.max_duration_s,
                         record_size=tuple(e.record_size), high_xi_hat_threshold=e.high_xi_hat_threshold,
                         high_quantile=e.high_quantile, help_requests=e.help_requests,
                         reaction_delay_s=e.reaction_delay_s, videos=list(e.videos), progress=self.progress,
                         camera=self.cfg.scene.camera, sim=list(self.cfg.scene.sim))
        return evaluate(replace(cfg, **kw), path.parent)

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
        measures: dict[str, list[dict]] = {}  # every logged measure on the Table II rollouts (issue 16)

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
        for task in self.cfg.table2.tasks:
            st, dy = load(f"table2_{task}_static"), load(f"table2_{task}_dynamic")
            if st is not None and dy is not None:
                rows.append({"source": f"table2_{task}", **shift_auroc(st, dy)})
                measures[f"table2_{task}"] = measure_rows(st + dy, horizons_s=(h, 3.0), n_boot=200)
        return {"rows": rows, "horizon_s": h, "measures": measures}

    def part_sap(self) -> dict:
        s = self.cfg.sap
        if not s.enabled:
            return {"unavailable": "disabled in the configuration (sap.enabled = false)"}
        from teleskill.autonomy.sap import run_sap
        from teleskill.data.repository import Repository

        task = s.sap.run.task
        ckpt = self.policy(task)
        sap_repo = self.out / "sap" / "repo"
        if not sap_repo.exists():  # a copy: the rounds' rollouts must not leak into the other policies' data
            import shutil

            if not self.repo_dir.exists():
                self._collect("pouring" if task == "multi_skill" else task)
            shutil.copytree(self.repo_dir, sap_repo)
        sap_cfg = replace(s.sap, run=replace(s.sap.run, sim=list(self.cfg.scene.sim),
                                             rollout=replace(s.sap.run.rollout, camera=self.cfg.scene.camera)))
        with Repository(sap_repo) as repo:
            metrics = run_sap(sap_cfg, ckpt, repo, self.out / "sap", policy_overrides=list(self.cfg.eval.inference))
        from dataclasses import asdict

        return {"rounds": [asdict(m) for m in metrics]}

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
