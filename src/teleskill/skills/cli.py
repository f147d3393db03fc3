"""``teleskill train``: train, fine-tune or resume the hierarchical skill network.

Heavy imports (torch) happen inside the command so ``teleskill --help`` stays fast. Multi-GPU:
``torchrun --nproc_per_node N -m teleskill.cli train ...`` (rank 0 writes, see ``skills/distributed.py``).
"""

from __future__ import annotations

from pathlib import Path

import typer

TASKS = ("pouring", "pick_place", "all")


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
        import json

        from teleskill.config import apply_overrides, from_dict, to_dict
        from teleskill.errors import ConfigError, TeleskillError
        from teleskill.skills.config import PRESETS

        try:
            if task not in TASKS:
                raise ConfigError(f"--task {task!r}: choose one of {TASKS}")
            if preset not in PRESETS:
                raise ConfigError(f"--preset {preset!r}: choose one of {sorted(PRESETS)}")
            cfg = PRESETS[preset]()
            if config is not None:
                import tomllib

                if not config.exists():
                    raise ConfigError(f"config file {config} does not exist")
                try:
                    data = tomllib.loads(config.read_text())
                except tomllib.TOMLDecodeError as e:
                    raise ConfigError(f"config file {config} is not valid TOML: {e}") from e
                base = to_dict(cfg)
                for k, v in data.items():
                    base[k] = {**base[k], **v} if isinstance(v, dict) and isinstance(base.get(k), dict) else v
                cfg = from_dict(type(cfg), base)
            cfg = apply_overrides(cfg, [f"task={json.dumps(task)}", *set_])
            from teleskill.skills.train import train

            result = train(cfg, repo, out, init=init, resume=resume, progress=not quiet)
        except TeleskillError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from e
        typer.echo(json.dumps({"checkpoint": str(result.checkpoint), "steps": result.steps, **result.metrics}))
