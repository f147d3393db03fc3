"""Learning curves (``teleskill diagnose curves``): closed-loop success against training steps and against the
number of demonstrations, on held-out seeds.

For every demonstration count ``n`` one HSN is trained on the first ``n`` episodes of the repository (by
catalog id) for ``max(steps)`` optimisation steps, with a checkpoint at every requested step count; every
(n, steps) checkpoint then runs ``trials`` closed-loop trials on seeds ``seed ..`` (the same scenes for
every point). The run is resumable: a finished training is reused, an interrupted one resumes from its
latest checkpoint, and finished points are kept in ``curves.json``.

Whether a task is limited by data, by compute or by the model reads off the figure: success that still
rises with steps wants compute, success that rises with ``n`` wants data, flat curves below the ladder's
privileged rung point at the image model.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from teleskill.config import Config, num
from teleskill.evaluation.stats import wilson_interval
from teleskill.inference.config import InferenceConfig
from teleskill.sim.config import SimConfig


@dataclass
class CurvesConfig(Config):
    """One set of learning curves.

    Attributes:
        task: ``pick_place`` or ``pouring``.
        repo: the demonstration repository (its first ``n`` episodes of ``task`` train the ``n`` point).
        demos: demonstration counts.
        steps: training step counts at which each run is evaluated (the run trains to the largest).
        trials: closed-loop trials per point.
        seed: seed of the first trial; keep it outside every training and tuning range.
        camera: the camera the policy sees (recorded in the repository).
        sim: simulator settings of the evaluation scenes, as at recording (``--set sim.pick_place.fruit_x=[...]``).
        image_size: side of the policy camera's render [px].
        trial_max_s: simulated time cap of a trial [s].
        csi: evaluate with conservative skill inference on (else the CSI-off arm).
        inference: inference settings of the evaluation (``--set inference.k=16``).
        train_preset: base training preset (``default`` or ``demo``).
        train_config: a ``TrainConfig`` TOML file on top of the preset (e.g. a run's ``train_config.toml``, which
            every training writes next to its checkpoints: the demo's recipe); empty = the preset alone.
        train: ``TrainConfig`` overrides on top of both (e.g. ``["lr=1e-3"]``); ``task``, ``camera``, ``steps``,
            ``ckpt_every`` and ``max_episodes`` are always the curve's own.
        calibrate_level: > 0: before its trials every checkpoint gets its own eps (``teleskill calibrate`` on the
            repository's frames: its ``calibrate_quantile`` quantile of xi maps to xi_hat = this level), as the
            demo and ``experiment paper`` do; 0 = the eps the checkpoint carries (the default one unless
            calibrated), which makes CSI-on points depend on a setting the policies were never fitted to.
        calibrate_quantile: see ``calibrate_level``.
        workers: parallel evaluation worker processes.
        backend: where those workers run: ``local`` or ``ray`` (:mod:`teleskill.parallel`).
        ray_address: ``ray`` only: ``auto`` joins a running cluster; empty starts a local Ray runtime.
    """

    task: str = "pick_place"
    repo: str = ""
    demos: list[int] = num([25, 50, 100, 200], ge=1, le=1_000_000)
    steps: list[int] = num([1000, 2000, 4000], ge=1, le=100_000_000)
    trials: int = num(20, ge=1, le=100_000)
    seed: int = num(60_000, ge=0)
    camera: str = "front"
    sim: SimConfig = field(default_factory=SimConfig)
    image_size: int = num(64, ge=8, le=2048)
    trial_max_s: float = num(30.0, gt=0.0, le=3600.0)
    csi: bool = True
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    train_preset: str = "demo"
    train_config: str = ""
    train: list[str] = field(default_factory=list)
    calibrate_level: float = num(0.5, ge=0.0, lt=1.0)
    calibrate_quantile: float = num(0.95, gt=0.0, lt=1.0)
    workers: int = num(2, ge=1, le=1024)
    backend: str = "local"
    ray_address: str = ""

    def check(self) -> None:
        from teleskill.errors import ConfigError

        if not self.demos or not self.steps:
            raise ConfigError(f"curves: demos {self.demos} and steps {self.steps} must not be empty")
        from teleskill.skills.config import PRESETS

        if self.train_preset not in PRESETS:
            raise ConfigError(f"curves: train_preset {self.train_preset!r}: choose one of {sorted(PRESETS)}")
        if self.train_config and not Path(self.train_config).is_file():
            raise ConfigError(f"curves: train_config {self.train_config!r} is not a file")


def _train_config(cfg: CurvesConfig, n: int) -> Any:
    from teleskill.config import load_config
    from teleskill.skills.config import PRESETS

    steps = sorted(set(cfg.steps))
    every = math.gcd(*steps)
    ov = [*cfg.train, f"task={cfg.task}", f"camera={cfg.camera}", f"steps={steps[-1]}", f"ckpt_every={every}",
          f"max_episodes={n}"]
    return load_config(PRESETS[cfg.train_preset](), cfg.train_config or None, ov)


def checkpoint_at(run: Path, step: int, total: int) -> Path:
    """The checkpoint of ``run`` after ``step`` optimisation steps (``final`` for the last one)."""
    return run / "final" if step >= total else run / "checkpoints" / f"step_{step:07d}"


def _train(cfg: CurvesConfig, n: int, run: Path, progress: bool) -> dict[str, Any]:
    """Train (or resume, or reuse) the ``n``-demonstration run; returns its step -> wall time [s] table."""
    from teleskill.skills.train import train

    tc = _train_config(cfg, n)
    if not (run / "final" / "config.json").exists():
        done = sorted(run.glob("checkpoints/step_*"))
        resume = done[-1] if done else None
        train(tc, cfg.repo, run, resume=resume, progress=progress)
    walls: dict[int, float] = {}
    with open(run / "metrics.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["split"] == "train" and row.get("wall_s"):
                walls[int(row["step"])] = float(row["wall_s"])
    meta = json.loads((run / "final" / "config.json").read_text()).get("extra", {})
    return {"walls": walls, "batch_size": tc.batch_size, "episodes": meta.get("episodes", {})}


def run_curves(cfg: CurvesConfig, out_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Train and evaluate every (demonstrations, steps) point; write ``curves.json`` and ``curves.png``."""
    from teleskill.errors import ConfigError
    from teleskill.evaluation.harness import EvalConfig, run_trials

    if not cfg.repo:
        raise ConfigError("curves: set repo (the demonstration repository)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "curves.json"
    data: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {"points": []}
    from teleskill.config import to_dict

    data["config"] = to_dict(cfg)
    done = {(p["demos"], p["steps"]) for p in data["points"]}
    steps = sorted(set(cfg.steps))
    for n in sorted(set(cfg.demos)):
        run = out / f"demos_{n:04d}"
        t0 = time.perf_counter()
        info = _train(cfg, n, run, progress)
        for s in steps:
            if (n, s) in done:
                continue
            ckpt = checkpoint_at(run, s, steps[-1])
            eps = _calibrate(cfg, ckpt)
            ec = EvalConfig(policy=str(ckpt), task=cfg.task, trials=cfg.trials,
                            seed=cfg.seed, csi=cfg.csi, supervisor=False, workers=cfg.workers,
                            inference=cfg.inference, max_duration_s=cfg.trial_max_s, camera=cfg.camera,
                            sim=cfg.sim, record_size=(cfg.image_size, cfg.image_size), progress=progress,
                            backend=cfg.backend, ray_address=cfg.ray_address)
            trials = run_trials(ec)
            ok = sum(bool(t.success) for t in trials)
            lo, hi = wilson_interval(ok, len(trials))
            wall = info["walls"].get(s, info["walls"].get(max(info["walls"], default=0), float("nan")))
            data["points"].append({
                "demos": n, "steps": s, "samples_seen": s * info["batch_size"], "train_wall_s": wall,
                "train_episodes": info["episodes"], "successes": ok, "trials": len(trials), "rate": ok / len(trials),
                "wilson95": [lo, hi], "failures": sorted({t.failure or "" for t in trials if not t.success}),
                "eps": eps,
                "seeds": [cfg.seed, cfg.seed + cfg.trials - 1],
            })
            _write(out, data)
        data.setdefault("stage_wall_s", {})[str(n)] = time.perf_counter() - t0
    _write(out, data)
    return data


def _calibrate(cfg: CurvesConfig, ckpt: Path) -> float | None:
    """``ckpt``'s own eps from the repository's frames (``cfg.calibrate_level`` > 0), else None (as it is)."""
    if cfg.calibrate_level <= 0:
        return None
    from teleskill.inference.calibrate import calibrate_checkpoint

    cal, _ = calibrate_checkpoint(ckpt, cfg.repo, quantile=cfg.calibrate_quantile, level=cfg.calibrate_level,
                                  task=cfg.task, camera=cfg.camera, k=cfg.inference.k)
    return float(cal.eps)


def _write(out: Path, data: dict[str, Any]) -> None:
    from teleskill.evaluation.results import write_json

    data["points"].sort(key=lambda p: (p["demos"], p["steps"]))
    write_json(out / "curves.json", data)
    plot_curves(data, out / "curves.png")


def plot_curves(data: dict[str, Any], path: Path) -> None:
    """Two panels: success vs training steps (a line per demonstration count), success vs demonstrations
    (at the largest step count). Error bars: Wilson 95 %."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = data["points"]
    if not pts:
        return
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    for n in sorted({p["demos"] for p in pts}):
        row = [p for p in pts if p["demos"] == n]
        a.errorbar([p["steps"] for p in row], [100 * p["rate"] for p in row], capsize=3, marker="o",
                   yerr=[[100 * max(p["rate"] - p["wilson95"][0], 0) for p in row],
                         [100 * max(p["wilson95"][1] - p["rate"], 0) for p in row]], label=f"{n} demos")
    a.set_xlabel("training steps")
    a.set_ylabel("success [%]")
    a.set_ylim(-2, 102)
    a.legend(fontsize=8)
    top = max(p["steps"] for p in pts)
    row = sorted((p for p in pts if p["steps"] == top), key=lambda p: p["demos"])
    b.errorbar([p["demos"] for p in row], [100 * p["rate"] for p in row], capsize=3, marker="o",
               yerr=[[100 * max(p["rate"] - p["wilson95"][0], 0) for p in row],
                     [100 * max(p["wilson95"][1] - p["rate"], 0) for p in row]])
    b.set_xscale("log")
    from matplotlib.ticker import NullFormatter

    b.set_xticks([p["demos"] for p in row], [str(p["demos"]) for p in row])  # the counts, not powers of ten
    b.xaxis.set_minor_formatter(NullFormatter())
    b.set_xlabel(f"demonstrations (at {top} steps)")
    b.set_ylim(-2, 102)
    fig.suptitle(f"learning curves: {data['config'].get('task')}, held-out seeds from {data['config'].get('seed')}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_curves(data: dict[str, Any]) -> str:
    """Plain-text table of the points."""
    lines = [f"{'demos':>6} {'steps':>7} {'samples':>9} {'train s':>8} {'success':>9} {'Wilson 95 %':>12}"]
    for p in data["points"]:
        lo, hi = p["wilson95"]
        lines.append(f"{p['demos']:>6} {p['steps']:>7} {p['samples_seen']:>9} {p['train_wall_s']:>8.0f} "
                     f"{p['successes']:>4}/{p['trials']:<4} {lo * 100:>5.0f}-{hi * 100:<5.0f}%")
    return "\n".join(lines)
