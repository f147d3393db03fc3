"""``teleskill calibrate``: choose the uncertainty scale ``eps`` of a trained policy from repository data."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the ``calibrate`` verb."""

    @app.command()
    def calibrate(
        policy: Path = typer.Option(..., "--policy", help="Checkpoint directory (teleskill train output)."),
        repo: Path = typer.Option(..., "--repo", help="Demonstration repository to measure xi on."),
        target_quantile: float = typer.Option(0.95, help="Quantile of in-distribution xi to pin."),
        target_level: float = typer.Option(0.5, help="xi_hat that quantile maps to."),
        median_max: float = typer.Option(0.1, help="Cap on the median in-distribution xi_hat (<= 0: no cap)."),
        samples: int = typer.Option(256, help="(image, state) samples drawn from the repository."),
        k: int = typer.Option(64, help="MC-dropout passes per sample."),
        measure: str = typer.Option("det_std", help="Uncertainty measure: det_std (paper) or logdet_std."),
        camera: str = typer.Option("", help="Camera the policy sees (default: each episode's first)."),
        task: str = typer.Option("", help="Only episodes of this task (default: all)."),
        seed: int = typer.Option(0, help="Seed of the sample draw and dropout masks."),
    ) -> None:
        """Choose eps so that in-distribution uncertainty maps to a target level; store CKPT/calibration.json.

        eps = -ln(1 - level) / quantile(xi), lowered if needed so that the median xi_hat <= --median-max.
        The checkpoint's weights and config.json are not modified.
        """
        from teleskill.errors import TeleskillError
        from teleskill.inference.calibrate import calibrate_checkpoint

        if measure not in ("det_std", "logdet_std"):
            raise typer.BadParameter(f"--measure {measure!r}: use det_std or logdet_std")
        try:
            res, path = calibrate_checkpoint(
                policy, repo, target_quantile, target_level, median_max if median_max > 0 else None,
                samples, k, measure, seed, camera, task or None,
            )
        except (TeleskillError, ValueError) as e:
            typer.echo(f"calibrate: {e}", err=True)
            raise typer.Exit(1) from e
        qs = ", ".join(f"{name} {value:.4g}" for name, value in res.xi_quantiles.items())
        typer.echo(f"xi ({res.measure}, K={res.k}, {res.n_samples} samples): {qs}")
        cap = " (lowered by the median cap)" if res.capped_by_median else ""
        typer.echo(f"eps = {res.eps:.6g}{cap}: xi_hat at q{res.quantile:g} = {res.quantile_xi_hat:.3f}, "
                   f"median xi_hat = {res.median_xi_hat:.3f}")
        typer.echo(f"wrote {path}")
