"""``teleskill diagnose ladder`` and ``teleskill diagnose curves``: where task success is lost, and whether a task
is limited by data, by compute or by the model."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from teleskill.parallel.backend import BACKEND_HELP, RAY_ADDRESS_HELP


def register(app: typer.Typer) -> None:
    """Add the ``diagnose`` sub-app (``ladder``, ``curves``)."""
    sub = typer.Typer(help="Measure where learned skills lose success: the learning ladder and learning curves.",
                      no_args_is_help=True)
    app.add_typer(sub, name="diagnose")

    @sub.command("ladder")
    def ladder(
        task: str = typer.Option("pick_place", help="Task: pick_place or pouring."),
        policy: str = typer.Option("", "--policy", help="Image policy checkpoint (rungs 3 and 5)."),
        privileged_policy: str = typer.Option("", "--privileged-policy",
                                              help="Checkpoint trained with model.observation=privileged (rung 4)."),
        sap_policy: list[str] = typer.Option([], "--sap-policy", help="Checkpoint after a shared-autonomy round "
                                             "(repeatable, in round order; rung 6)."),
        trials: int = typer.Option(30, help="Seeded scenes per rung (seeds SEED .. SEED+N-1)."),
        seed: int = typer.Option(50_000, help="Seed of the first scene: outside every training and tuning range."),
        camera: str = typer.Option("front", help="The camera the image policy was trained on."),
        out: Path = typer.Option(..., "--out", help="Output folder: ladder.json, ladder.png, operator_repo/."),
        workers: int = typer.Option(2, help="Parallel worker processes."),
        backend: str = typer.Option("local", help=BACKEND_HELP),
        ray_address: str = typer.Option("", "--ray-address", help=RAY_ADDRESS_HELP),
        set_: list[str] = typer.Option([], "--set", help="Override a LadderConfig field, e.g. trial_max_s=20 or "
                                       "sim.pick_place.fruit_x=[0.28,0.38]."),
    ) -> None:
        """Success rung by rung on the same seeded scenes: operator -> action replay -> skill-space replay ->
        privileged prior -> image policy -> after each SAP round. Prints the drop from each rung to the next;
        the last line is one JSON object."""
        from teleskill.config import apply_overrides
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.ladder import LadderConfig, drops, format_ladder, run_ladder

        try:
            cfg = LadderConfig(task=task, policy=policy, privileged_policy=privileged_policy,
                               sap_policies=list(sap_policy), trials=trials, seed=seed, camera=camera, workers=workers,
                               backend=backend, ray_address=ray_address)
            cfg = apply_overrides(cfg, set_)
            rungs = run_ladder(cfg, out)
        except TeleskillError as e:
            typer.echo(f"diagnose ladder: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(format_ladder(rungs))
        typer.echo(f"wrote {out / 'ladder.json'} and {out / 'ladder.png'}")
        typer.echo(json.dumps({"task": task, "rungs": {r.name: r.rate for r in rungs}, "drops": drops(rungs)}))

    @sub.command("curves")
    def curves(
        task: str = typer.Option("pick_place", help="Task: pick_place or pouring."),
        repo: Path = typer.Option(..., "--repo", help="Demonstration repository (the first N episodes train N)."),
        demos: str = typer.Option("25,50,100,200", help="Demonstration counts, comma separated."),
        steps: str = typer.Option("1000,2000,4000", help="Training step counts to evaluate, comma separated."),
        trials: int = typer.Option(20, help="Closed-loop trials per point."),
        seed: int = typer.Option(60_000, help="Seed of the first trial: outside every training and tuning range."),
        camera: str = typer.Option("front", help="The camera the policy sees."),
        out: Path = typer.Option(..., "--out", help="Output folder: curves.json, curves.png, one run per count."),
        workers: int = typer.Option(2, help="Parallel evaluation worker processes."),
        backend: str = typer.Option("local", help=BACKEND_HELP),
        ray_address: str = typer.Option("", "--ray-address", help=RAY_ADDRESS_HELP),
        set_: list[str] = typer.Option([], "--set", help="Override a CurvesConfig field, e.g. 'train=[\"lr=1e-3\"]', "
                                       "train_config=RUN/train_config.toml (a run's recipe as the base), "
                                       "calibrate_level=0 (no per-checkpoint eps) or sim.pick_place.fruit_x=[0.28,0.38]."),
    ) -> None:
        """Closed-loop success against training steps and against the number of demonstrations, on held-out
        seeds (resumable: finished trainings and points are reused). The last line is one JSON object."""
        from teleskill.config import apply_overrides
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.curves import CurvesConfig, format_curves, run_curves

        try:
            cfg = CurvesConfig(task=task, repo=str(repo), demos=[int(x) for x in demos.split(",") if x.strip()],
                               steps=[int(x) for x in steps.split(",") if x.strip()], trials=trials, seed=seed,
                               camera=camera, workers=workers, backend=backend, ray_address=ray_address)
            cfg = apply_overrides(cfg, set_)
            data = run_curves(cfg, out)
        except ValueError as e:
            raise typer.BadParameter(f"--demos/--steps take comma-separated whole numbers ({e})") from e
        except TeleskillError as e:
            typer.echo(f"diagnose curves: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(format_curves(data))
        typer.echo(f"wrote {out / 'curves.json'} and {out / 'curves.png'}")
        typer.echo(json.dumps({"task": task, "points": [{k: p[k] for k in ("demos", "steps", "rate")}
                                                       for p in data["points"]]}))
