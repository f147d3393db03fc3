"""The main job (``make demo`` / ``teleskill demo``): the whole system, end to end, in the simulated workcell.

Stages (each with its own progress bar; every number comes from :class:`DemoConfig`):

1. **collect**: the simulated operator teleoperates demonstrations of each task through the VR device
   interface (controller samples -> frames -> constraints -> IK -> ``speed_j``), recorded into the
   repository;
2. **train**: one hierarchical skill network per task (conv encoder, small images);
3. **calibrate**: eps of the uncertainty normalisation from held-out demonstration frames;
4. **evaluate**: static autonomous trials with CSI on and CSI off on the same seeds;
5. **shared autonomy**: one round of Algorithm 2 on the first task: the robot runs with CSI while the
   simulated supervisor watches, takes over and corrects; the corrections are aggregated and the
   policy is fine-tuned; the fine-tuned policy is evaluated again on the same seeds;
6. **report**: results.json, report.md/report.html and an mp4 of a successful autonomous episode with
   the uncertainty overlay, and a short table in the terminal.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from teleskill.cameras.views import view_names
from teleskill.config import Config, num, to_dict
from teleskill.errors import ConfigError
from teleskill.inference.config import InferenceConfig, task_inference_config
from teleskill.sim.config import SimConfig
from teleskill.sim.tasks.config_pick_place import PickPlaceConfig
from teleskill.sim.tasks.registry import SCENE_TASKS
from teleskill.skills.config import HSNConfig, TrainConfig, demo_config, task_hsn_config


@dataclass
class DemoConfig(Config):
    """Every number the demo uses (override with ``--set key=value``; ``--config paper`` for the paper scale).

    Attributes:
        tasks: tasks to demonstrate, train and evaluate (the first one also runs the shared-autonomy round).
        demos_per_task: scripted demonstrations collected per task (successful ones are kept); a task
            missing here gets ``default_demos``.
        default_demos: demonstrations of a task not named in ``demos_per_task``.
        collect_workers: parallel collection / evaluation worker processes.
        backend: where those workers run: ``local`` or ``ray`` (:mod:`teleskill.parallel`).
        ray_address: ``ray`` only: ``auto`` joins a running cluster; empty starts a local Ray runtime.
        image_size: side of the recorded square camera images [px].
        camera: the camera the policy sees (tasks not in ``task_cameras``). ``front``: from the paper's ``rear``
            view the arm hides the fruit in pick-and-place (the paper reports the same occlusion); ``rear``
            reproduces its choice.
        task_cameras: per-task policy camera. Pick-and-place watches the ``wrist`` (eye-in-hand) camera: from
            ``front`` the 64 px policy missed the apple by 1-2 cm along x, the image's depth axis, while the
            2F-85's pads forgive only ~1 cm there (their half-width).
        record_cameras: cameras the demonstrations record beside each task's policy camera (``rear``, ``front``,
            ``wrist``). None by default: every stage after collection reads only the policy camera, and each camera
            rendered costs collection time (20 pick-and-place demonstrations on this machine: 14.2 s with the wrist
            camera alone, 24.2 s with front and wrist, 31.6 s with rear, front and wrist).
        max_episode_s: simulated time cap of a demonstration [s].
        trial_max_s: simulated time cap of an autonomous trial or supervised rollout [s].
        train: HSN training settings (``task`` is set per task). One torch thread: on 2 cores shared with
            anything else, 1 thread trained at ~6 steps/s where 2 threads gave ~3. ``precision="auto"``: the image
            encoder trains under bfloat16 autocast where the CPU computes it natively. Side by side on this
            machine's 2 cores, pick-and-place's 4500 steps took 656 s against about 966 s in float32 and pouring's
            training 444 s against 850 s, with the same success on the tuning seeds 50000-50039 (39/40 and 31/40,
            as in float32; docs/results.md, eleventh session).
        train_steps: optimisation steps per task (a task missing here gets ``train.steps``). Pick-and-place
            trains 4500: the demo's 3000-step run resumed to 4500 gave 39/40 against 35/40 on the tuning seeds
            50000.. and 57/60 against 48/60 on seeds 460000.. (10 won, 1 lost); 6000 gave 40/40 and 55/60 and
            costs about 4 minutes more (docs/results.md, tenth session). Pouring's 6000 steps run
            on cached features of its frozen encoder (``task_model``), about a minute; 12000 and 20000 steps
            made it stall (31/40 -> 15/40 and 19/40, tuning seeds).
        task_model: per-task changes to ``train.model`` (HSNConfig field -> value). Pouring's prior sees the
            previous action (``prior_history``: without it the prior could not tell a tilting bottle from one
            being set upright, docs/results.md) and uses a frozen conv encoder whose features are computed once
            (``encoder_frozen``: training runs at thousands of samples/s instead of ~300, so the time goes into
            demonstrations and steps). That encoder is narrower than the preset's, channels (16, 32, 32, 32) against
            (32, 64, 64, 64): its keyframe pretraining runs ~2.8x as many samples/s, and in fp32 the policy succeeded
            51/60 against 45/60 on the tuning seeds 50000-50059 and 38/50 against 32/50 on fresh seeds 680000-680049
            (42/50 on 690000-690049; a second training seed: 33/50 against 27/50 on 680000..; CSI on).
            Pick-and-place's wrist-camera policy keeps the preset's widths ((16, 32, 32, 32) gave 37/60 and
            (32, 32, 32, 32) 30/60 on the tuning seeds) but strides (2, 2, 2, 1) in place of (2, 2, 1, 1): its last
            two layers run on 8x8 maps, a training step runs 1.6x as many samples/s, and it succeeded 58/60 on the
            tuning seeds and 45/50 on fresh seeds 700000-700049 (the preset's: 39/40 and 47/50 on 630000..;
            docs/results.md, fourteenth session). The two keep the demo under 20 minutes on a CPU without bf16.
        encoder_pretrain_steps: per task, steps of keyframe pretraining of a frozen encoder before it is frozen
            (``HSNConfig.encoder_pretrain_steps``; a task missing here gets ``train.model``'s). Pouring's is trained
            to locate the next keyframe (the grasp: the random one let the policy
            close 2-4 cm off the bottle; :mod:`teleskill.skills.encoder_pretrain`). On the tuning seeds 50000-50059
            pouring went from 22/60 (random frozen encoder) to 34/60 (1000 pretraining steps) and 42/60 (3000).
            Neither history nor freezing helped pick-and-place, which keeps the end-to-end trained encoder. The
            tasks train side by side, one process each, when ``collect_workers`` >= 2; the one that finishes first
            is calibrated and evaluated (on one worker) while the other still trains.
        prior_heads: per task, ``HSNConfig.prior_heads`` (a prior ensemble; others get ``train.model``'s). Pouring
            trains 4: two training seeds of one prior gave 42/60 and 18/60 on the tuning seeds 50000-50059, of the
            4-head ensemble 37/60 and 30/60 (docs/results.md).
        execute_steps: per task, ``inference.execute_steps`` of its policy in every rollout (others: the
            paper's H, all of each skill). Pouring re-plans after 5 of its H = 10 actions: on the tuning seeds
            50000-50059 one pouring checkpoint succeeded 39/60 this way against 24/60 executing whole skills (16 trials
            won, 1 lost; bottles dropped 11 against 21), on fresh seeds 310000-310039 19/40 against 9/40.
            Pick-and-place gave 34/40 against 36/40 (tuning seeds) and keeps whole skills (docs/results.md).
        calibrate_quantile: quantile of in-distribution xi mapped to ``calibrate_level``.
        calibrate_level: xi_hat at that quantile.
        task_calibrate_level: per task, a ``calibrate_level`` in place of the common one. Pouring's 0.042 (eps 1/16
            of the common level's): on the tuning seeds 50000-50059 its policy succeeded 16/60 at the common level,
            22/60 at 1/4 of that eps, 30/60 at 1/16 and 36/60 with CSI off: CSI's blend and slow-down cost pouring
            success at every eps tried, the least at the lowest (docs/results.md).
        eval_trials: static evaluation trials per arm (CSI on, CSI off, after SAP).
        eval_seed: seed of evaluation trial 0 (trial i of every arm uses ``eval_seed + i``). 70000.. is held
            out: no tuning ever ran on it (the 2026-12-12 variants used 10000..11139, the learning ladder 50000..,
            the learning curves 60000.., the uncertainty study 20000.. and 40000..).
        sap_rounds: shared-autonomy rounds (Algorithm 2's L); each round's policy is the last one's fine-tuned.
        sap_rollouts: supervised rollouts per shared-autonomy round.
        sap_finetune_steps: fine-tuning steps after each round.
        reaction_delay_s: the simulated supervisor's reaction delay [s].
        sim: simulator settings for every stage (:class:`SimConfig`). The default is the full scene: the apple
            anywhere in the 15 x 16 cm manipulable region, the distractor orange drawn anywhere beside it.
            On the tuning seeds 50000.. the full scene with 200 demonstrations reached 27/30 (CSI on, calibrated
            eps), where the narrowed one (:func:`narrow_pick_place`: apple in 10 x 8 cm, orange parked) with 80
            reached 27/30 of its own narrower scenes and 80 demonstrations of the full scene 21/30.
        seed: base seed (demonstrations use ``seed``.., SAP rollouts ``seed + 20000``..; evaluation: ``eval_seed``).
        video: film a successful autonomous episode with the uncertainty overlay.
    """

    tasks: list[str] = field(default_factory=lambda: ["pick_place", "pouring"])
    demos_per_task: dict[str, int] = num({"pick_place": 200, "pouring": 40}, ge=1, le=1_000_000)
    default_demos: int = num(30, ge=1, le=1_000_000)
    collect_workers: int = num(2, ge=1, le=256)
    backend: str = "local"
    ray_address: str = ""
    image_size: int = num(64, ge=8, le=4096)
    camera: str = "front"
    task_cameras: dict[str, str] = field(default_factory=lambda: {"pick_place": "wrist"})
    record_cameras: list[str] = field(default_factory=list)
    max_episode_s: float = num(20.0, gt=0.0, le=86400.0)
    trial_max_s: float = num(30.0, gt=0.0, le=86400.0)
    train: TrainConfig = field(default_factory=lambda: dataclasses.replace(demo_config(), threads=1, precision="auto"))
    train_steps: dict[str, int] = num({"pick_place": 4500, "pouring": 6000}, ge=1)
    # numbers in task_model (layer widths, strides, ...) are never negative; HSNConfig checks each field's own range
    task_model: dict[str, dict[str, Any]] = num(
        {"pouring": {"prior_history": "prev_action", "encoder_frozen": True, "conv_channels": (16, 32, 32, 32)},
         "pick_place": {"conv_strides": (2, 2, 2, 1)}}, ge=0)
    encoder_pretrain_steps: dict[str, int] = num({"pouring": 3000}, ge=0, le=10_000_000)
    prior_heads: dict[str, int] = num({"pouring": 4}, ge=1, le=64)
    execute_steps: dict[str, int] = num({"pouring": 5}, ge=0, le=1000)
    calibrate_quantile: float = num(0.95, gt=0.0, lt=1.0)
    calibrate_level: float = num(0.5, gt=0.0, lt=1.0)
    task_calibrate_level: dict[str, float] = num({"pouring": 0.042}, gt=0.0, lt=1.0)
    eval_trials: int = num(20, ge=1, le=1_000_000)
    eval_seed: int = num(70_000, ge=0)
    sap_rounds: int = num(1, ge=1, le=1000)
    sap_rollouts: int = num(4, ge=1, le=1_000_000)
    sap_finetune_steps: int = num(300, ge=1)
    reaction_delay_s: float = num(0.3, ge=0.0, le=60.0)
    sim: SimConfig = field(default_factory=SimConfig)
    seed: int = num(0, ge=0)
    video: bool = True

    def check(self) -> None:
        if not self.tasks:
            raise ConfigError("tasks is empty: name at least one task (e.g. tasks=[\"pick_place\"])")
        for task in {*self.task_model, *self.encoder_pretrain_steps, *self.prior_heads}:
            self.model_for(task)  # unknown fields or bad values are refused here, before anything runs
        for name, per_task in (("task_calibrate_level", self.task_calibrate_level), ("execute_steps", self.execute_steps)):
            unknown = sorted(set(per_task) - set(SCENE_TASKS))
            if unknown:
                raise ConfigError(f"{name}: unknown task(s) {unknown}; use {', '.join(SCENE_TASKS)}")
        for task in self.execute_steps:
            task_inference_config(InferenceConfig(), task, self.execute_steps, self.model_for(task).horizon)
        from teleskill.sim.scene import check_camera_names

        check_camera_names(self.record_cameras, "record_cameras")

    def model_for(self, task: str) -> HSNConfig:
        """``train.model`` with ``task_model[task]`` applied (ConfigError naming a bad field or value)."""
        return task_hsn_config(self.train.model, task, self.task_model, self.encoder_pretrain_steps, self.prior_heads)

    def level_for(self, task: str) -> float:
        """The calibration level of ``task``: ``task_calibrate_level[task]``, else ``calibrate_level``."""
        return float(self.task_calibrate_level.get(task, self.calibrate_level))

    def inference_for(self, task: str) -> InferenceConfig:
        """The inference settings of ``task``'s rollouts: the defaults with ``execute_steps[task]`` where given."""
        return task_inference_config(InferenceConfig(), task, self.execute_steps)

    def camera_for(self, task: str) -> str:
        """The policy camera of ``task``: ``task_cameras[task]``, else ``camera``."""
        return self.task_cameras.get(task, self.camera)

    def cameras_recorded(self, task: str) -> tuple[str, ...]:
        """The cameras ``task``'s demonstrations record: its policy camera's views, then ``record_cameras``."""
        return tuple(dict.fromkeys((*view_names(self.camera_for(task)), *self.record_cameras)))


def narrow_pick_place() -> SimConfig:
    """The earlier demo's simulator (``--set sim.pick_place.fruit_x=[0.28, 0.38] ...``): apple in 10 x 8 cm, the orange parked at (0.50, -0.22) m, a narrower basket region."""
    return SimConfig(pick_place=PickPlaceConfig(fruit_x=(0.28, 0.38), fruit_y=(-0.14, -0.06),
                                                distractor_xy=(0.50, -0.22), basket_x=(0.30, 0.34),
                                                basket_y=(0.11, 0.14)))


def paper_config() -> DemoConfig:
    """The paper-scale version: hundreds of demonstrations, the paper's 10-step/12-d HSN with full widths."""
    from teleskill.skills.config import HSNConfig

    return DemoConfig(
        tasks=["pouring", "pick_place"], demos_per_task={"pouring": 300, "pick_place": 300}, image_size=96,
        eval_trials=50, sap_rollouts=50, train_steps={"pouring": 20000, "pick_place": 20000}, sim=SimConfig(),
        sap_finetune_steps=2000, task_model={"pouring": {"prior_history": "prev_action"}}, encoder_pretrain_steps={}, prior_heads={},
        train=TrainConfig(model=HSNConfig(image_size=(96, 96)), steps=20000, epochs=0, lr=3e-4, batch_size=64),
    )


PRESETS = {"demo": DemoConfig, "paper": paper_config}


class _Stages:
    """Prints stage headers and keeps the wall time of each stage."""

    def __init__(self, console: Any):
        self.console = console
        self.times: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._name = ""
        self._start = 0.0

    def start(self, name: str, text: str) -> None:
        self._finish()
        self._name, self._start = name, time.perf_counter()
        self.console.rule(f"[bold]{name}[/bold]: {text}")

    def _finish(self) -> None:
        if self._name:
            self.times[self._name] = round(time.perf_counter() - self._start, 1)
            self.console.print(f"[dim]{self._name} took {self.times[self._name]:.0f} s[/dim]")
            self._name = ""

    def done(self) -> float:
        self._finish()
        return time.perf_counter() - self._t0


def precision_note(device: str = "cpu") -> str:
    """What ``train.precision = "auto"`` resolves to on ``device``, said before the longest stage starts: on a CPU
    without native bfloat16 the image encoder trains in fp32 (docs/results.md: the demo's train stage took 610-692 s
    and the whole demo 15.7-19.1 min that way on 2-core AVX2 CPUs, fourteenth and fifteenth sessions)."""
    from teleskill.skills.distributed import resolve_device
    from teleskill.skills.train import resolve_precision

    if resolve_precision("auto", resolve_device(device or "auto")) == "bf16":
        return "image encoder trains under bfloat16 autocast (this device computes bf16 natively)"
    return ("image encoder trains in fp32: this device computes no bfloat16 natively (no AVX-512 BF16 / AMX); on a "
            "2-core CPU like that the demo's train stage took 10-12 minutes (docs/results.md)")


def _calibrate_task(cfg: DemoConfig, task: str, ckpt: Path, repo_dir: Path) -> dict:
    """eps of ``task``'s checkpoint from its demonstration frames (written to its calibration.json), as a dict; the
    state kNN of measure ``state_knn`` is written beside it (logged in every rollout)."""
    from teleskill.inference.calibrate import calibrate_checkpoint
    from teleskill.inference.state_novelty import fit_state_knn_or_warn

    cal, _ = calibrate_checkpoint(ckpt, repo_dir, quantile=cfg.calibrate_quantile, level=cfg.level_for(task),
                                  task=task, seed=cfg.seed, camera=cfg.camera_for(task))
    fit_state_knn_or_warn(ckpt, repo_dir, task=task)
    return cal.to_dict() if hasattr(cal, "to_dict") else dataclasses.asdict(cal)


def _evaluate_task(cfg: DemoConfig, task: str, ckpt: Path, out: Path, workers: int, progress: bool = True) -> dict:
    """The CSI-on and CSI-off arms of ``task`` on the same seeds (``out/eval/<task>/<arm>``). Trial i's outcome
    depends on its seed only, not on ``workers`` (every trial runs on one torch thread)."""
    from teleskill.evaluation.harness import EvalConfig, evaluate

    arms = {}
    for arm, csi in (("csi_on", True), ("csi_off", False)):
        ecfg = EvalConfig(policy=str(ckpt), task=task, trials=cfg.eval_trials, seed=cfg.eval_seed, csi=csi,
                          camera=cfg.camera_for(task), sim=cfg.sim, inference=cfg.inference_for(task),
                          supervisor=False, help_requests=False, workers=workers,
                          backend=cfg.backend, ray_address=cfg.ray_address,
                          max_duration_s=cfg.trial_max_s, record_size=(cfg.image_size, cfg.image_size),
                          videos=["first_success"] if (cfg.video and csi) else [], progress=progress)
        res = evaluate(ecfg, out / "eval" / task / arm)
        arms[arm] = {"summary": _arm(res), "result_file": f"eval/{task}/{arm}/results.json"}
    return arms


def _calibrate_and_evaluate(cfg: DemoConfig, task: str, ckpt: Path, repo_dir: Path, out: Path,
                            threads: int) -> tuple[dict, dict]:
    """Calibration and both arms of one task in a worker process, on one evaluation worker, while another task
    still trains (:func:`_train_all`). ``threads``: the torch threads the calibration would get in the demo's own
    process, so that its eps is the same number either way."""
    import torch

    torch.set_num_threads(threads)
    cal = _calibrate_task(cfg, task, ckpt, repo_dir)
    return cal, _evaluate_task(cfg, task, ckpt, out, workers=1, progress=False)


def _train_all(jobs: dict[str, TrainConfig], repo_dir: Path, out: Path, cfg: DemoConfig, console: Any,
               evaluate_early: bool = True) -> tuple[dict, dict]:
    """Train every task's HSN: one process per task side by side when there are several tasks and
    ``collect_workers`` cores to spare on the local backend (each training uses ``train.threads`` torch threads),
    else one after the other in this process. The progress bar is the first task's; the others report when done.

    A task whose training ends while another still trains is calibrated and evaluated right away on the core it
    freed (one evaluation worker), so that core does not idle until the last training ends (``evaluate_early``).

    Returns:
        ``(trained, early)``: the TrainResult of every task, and ``{task: (calibration, arms)}`` of the tasks
        evaluated that way (the others are calibrated and evaluated by the caller).
    """
    from concurrent.futures import FIRST_COMPLETED, wait

    from teleskill.skills.train import train

    parallel = min(len(jobs), cfg.collect_workers) if cfg.backend == "local" else 1
    if parallel < 2:
        return {task: train(tcfg, repo_dir, out / "checkpoints" / task, progress=True) for task, tcfg in jobs.items()}, {}
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import torch

    console.print(f"training {', '.join(jobs)} side by side ({parallel} processes, {cfg.train.threads} torch "
                  f"thread(s) each); the bar is {next(iter(jobs))}'s")
    results, early, evals = {}, {}, {}
    # spawn, not fork: a forked child inherits this process's torch thread pool and can deadlock in it
    with ProcessPoolExecutor(max_workers=parallel, mp_context=multiprocessing.get_context("spawn")) as pool:
        training = {pool.submit(train, tcfg, repo_dir, out / "checkpoints" / task, progress=i == 0): task
                    for i, (task, tcfg) in enumerate(jobs.items())}
        pending = set(training)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                if fut in evals:
                    task = evals[fut]
                    early[task] = fut.result()
                    arms = early[task][1]
                    console.print(f"{task}: eps = {early[task][0]['eps']:.4g}; "
                                  + ", ".join(f"{arm} {a['summary']['successes']}/{a['summary']['trials']}"
                                              for arm, a in arms.items()) + " (evaluated while the others trained)")
                    continue
                task = training[fut]
                results[task] = fut.result()
                m = results[task].metrics
                console.print(f"{task}: trained {results[task].steps} steps in {m.get('wall_s', float('nan')):.0f} s")
                if evaluate_early and any(f in training for f in pending):  # use the core this training freed
                    console.print(f"{task}: calibrating and evaluating on the freed core")
                    ev = pool.submit(_calibrate_and_evaluate, cfg, task, Path(results[task].checkpoint), repo_dir,
                                     out, torch.get_num_threads())
                    evals[ev] = task
                    pending.add(ev)
    return results, early


def _arm(result: Any) -> dict:
    s = result.summary
    d = s.to_dict() if hasattr(s, "to_dict") else dataclasses.asdict(s)
    return d


def run_demo(cfg: DemoConfig, out: str | Path, fresh: bool = False) -> dict:
    """Run every stage into ``out`` and return the results dict (also written to ``out/results.json``)."""
    from rich.console import Console

    from teleskill import __version__
    from teleskill.autonomy.config import RunConfig, SapConfig
    from teleskill.autonomy.sap import run_sap
    from teleskill.data.repository import Repository
    from teleskill.evaluation.harness import EvalConfig, evaluate
    from teleskill.evaluation.report import write_report
    from teleskill.evaluation.results import write_json
    from teleskill.inference.calibrate import calibrate_checkpoint
    from teleskill.operator.collect import CollectConfig, collect

    console = Console()
    out = Path(out)
    if fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    repo_dir = out / "repository"
    stages = _Stages(console)
    results: dict[str, Any] = {"kind": "demo", "config": to_dict(cfg), "software": {"teleskill": __version__},
                               "tasks": {}}

    # 1. demonstrations through the VR device interface
    demos = {t: int(cfg.demos_per_task.get(t, cfg.default_demos)) for t in cfg.tasks}
    steps = {t: int(cfg.train_steps.get(t, cfg.train.steps)) for t in cfg.tasks}
    stages.start("collect", "simulated-operator demonstrations: " + ", ".join(f"{t} {n}" for t, n in demos.items()))
    for task in cfg.tasks:
        # failed demonstrations are not kept; top up with fresh seeds until enough succeeded (at most 2 passes)
        seed, wanted, reports = cfg.seed, demos[task], []
        for _ in range(2):
            with Repository(repo_dir) as repo:
                have = len(repo.episodes(task=task, success=True))
            if have >= wanted:
                break
            rep = collect(repo_dir, CollectConfig(task=task, episodes=wanted - have if reports else wanted,
                                                  workers=cfg.collect_workers, backend=cfg.backend,
                                                  ray_address=cfg.ray_address, seed=seed, image_size=cfg.image_size,
                                                  cameras=cfg.cameras_recorded(task),
                                                  keep_failed=False, max_episode_s=cfg.max_episode_s,
                                                  sim=cfg.sim))
            reports.append(rep.as_dict())
            seed += wanted + 1000
            console.print(f"{task}: {sum(e.success for e in rep.episodes)}/{len(rep.episodes)} demonstrations "
                          f"succeeded ({rep.episodes_per_minute():.1f} episodes/min)")
        results["tasks"].setdefault(task, {})["collect"] = reports
    with Repository(repo_dir) as repo:
        counts = {t: len(repo.episodes(task=t, success=True)) for t in cfg.tasks}
    console.print(f"repository {repo_dir}: {counts}")

    # 2. one HSN per task
    stages.start("train", "hierarchical skill network: " + ", ".join(f"{t} {n} steps" for t, n in steps.items()))
    ckpts: dict[str, Path] = {}
    jobs: dict[str, TrainConfig] = {}
    for task in cfg.tasks:
        final = out / "checkpoints" / task / "final"
        if final.is_dir():
            console.print(f"{task}: reusing {final}")
            ckpts[task] = final
            continue
        jobs[task] = dataclasses.replace(cfg.train, task=task, seed=cfg.seed, camera=cfg.camera_for(task),
                                         steps=steps[task], model=cfg.model_for(task))
    if jobs and cfg.train.precision == "auto":
        console.print(precision_note(cfg.train.device))
    trained, early = _train_all(jobs, repo_dir, out, cfg, console)
    for task, res in trained.items():
        ckpts[task] = Path(res.checkpoint)
        results["tasks"][task]["train"] = {"checkpoint": str(res.checkpoint), "steps": res.steps,
                                           "metrics": res.metrics, "evaluated_during_train": task in early}

    # 3. eps from held-out demonstration frames
    stages.start("calibrate", "eps of xi_hat = 1 - exp(-eps xi) from demonstration frames")
    for task in cfg.tasks:
        if task in early:
            results["tasks"][task]["calibration"] = early[task][0]
            console.print(f"{task}: eps = {early[task][0]['eps']:.4g} (calibrated during the train stage)")
            continue
        results["tasks"][task]["calibration"] = _calibrate_task(cfg, task, ckpts[task], repo_dir)
        console.print(f"{task}: eps = {results['tasks'][task]['calibration']['eps']:.4g}")

    # 4. CSI on vs off, static, same seeds
    stages.start("evaluate", f"{cfg.eval_trials} static autonomous trials per task, CSI on and off (same seeds)")
    eval_seed = cfg.eval_seed
    for task in cfg.tasks:
        arms = early[task][1] if task in early else _evaluate_task(cfg, task, ckpts[task], out, cfg.collect_workers)
        for arm, a in arms.items():
            results["tasks"][task][arm] = a
            console.print(f"{task} {arm}: success {a['summary'].get('successes')}/{a['summary'].get('trials')}"
                          + (" (evaluated during the train stage)" if task in early else ""))

    # 5. one shared-autonomy round on the first task
    task = cfg.tasks[0]
    stages.start("shared autonomy", f"{cfg.sap_rounds} round(s) of Algorithm 2 on {task}: {cfg.sap_rollouts} "
                 "supervised rollouts, corrections, fine-tuning")
    sap_cfg = SapConfig(run=RunConfig(task=task, operator="expert", seed=cfg.seed + 20000, display=False,
                                      sim=cfg.sim, inference=cfg.inference_for(task)),
                        rounds=cfg.sap_rounds, rollouts=cfg.sap_rollouts, finetune_steps=cfg.sap_finetune_steps)
    sap_cfg.run.rollout = dataclasses.replace(sap_cfg.run.rollout, max_duration_s=cfg.trial_max_s, camera=cfg.camera_for(task),
                                              record_size=(cfg.image_size, cfg.image_size))
    sap_cfg.run.factors = dataclasses.replace(sap_cfg.run.factors, reaction_delay_s=cfg.reaction_delay_s)
    with Repository(repo_dir) as repo:
        rounds = run_sap(sap_cfg, ckpts[task], repo, out / "sap", progress=True)
    results["sap"] = [dataclasses.asdict(r) for r in rounds]
    tuned = Path(rounds[-1].checkpoint)
    if tuned.resolve() == Path(ckpts[task]).resolve():
        # no rollout needed a correction, so nothing was fine-tuned: the policy keeps its calibration. (Calibrating
        # it again would overwrite the eps its CSI-on arm ran on with one drawn from a repository that now also
        # holds the round's episodes: eps 474 -> 2419 in one demo, 18/20 -> 16/20 for the very same weights.)
        results["tasks"][task]["after_sap_calibration"] = results["tasks"][task]["calibration"]
        console.print(f"{task} after SAP: no correction, no fine-tuning; the policy and its eps are unchanged")
    else:
        # the fine-tuned policy gets its own eps, chosen like the first one's (otherwise it would run on the
        # default eps while the CSI-on arm runs on a calibrated one)
        cal, _ = calibrate_checkpoint(tuned, repo_dir, quantile=cfg.calibrate_quantile, level=cfg.level_for(task),
                                      task=task, seed=cfg.seed, camera=cfg.camera_for(task))
        from teleskill.inference.state_novelty import fit_state_knn_or_warn

        fit_state_knn_or_warn(tuned, repo_dir, task=task)
        results["tasks"][task]["after_sap_calibration"] = (cal.to_dict() if hasattr(cal, "to_dict")
                                                           else dataclasses.asdict(cal))
        console.print(f"{task} after SAP: eps = {cal.eps:.4g}")
    ecfg = EvalConfig(policy=str(tuned), task=task, trials=cfg.eval_trials, seed=eval_seed, csi=True, camera=cfg.camera_for(task),
                      sim=cfg.sim, inference=cfg.inference_for(task),
                      supervisor=False, help_requests=False, workers=cfg.collect_workers,
                      backend=cfg.backend, ray_address=cfg.ray_address,
                      max_duration_s=cfg.trial_max_s, record_size=(cfg.image_size, cfg.image_size))
    res = evaluate(ecfg, out / "eval" / task / "after_sap")
    results["tasks"][task]["after_sap"] = {"summary": _arm(res),
                                           "result_file": f"eval/{task}/after_sap/results.json"}

    # 6. report
    stages.start("report", "results.json, report.html, video")
    results["stage_wall_s"] = stages.times
    results["wall_s"] = round(stages.done(), 1)
    results["stage_wall_s"] = stages.times
    arms = {f"{task} {arm}": {"summary": t[arm]["summary"], "result_file": t[arm]["result_file"]}
            for task, t in results["tasks"].items() for arm in ("csi_on", "csi_off", "after_sap") if arm in t}
    results["parts"] = {"eval": {"arms": arms}, "sap": {"rounds": results["sap"]}}
    write_json(out / "results.json", results)
    md, html = write_report(results, out, title="teleskill demo report")
    _print_table(console, results, html)
    (out / "summary.json").write_text(json.dumps(_summary_rows(results), indent=2))
    return results


def _summary_rows(results: dict) -> list[dict]:
    from teleskill.evaluation.summary import net_slowdown, summary_ratio

    def ratio(task: str, arm: str) -> float:
        return summary_ratio(results["tasks"][task].get(arm, {}).get("summary"))

    rows = []
    for task, t in results["tasks"].items():
        for arm in ("csi_on", "csi_off", "after_sap"):
            if arm not in t:
                continue
            s = t[arm]["summary"]
            net = net_slowdown(ratio(task, arm), ratio(task, "csi_off")) if arm == "csi_on" else math.nan
            rows.append({"task": task, "arm": arm, "successes": s.get("successes"), "trials": s.get("trials"),
                         "ci95": s.get("success_ci95"), "divergences": s.get("divergences"),
                         "slowdown": s.get("slowdown"), "slowdown_net_of_off": None if math.isnan(net) else net})
    return rows


def _print_table(console: Any, results: dict, html: Path) -> None:
    from rich.table import Table

    table = Table(title="teleskill demo: autonomous success (static trials, same seeds)")
    for col in ("task", "arm", "success", "95 % interval", "trials with a safety event", "median slow-down",
                "net of CSI off"):
        table.add_column(col)

    def pct(x: float | None) -> str:
        return "-" if x is None or x != x else f"{x:.0%}"

    for row in _summary_rows(results):
        ci = row["ci95"] or [float("nan"), float("nan")]
        table.add_row(row["task"], row["arm"], f"{row['successes']}/{row['trials']}",
                      f"{ci[0]:.0%}-{ci[1]:.0%}", str(row["divergences"]), pct(row["slowdown"]),
                      pct(row["slowdown_net_of_off"]))
    console.print(table)
    console.print("median slow-down: 1 - median TCP speed at the arm's top-20 % xi_hat ticks / at the others "
                  "(negative: faster at those ticks); net of CSI off: 1 - that ratio / the CSI-off arm's, "
                  "CSI's own slow-down with the task's fast and slow phases taken out")
    for r in results.get("sap") or []:
        console.print(f"shared-autonomy round {r['round']}: {r['successes']}/{r['rollouts']} supervised successes, "
                      f"{r['interventions_per_episode']:.2f} interventions/episode, {r['help_requests']} help "
                      f"requests, human-action ratio {r['human_action_ratio']:.0%}")
    console.print(f"report: {html}  (total {results['wall_s'] / 60:.1f} min)")
