"""``teleskill console``: the operator's web console, standalone with a built-in simulated run (``--demo``).

Inside a real run the console is started by ``teleskill run/sap/teleop --console``, which calls
:func:`teleskill.console.server.serve_console` on the loop's own :class:`~teleskill.console.hub.ConsoleHub`.
"""

from __future__ import annotations

import time

import typer


def register(app: typer.Typer) -> None:
    @app.command("console")
    def console(
        demo: bool = typer.Option(False, "--demo", help="Feed the console from a built-in simulated run."),
        host: str = typer.Option("127.0.0.1", help="Address to listen on (loopback unless --allow-remote)."),
        port: int = typer.Option(8765, help="TCP port (0 picks a free one)."),
        allow_remote: bool = typer.Option(
            False, "--allow-remote", help="Allow a non-loopback --host; a token is then required on every request."
        ),
        token: str = typer.Option("", help="Access token (default: generated with --allow-remote, none otherwise)."),
        task: str = typer.Option("pouring", help="Demo task: pouring, pick_place or multi_skill."),
        seed: int = typer.Option(0, help="Demo workcell seed."),
        duration: float = typer.Option(0.0, help="Stop after this many seconds (0: until Ctrl-C)."),
        stand_in: bool = typer.Option(
            False, "--stand-in", help="Use the kinematic stand-in workcell even when the simulator is installed."
        ),
    ) -> None:
        """Live web console: camera, robot state, uncertainty plot, help requests, takeovers, pause button."""
        from teleskill.console.feeder import DemoFeeder, FeederConfig
        from teleskill.console.hub import ConsoleHub
        from teleskill.console.server import generate_token, serve_console
        from teleskill.errors import TeleskillError

        if not demo:
            typer.echo(
                "The console shows a running control loop: start it with `teleskill run/sap/teleop --console`, "
                "or try it now with `teleskill console --demo`.",
                err=True,
            )
            raise typer.Exit(2)
        tok = token or (generate_token() if allow_remote else None)
        hub = ConsoleHub()
        try:
            server = serve_console(hub, host=host, port=port, token=tok, allow_remote=allow_remote)
        except TeleskillError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from e
        feeder = DemoFeeder(hub, FeederConfig(task=task, seed=seed, use_sim=not stand_in)).start()
        typer.echo(f"console: {server.url}")
        if tok:
            typer.echo(f"access token: {tok}  (header X-Teleskill-Token or ?token=)")
        typer.echo(f"demo workcell: {type(feeder.workcell).__name__}; Ctrl-C to stop")
        t0 = time.monotonic()
        try:
            while feeder.error is None and (duration <= 0 or time.monotonic() - t0 < duration):
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            feeder.stop()
            server.stop()
        if feeder.error is not None:
            typer.echo(f"error: the demo loop stopped: {feeder.error}", err=True)
            raise typer.Exit(1)
        typer.echo(f"stopped after {feeder.ticks} ticks, {len(hub.events())} events")
