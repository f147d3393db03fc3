"""``teleskill demo``: the whole system end to end in the simulated workcell (see :mod:`teleskill.demo`)."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        config: str = typer.Option("demo", "--config", help="Preset name (demo, paper) or a TOML file of DemoConfig."),
        set_: list[str] = typer.Option([], "--set", help="Override a setting, e.g. eval_trials=20 or train.steps=800."),
        out: Path = typer.Option(Path("runs/demo"), "--out", help="Run folder (repository, checkpoints, report)."),
        fresh: bool = typer.Option(False, "--fresh", help="Delete the run folder first (else finished stages are reused)."),
    ) -> None:
        """Collect demonstrations with the simulated VR operator, train the HSN, run it with conservative skill
        inference (CSI on vs off), do one shared-autonomy round with the simulated supervisor, and write a report.

        Writes OUT/results.json, OUT/report.html, OUT/report.md, OUT/eval/.../videos/*.mp4 and the repository and
        checkpoints; prints a final table. The default preset fits a 2-core CPU in under 20 minutes (19 min on one
        without bf16, set-up included).
        """
        from teleskill.config import apply_overrides, load_config
        from teleskill.demo import PRESETS, DemoConfig, run_demo
        from teleskill.errors import TeleskillError

        try:
            if config in PRESETS:
                cfg = apply_overrides(PRESETS[config](), set_)
            else:
                cfg = load_config(DemoConfig, config, set_)
            run_demo(cfg, out, fresh=fresh)
        except TeleskillError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from e
