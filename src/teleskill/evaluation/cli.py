"""``teleskill eval`` (seeded trials of one policy) and ``teleskill experiment paper`` (the paper's experiments)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from teleskill.parallel.backend import BACKEND_HELP, RAY_ADDRESS_HELP


def _on_off(value: str, name: str) -> bool:
    if value not in ("on", "off"):
        raise typer.BadParameter(f"{name} must be 'on' or 'off', got {value!r}")
    return value == "on"


def register(app: typer.Typer) -> None:
    """Add the ``eval`` verb and the ``experiment`` sub-app (``paper``)."""

    @app.command("eval")
    def eval_(
        policy: Path | None = typer.Option(None, "--policy",
                                           help="Checkpoint directory (calibration.json beside it sets eps)."),
        config: Path | None = typer.Option(None, "--config", help="TOML file of EvalConfig (any field; the options "
                                           "below and --set win over it)."),
        task: str | None = typer.Option(None, help="Task: pouring (default), pick_place or multi_skill."),
        trials: int | None = typer.Option(None, help="Trials (default 10); trial i uses seed SEED+i (the same seeds "
                                          "for every arm)."),
        dynamic: bool | None = typer.Option(None, "--dynamic/--static", help="Move the target object during episodes "
                                            "(default static)."),
        csi: str | None = typer.Option(None, help="Conservative skill inference: on (ours, default) or off (ablation)."),
        supervisor: str | None = typer.Option(None, help="Simulated human supervisor takes over: on or off (default)."),
        help_requests: str | None = typer.Option(None, "--help-requests",
                                                 help="Policy may request help: on (default) or off."),
        out: Path = typer.Option(..., "--out", help="Output folder: results.json, report.md/html, videos/."),
        workers: int | None = typer.Option(None, help="Parallel worker processes (default 2)."),
        backend: str | None = typer.Option(None, help=BACKEND_HELP),
        ray_address: str | None = typer.Option(None, "--ray-address", help=RAY_ADDRESS_HELP),
        checkpoint_via: str | None = typer.Option(None, "--checkpoint-via",
                                                  help="With --backend ray: object_store (default) ships the checkpoint "
                                                       "to every worker; shared passes its path (it must exist on "
                                                       "every node)."),
        seed: int | None = typer.Option(None, help="Seed of trial 0 (default 0)."),
        videos: str | None = typer.Option(None, help="Trials to film: first_success,first_failure (comma separated)."),
        allow_camera_mismatch: bool | None = typer.Option(None, "--allow-camera-mismatch/--refuse-camera-mismatch",
                                                          help="Evaluate on a camera other than the checkpoint's "
                                                               "(default: refuse)."),
        set_: list[str] = typer.Option([], "--set", help="Override an EvalConfig field, e.g. max_duration_s=10 "
                                       "inference.k=16, camera=front, sim.pick_place.fruit_x=[0.3, 0.34]."),
    ) -> None:
        """Evaluate a policy on seeded simulated trials; writes results.json and a report.

        The last line printed is one JSON object (success rate, Wilson interval, slow-down, trials/min).
        """
        from dataclasses import asdict

        from teleskill import jsonio
        from teleskill.config import load_config
        from teleskill.errors import ConfigError, TeleskillError
        from teleskill.evaluation.harness import EvalConfig, evaluate
        from teleskill.evaluation.report import write_report
        from teleskill.parallel import TrialsInterrupted

        def on_off(value: str | None, name: str) -> bool | None:
            return None if value is None else _on_off(value, name)

        try:
            options = {"policy": None if policy is None else str(policy), "task": task, "trials": trials,
                       "dynamic": dynamic, "csi": on_off(csi, "--csi"), "supervisor": on_off(supervisor, "--supervisor"),
                       "help_requests": on_off(help_requests, "--help-requests"), "workers": workers,
                       "backend": backend, "ray_address": ray_address, "checkpoint_via": checkpoint_via, "seed": seed,
                       "videos": None if videos is None else [v.strip() for v in videos.split(",") if v.strip()],
                       "allow_camera_mismatch": allow_camera_mismatch}
            cfg = load_config(EvalConfig, config, set_, values=options)
            if not cfg.policy:
                raise ConfigError("no policy: pass --policy CHECKPOINT_DIR (or set policy in the --config file)")
            res = evaluate(cfg, out)
            md, html = write_report(res.to_dict(), out)
        except TrialsInterrupted as e:
            typer.echo(f"eval: interrupted; {len(e.finished)} finished trial(s) kept in {out / 'results.partial.json'}",
                       err=True)
            raise typer.Exit(130) from e
        except TeleskillError as e:
            typer.echo(f"eval: {e}", err=True)
            raise typer.Exit(1) from e
        s = res.summary
        typer.echo(f"report: {md} and {html}")
        typer.echo(jsonio.dumps({"task": cfg.task, "dynamic": cfg.dynamic, "csi": cfg.csi, "trials": s.trials,
                               "success_rate": s.success_rate, "success_ci95": s.success_ci95,
                               "divergences": s.divergences, "slowdown": s.slowdown,
                               "failure_taxonomy": s.failure_taxonomy, "trials_per_minute": res.trials_per_minute,
                               "retries": res.retries,
                               "videos": {k: v["path"] for k, v in res.videos.items()},
                               "high_uncertainty": asdict(s)["high_uncertainty"]["rule"]}))

    experiment = typer.Typer(help="Reproduce the paper's experiments in simulation.", no_args_is_help=True, rich_markup_mode=None)
    app.add_typer(experiment, name="experiment")

    @experiment.command("paper")
    def paper(
        config: Path = typer.Option(Path("configs/experiment_paper.toml"), "--config", help="Experiment TOML."),
        out: Path = typer.Option(..., "--out", help="Output folder (resumable: finished parts are skipped)."),
        set_: list[str] = typer.Option([], "--set", help="Override a setting, e.g. table2.trials=10."),
        only: str = typer.Option("", help="Parts to run, comma separated: table2,csi,delay,uncertainty,sap,rotation."),
        force: bool = typer.Option(False, "--force", help="Re-run parts already in results.json."),
        backend: str = typer.Option("", help=BACKEND_HELP + " Default: the config's eval.backend."),
        ray_address: str = typer.Option("", "--ray-address", help=RAY_ADDRESS_HELP),
    ) -> None:
        """Collect, train, calibrate, then run Table II, the CSI study, the delay sweep, uncertainty AUROC,
        shared-autonomy rounds and the rotation validation; writes results.json, report.md and report.html."""
        import logging

        from teleskill.config import load_config
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.experiments import PaperExperiment, PaperExperimentConfig

        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
        try:
            runs_on = [f"eval.backend={backend}"] if backend else []
            runs_on += [f"eval.ray_address={ray_address}"] if ray_address else []
            cfg = load_config(PaperExperimentConfig, config, [*set_, *runs_on])
            parts = [p.strip() for p in only.split(",") if p.strip()]
            res = PaperExperiment(cfg, out, parts, force).run()
        except KeyboardInterrupt as e:
            typer.echo(f"experiment paper: interrupted; finished arms and parts are kept in {out}; "
                       "the same command resumes", err=True)
            raise typer.Exit(130) from e
        except TeleskillError as e:
            typer.echo(f"experiment paper: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(f"report: {out / 'report.md'} and {out / 'report.html'}")
        typer.echo(json.dumps({name: round(p.get("wall_s", 0.0), 1) for name, p in res["parts"].items()}))

    @experiment.command("uncertainty")
    def uncertainty(
        config: Path = typer.Option(None, "--config", help="Experiment TOML (UncertaintyExperimentConfig)."),
        out: Path = typer.Option(..., "--out", help="Output folder (resumable: finished arms are reused)."),
        set_: list[str] = typer.Option([], "--set", help="Override a setting, e.g. policy=DIR report.trials=50."),
    ) -> None:
        """Which uncertainty measure foresees failure: calibrate every measure on held-out successes (conformal),
        pick the winner on the calibration seeds, then on fresh report seeds: AUROC per measure (failure
        within 1/3 s of onset and within 1 s starting 0.5 s ahead, takeover within 1 s, eventual failure),
        detection/false-alarm/lead time at the conformal threshold, the CSI ablation with the winner and the
        paper's measure, and a supervised reaction-delay sweep. Writes results.json, report.md and figures."""
        import logging

        from teleskill.config import load_config
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.uncertainty_experiment import (
            UncertaintyExperiment,
            UncertaintyExperimentConfig,
        )

        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
        try:
            cfg = load_config(UncertaintyExperimentConfig, config, set_)
            res = UncertaintyExperiment(cfg, out).run()
        except TeleskillError as e:
            typer.echo(f"experiment uncertainty: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(f"report: {out / 'report.md'}")
        typer.echo(json.dumps({"winner": res["selection"]["winner"], "rollouts": res["pool"]["rollouts"],
                               "wall_s": round(res["wall_s"], 1)}))
