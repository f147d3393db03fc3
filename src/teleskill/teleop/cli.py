"""``teleskill teleop``: run the Algorithm 1 teleoperation session on the simulator or the real UR3."""

from __future__ import annotations

from pathlib import Path

import typer

from teleskill.devices.keymap import KEY_HELP


def register(app: typer.Typer) -> None:
    """Add the ``teleop`` verb."""

    @app.command(epilog="\b\n" + KEY_HELP)
    def teleop(
        device: str = typer.Option("keyboard", help="Operator device: vive, keyboard or replay."),
        robot: str = typer.Option("sim", help="Robot: sim (MuJoCo workcell) or ur3 (ur_rtde)."),
        task: str = typer.Option("pouring", help="Task: pouring, pick_place or multi_skill."),
        trace: Path | None = typer.Option(None, help="Controller trace for --device replay."),
        repo: Path | None = typer.Option(None, help="Record episodes into this repository (default: none)."),
        episodes: int = typer.Option(1, help="Episodes to run."),
        seed: int = typer.Option(0, help="Seed of the first episode's reset (episode i uses seed + i)."),
        image_size: int = typer.Option(96, help="Side of the recorded sim camera images [px]."),
        max_episode_s: float = typer.Option(0.0, help="End an episode after this long [s] (0 = never)."),
        config: Path | None = typer.Option(None, "--config", help="Workcell TOML (robot host, calibration, ...)."),
        set_: list[str] = typer.Option([], "--set", help="Override a workcell setting, e.g. robot.host=ADDRESS."),
        console: bool = typer.Option(False, "--console", help="Serve the live web console (its pause holds the arm)."),
        ramp: bool = typer.Option(True, "--ramp/--no-ramp", help="ur3: ramp to each episode's start pose in small "
                                  "joint steps; --no-ramp refuses to start farther than robot.engage_margin_rad."),
    ) -> None:
        """Teleoperate the robot: trigger = dead-man (motion and recording), grip = toggle gripper,
        trackpad up/down = forward/downward mode, menu short press = save + reset, menu held 3 s = discard.

        The workcell file (--config) sets the VR calibration, the trigger threshold, the workspace limits
        (yaw paper/code and per-mode overrides), the joint-speed clamp and, on ur3, the TCP offset."""
        from teleskill.devices.factory import make_device
        from teleskill.errors import ConfigError, TeleskillError
        from teleskill.teleop.from_workcell import teleop_config
        from teleskill.teleop.session import CameraImageSource, SessionConfig, SimImageSource, TeleopSession
        from teleskill.teleop.step import TeleopStep
        from teleskill.workcell_config import load_workcell

        server = None
        try:
            wcfg = load_workcell(config, set_)
            if robot not in ("sim", "ur3"):
                raise typer.BadParameter(f"--robot {robot!r}: use sim or ur3")
            step = TeleopStep(teleop_config(wcfg, hardware=robot == "ur3"))
            try:
                dev = make_device(device, wcfg, trace=trace)
            except ConfigError as e:
                raise typer.BadParameter(f"--device {device!r}: {e}") from e
            if device == "keyboard":
                typer.echo(KEY_HELP)
            scfg = SessionConfig(max_episode_s=max_episode_s, engage_ramp=ramp,
                                 engage_margin_rad=wcfg.robot.engage_margin_rad, ramp_step_rad=wcfg.robot.ramp_step_rad)
            evaluate_fn = reset_fn = None
            if robot == "sim":
                from teleskill.operator.collect import evaluation_info
                from teleskill.sim import make_workcell

                wc = make_workcell(task, seed=seed)
                bot = wc.robot
                images = SimImageSource(wc, {"rear": (image_size, image_size), "front": (image_size, image_size)})

                def reset_fn(s):
                    wc.reset(s)

                def evaluate_fn():
                    return evaluation_info(wc)
            elif robot == "ur3":
                from teleskill.cameras.factory import make_camera
                from teleskill.robots.factory import make_robot

                bot = make_robot("ur3", wcfg)
                images = CameraImageSource({"rear": make_camera("realsense", wcfg)})
            repository = None
            if repo is not None:
                from teleskill.data.repository import Repository

                repository = Repository(repo)
            hub = None
            if console:
                from teleskill.console.hub import ConsoleHub
                from teleskill.console.server import serve_console

                hub = ConsoleHub()
                server = serve_console(hub)
                typer.echo(f"console: {server.url}")
            bot.connect()
            try:
                dev.connect()
                try:
                    if isinstance(images, CameraImageSource):
                        images.connect()
                    session = TeleopSession(bot, dev, images, repository, task, scfg, step=step, reset_fn=reset_fn,
                                            evaluate_fn=evaluate_fn, hub=hub)
                    for i in range(episodes):
                        res = session.run_episode(seed=seed + i)
                        typer.echo(f"episode {i}: {res.outcome} ({res.reason}), {res.steps} steps, "
                                   f"success={res.success}, id={res.episode_id}")
                finally:
                    if isinstance(images, CameraImageSource):
                        images.close()
                    dev.close()
            finally:
                bot.close()
        except KeyboardInterrupt:
            typer.echo("teleop: interrupted; the robot was stopped", err=True)
            raise typer.Exit(130) from None
        except TeleskillError as e:
            typer.echo(f"teleop: {e}", err=True)
            raise typer.Exit(1) from e
        finally:
            if server is not None:
                server.stop()
