"""``teleskill run`` (autonomous execution with human takeover) and ``teleskill sap`` (Algorithm 2)."""

from __future__ import annotations

from pathlib import Path

import typer


def _console(enabled: bool):
    if not enabled:
        return None, None
    from teleskill.console.hub import ConsoleHub
    from teleskill.console.server import serve_console

    hub = ConsoleHub()
    server = serve_console(hub)
    typer.echo(f"console: {server.url}")
    return hub, server


def register(app: typer.Typer) -> None:
    """Add the ``run`` and ``sap`` verbs."""

    @app.command("run")
    def run_cmd(
        policy: Path = typer.Option(..., "--policy", help="Checkpoint directory of the trained HSN."),
        robot: str = typer.Option("sim", help="Robot: sim (MuJoCo workcell) or ur3 (the real arm)."),
        task: str = typer.Option("pouring", help="Task: pouring, pick_place or multi_skill."),
        csi: str = typer.Option("on", help="Conservative skill inference: on or off."),
        episodes: int = typer.Option(1, help="Episodes to run (episode i uses seed + i)."),
        seed: int = typer.Option(0, help="Seed of the first episode."),
        operator: str = typer.Option("expert", help="Supervisor: expert (simulated, sim only), vive, keyboard, none."),
        dynamic: bool = typer.Option(False, "--dynamic", help="Moving-object disturbances (sim)."),
        repo: Path | None = typer.Option(None, help="Record the episodes into this repository."),
        console: bool = typer.Option(False, "--console", help="Serve the live web console."),
        display: bool = typer.Option(True, "--display/--no-display", help="Terminal sparkline of xi_hat, speed."),
        config: Path | None = typer.Option(None, "--config", help="RunConfig TOML (applied before --set)."),
        workcell: Path | None = typer.Option(None, "--workcell", help="Workcell TOML (robot host, camera, VR)."),
        allow_camera_mismatch: bool = typer.Option(False, "--allow-camera-mismatch",
                                                   help="Run on a camera other than the checkpoint's."),
        set_: list[str] = typer.Option([], "--set", help="Override a RunConfig field, e.g. rollout.max_duration_s=10, "
                                       "inference.help_threshold=0.6, rollout.camera=front, workcell.robot.host=NAME."),
    ) -> None:
        """Run the policy; the operator takes over by holding the trigger and hands back by releasing it.
        The robot asks for help (stops) when its skill uncertainty stays high."""
        from teleskill.autonomy.config import RunConfig
        from teleskill.autonomy.display import LiveDisplay
        from teleskill.autonomy.run import build_session, load_policy, run_episodes
        from teleskill.config import load_config
        from teleskill.errors import TeleskillError

        session = server = live = None
        try:
            if csi not in ("on", "off"):
                raise typer.BadParameter(f"--csi {csi!r}: use on or off")
            options = {"task": task, "robot": robot, "operator": operator, "episodes": episodes, "seed": seed,
                       "dynamic": dynamic, "display": display, "inference.csi": csi == "on",
                       "rollout.allow_camera_mismatch": allow_camera_mismatch or None}
            cfg = load_config(RunConfig, config, set_, values=options, sections={"workcell": workcell})
            cfg = cfg.for_checkpoint(policy)
            pol = load_policy(policy, cfg)
            repository = None
            if repo is not None:
                from teleskill.data.repository import Repository

                repository = Repository(repo)
            hub, server = _console(console)
            live = LiveDisplay() if cfg.display else None
            session = build_session(cfg, pol, repository, hub, live, cfg.workcell)

            def report(i, res):
                if live is not None:
                    live.close()
                typer.echo(f"episode {i}: success={res.success} failure={res.failure} "
                           f"takeovers={res.takeovers} help={res.help_requests} "
                           f"correction_s={res.correction_s:.1f} id={res.episode_id}")

            run_episodes(session, on_episode=report)
        except KeyboardInterrupt:
            typer.echo("run: interrupted; the robot was stopped", err=True)
            raise typer.Exit(130) from None
        except TeleskillError as e:
            typer.echo(f"run: {e}", err=True)
            raise typer.Exit(1) from e
        finally:
            if session is not None:
                session.close()
            if server is not None:
                server.stop()

    @app.command("sap")
    def sap_cmd(
        policy: Path = typer.Option(..., "--policy", help="Initial checkpoint (trained on the demonstrations)."),
        repo: Path = typer.Option(..., "--repo", help="Repository with the demonstrations; corrections go here."),
        rounds: int = typer.Option(3, help="L: shared-autonomy rounds."),
        rollouts: int = typer.Option(10, help="M: rollouts per round."),
        operator: str = typer.Option("expert", help="Supervisor: expert (simulated) or vive/keyboard."),
        task: str = typer.Option("pouring", help="Task: pouring, pick_place or multi_skill."),
        csi: str = typer.Option("on", help="Conservative skill inference: on or off."),
        correction_weight: float = typer.Option(2.0, help="Loss weight of correction frames."),
        finetune_steps: int = typer.Option(200, help="Fine-tuning steps per round."),
        out: Path = typer.Option(Path("runs/sap"), "--out", help="Round checkpoints and sap_metrics.jsonl."),
        seed: int = typer.Option(0, help="Seed of the first rollout."),
        console: bool = typer.Option(False, "--console", help="Serve the live web console."),
        config: Path | None = typer.Option(None, "--config", help="SapConfig TOML (applied before --set)."),
        workcell: Path | None = typer.Option(None, "--workcell", help="Workcell TOML (robot host, camera, VR)."),
        allow_camera_mismatch: bool = typer.Option(False, "--allow-camera-mismatch",
                                                   help="Run on a camera other than the checkpoint's."),
        set_: list[str] = typer.Option([], "--set", help="Override a SapConfig field, e.g. "
                                       "run.rollout.max_duration_s=10, train.lr=1e-4, run.inference.k=32."),
    ) -> None:
        """Algorithm 2: supervised rollouts -> corrections in the repository -> fine-tune, per round."""
        from rich.console import Console

        from teleskill.autonomy.config import SapConfig
        from teleskill.autonomy.sap import metrics_table, run_sap
        from teleskill.config import load_config
        from teleskill.data.repository import Repository
        from teleskill.errors import TeleskillError

        server = None
        try:
            if csi not in ("on", "off"):
                raise typer.BadParameter(f"--csi {csi!r}: use on or off")
            options = {"run.task": task, "run.operator": operator, "run.seed": seed, "run.display": False,
                       "rounds": rounds, "rollouts": rollouts, "correction_weight": correction_weight,
                       "finetune_steps": finetune_steps, "run.inference.csi": csi == "on",
                       "run.rollout.allow_camera_mismatch": allow_camera_mismatch or None}
            cfg = load_config(SapConfig, config, set_, values=options, sections={"run.workcell": workcell})
            hub, server = _console(console)
            rich = Console()
            metrics = run_sap(cfg, policy, Repository(repo), out, hub=hub, progress=True,
                              on_round=lambda m: rich.print(m.to_json()))
            rich.print(metrics_table(metrics))
        except KeyboardInterrupt:
            typer.echo("sap: interrupted; the robot was stopped", err=True)
            raise typer.Exit(130) from None
        except TeleskillError as e:
            typer.echo(f"sap: {e}", err=True)
            raise typer.Exit(1) from e
        finally:
            if server is not None:
                server.stop()
