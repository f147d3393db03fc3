"""``teleskill collect``: scripted demonstrations in parallel headless simulator workers."""

from __future__ import annotations

from pathlib import Path

import typer

from teleskill.parallel.backend import BACKEND_HELP, RAY_ADDRESS_HELP


def register(app: typer.Typer) -> None:
    """Add the ``collect`` verb."""

    @app.command()
    def collect(
        task: str = typer.Option("pouring", help="Task: pouring, pick_place or multi_skill."),
        episodes: int = typer.Option(10, help="Episodes wanted: seeds SEED .. SEED+N-1 (present ones are skipped)."),
        workers: int = typer.Option(2, help="Parallel worker processes."),
        backend: str = typer.Option("local", help=BACKEND_HELP),
        ray_address: str = typer.Option("", "--ray-address", help=RAY_ADDRESS_HELP),
        repo: Path = typer.Option(..., "--repo", help="Repository folder (created if missing)."),
        seed: int = typer.Option(0, help="Base seed; episode i uses seed + i."),
        dynamic: bool = typer.Option(False, "--dynamic", help="Moving-object disturbances."),
        mistakes: float = typer.Option(0.0, help="Probability of one operator mistake per episode (0..1)."),
        image_size: int = typer.Option(96, help="Side of the square rear/front camera images [px]."),
        skip_failed: bool = typer.Option(False, "--skip-failed", help="Do not save failed episodes."),
        max_episode_s: float = typer.Option(25.0, help="Simulated time cap of an episode [s]."),
        set_: list[str] = typer.Option([], "--set", help="Override a setting, e.g. factors.tremor_linear_mps=0.004."),
    ) -> None:
        """Collect seeded scripted demonstrations (source "scripted") through the real teleop step.

        Prints a summary; the last line is one JSON object (success rate, episodes per minute, ...).
        """
        from teleskill import jsonio
        from teleskill.config import apply_overrides
        from teleskill.errors import TeleskillError
        from teleskill.operator.collect import CollectConfig
        from teleskill.operator.collect import collect as run_collect
        from teleskill.operator.human_factors import HumanFactors
        from teleskill.parallel import TrialsInterrupted

        try:
            cfg = CollectConfig(task=task, episodes=episodes, workers=workers, backend=backend,
                                ray_address=ray_address, seed=seed, dynamic=dynamic,
                                image_size=image_size, keep_failed=not skip_failed, max_episode_s=max_episode_s,
                                factors=HumanFactors(mistake_rate=mistakes))
            cfg = apply_overrides(cfg, set_)
            report = run_collect(repo, cfg)
        except TrialsInterrupted as e:
            typer.echo(f"collect: interrupted; {len(e.finished)} finished episode(s) are in {repo}; "
                       "the same command continues with the missing seeds", err=True)
            raise typer.Exit(130) from e
        except TeleskillError as e:
            typer.echo(f"collect: {e}", err=True)
            raise typer.Exit(1) from e
        for e in report.episodes:
            if not e.success:
                typer.echo(f"seed {e.seed}: failed ({e.reason}; {', '.join(e.failure) or 'no flag'}; "
                           f"mistake {e.mistake}; {e.safety_events} safety events)")
        typer.echo(jsonio.dumps({"task": task, "dynamic": dynamic, **report.as_dict()}))
