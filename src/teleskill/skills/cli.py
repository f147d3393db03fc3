"""``teleskill train``: train, fine-tune or resume the hierarchical skill network.

Heavy imports (torch) happen inside the command so ``teleskill --help`` stays fast. Multi-GPU:
``torchrun --nproc_per_node N -m teleskill.cli train ...`` (rank 0 writes, see ``skills/distributed.py``).
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the ``train`` verb to ``app``."""

    @app.command("train")
    def train_cmd(
        repo: Path = typer.Option(..., "--repo", help="Demonstration repository directory."),
        out: Path = typer.Option(..., "--out", help="Output directory (checkpoints, metrics.csv, tb/)."),
        task: str = typer.Option("all", "--task", help="pouring | pick_place | all"),
        config: Path | None = typer.Option(None, "--config", help="TOML file of TrainConfig (e.g. configs/train_demo.toml)."),
        preset: str = typer.Option("default", "--preset", help="Base config before --config/--set: default | demo."),
        set_: list[str] = typer.Option([], "--set", help="Override key=value (repeatable), e.g. --set model.nz=10."),
        resume: Path | None = typer.Option(None, "--resume", help="Continue an interrupted run from this checkpoint."),
        init: Path | None = typer.Option(None, "--init", help="Fine-tune from this checkpoint on the (new) data."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    ) -> None:
        """Train the HSN on a repository; writes OUT/final (safetensors + JSON) and prints the figures."""

        from teleskill import jsonio
        from teleskill.config import load_config
        from teleskill.errors import ConfigError, TeleskillError
        from teleskill.sim.tasks.registry import SCENE_TASKS
        from teleskill.skills.config import PRESETS

        try:
            if task not in (*SCENE_TASKS, "all"):
                raise ConfigError(f"--task {task!r}: choose one of {', '.join((*SCENE_TASKS, 'all'))}")
            if preset not in PRESETS:
                raise ConfigError(f"--preset {preset!r}: choose one of {sorted(PRESETS)}")
            cfg = load_config(PRESETS[preset](), config, set_, values={"task": task})
            from teleskill.skills.train import train

            result = train(cfg, repo, out, init=init, resume=resume, progress=not quiet)
        except TeleskillError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from e
        typer.echo(jsonio.dumps({"checkpoint": str(result.checkpoint), "steps": result.steps, **result.metrics}))
