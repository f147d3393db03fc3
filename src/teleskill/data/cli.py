"""``teleskill data``: list, inspect, check, replay, label, export and import demonstrations."""

from __future__ import annotations

from pathlib import Path

import typer

_REPO = typer.Option(Path("data"), "--repo", help="Repository folder (holds catalog.sqlite and episodes/).")


def _open(repo: Path, create: bool = False):
    from teleskill.data.repository import Repository
    from teleskill.errors import DataError

    try:
        return Repository(repo, create=create)
    except DataError as e:
        typer.secho(str(e), fg="red", err=True)
        raise typer.Exit(2) from e


def _fail(e: Exception) -> None:
    typer.secho(str(e), fg="red", err=True)
    raise typer.Exit(1) from e


def _tri(v: bool | None) -> str:
    return "?" if v is None else ("yes" if v else "no")


def register(app: typer.Typer) -> None:
    """Add the ``data`` sub-command group."""
    data = typer.Typer(help="Demonstration repository: ls, show, check, replay, label, export, import.",
                       no_args_is_help=True, rich_markup_mode=None)
    app.add_typer(data, name="data")

    @data.command("ls")
    def ls(
        repo: Path = _REPO,
        task: str | None = typer.Option(None, help="Only this task."),
        source: str | None = typer.Option(None, help="Only this source: teleop, correction, autonomous, scripted."),
        round_index: int | None = typer.Option(None, "--round", help="Only this collection round."),
        success: bool | None = typer.Option(None, "--success/--failure", help="Only successes / failures."),
    ) -> None:
        """List episodes (rich table)."""
        from rich.console import Console
        from rich.table import Table

        r = _open(repo)
        rows = r.episodes(task=task, source=source, round_index=round_index, success=success)
        t = Table(title=f"{len(rows)} episode(s) in {repo}")
        for col in ("id", "task", "source", "round", "success", "steps", "duration s", "Hz (nominal)",
                    "over budget", "modes", "interventions"):
            t.add_column(col)
        for x in rows:
            t.add_row(str(x.id), x.task, x.source, str(x.round), _tri(x.success), str(x.length),
                      f"{x.duration_s:.1f}", f"{x.achieved_hz:.1f} ({x.control_hz:g})", str(x.ticks_over_budget),
                      ">".join(x.mode_sequence), str(x.n_interventions))
        Console().print(t)

    @data.command("show")
    def show(episode: int = typer.Argument(..., help="Episode id."), repo: Path = _REPO) -> None:
        """Summary, cadence and action statistics of one episode."""
        import json

        import numpy as np
        from rich.console import Console
        from rich.table import Table

        from teleskill.data.recorder import Cadence
        from teleskill.errors import DataError
        from teleskill.spaces import ACTION_NAMES

        r = _open(repo)
        try:
            row = r.row(episode)
            ep = r.load(episode, cameras=[])
        except DataError as e:
            _fail(e)
        cad = Cadence.from_timestamps(ep.timestamp, row.control_hz)
        con = Console()
        con.print(f"[bold]episode {row.id}[/] task={row.task} source={row.source} round={row.round} "
                  f"seed={row.seed} success={_tri(row.success)} file={row.path}")
        con.print(f"{row.length} steps, {row.duration_s:.2f} s, cameras {row.cameras}, modes {row.mode_sequence}")
        con.print(f"cadence: {cad.summary()}")
        actors = {a: ep.actor.count(a) for a in sorted(set(ep.actor))}
        con.print(f"actors: {actors}; intervention steps {int(ep.intervention.sum())}; "
                  f"clipped steps per axis {ep.clipped.sum(0).tolist()}")
        if np.isfinite(ep.xi_hat).any():
            con.print(f"xi_hat: mean {np.nanmean(ep.xi_hat):.3f}, max {np.nanmax(ep.xi_hat):.3f}; speed factor "
                      f"mean {np.nanmean(ep.speed_factor):.3f}")
        t = Table(title="action statistics")
        for col in ("dim", "mean", "std", "min", "max"):
            t.add_column(col)
        for i, name in enumerate(ACTION_NAMES):
            a = ep.action[:, i]
            t.add_row(name, f"{a.mean():+.4f}", f"{a.std():.4f}", f"{a.min():+.4f}", f"{a.max():+.4f}")
        con.print(t)
        if row.metadata:
            con.print(f"metadata: {json.dumps(row.metadata, default=str)[:2000]}")

    @data.command("check")
    def check(
        repo: Path = _REPO,
        reindex: bool = typer.Option(False, "--reindex", help="Rebuild the catalog from the files afterwards "
                                     "(also when catalog.sqlite is gone)."),
    ) -> None:
        """Check catalog vs files (existence, sizes, SHA-256, readability); exit 1 when problems remain."""
        rebuild = reindex and (repo / "episodes").is_dir() and not (repo / "catalog.sqlite").exists()
        if rebuild:
            typer.echo(f"{repo}: no catalog.sqlite; rebuilding it from the episode files")
        r = _open(repo, create=rebuild)
        rep = r.check()
        found = rep.lines()
        for line in found:
            typer.secho(line, fg="red")
        for p in rep.active_partials:
            typer.echo(f"recording in progress: {p}")
        if not reindex:
            typer.echo(f"{rep.n_episodes} episode(s); " + ("OK" if rep.ok else f"{len(found)} problem(s)"))
            if not rep.ok:
                raise typer.Exit(1)
            return
        fixed = r.reindex()
        for p in fixed.recovered_partials:
            typer.echo(f"recovered complete recording: {p}")
        for p in fixed.removed_partials:
            typer.echo(f"removed incomplete recording: {p}")
        for p in fixed.added:
            typer.echo(f"catalogued: {p}")
        for p in fixed.dropped_rows:
            typer.echo(f"dropped catalog row of missing file: {p}")
        rep = r.check()
        left = rep.lines()
        for line in left:
            typer.secho(f"still: {line}", fg="red")
        typer.echo(f"{rep.n_episodes} episode(s); {len(found)} problem(s) found before --reindex, "
                   + ("none left" if rep.ok else f"{len(left)} left (the 'still:' lines)"))
        if not rep.ok:
            raise typer.Exit(1)

    @data.command("label")
    def label(
        episode: int = typer.Argument(..., help="Episode id."),
        success: bool = typer.Option(..., "--success/--failure", help="The outcome."),
        repo: Path = _REPO,
    ) -> None:
        """Set an episode's success label."""
        from teleskill.errors import DataError

        try:
            _open(repo).set_success(episode, success)
        except DataError as e:
            _fail(e)

    @data.command("replay")
    def replay(
        episode: int = typer.Argument(..., help="Episode id."),
        repo: Path = _REPO,
        video: Path | None = typer.Option(None, help="Write an mp4 of both cameras here."),
    ) -> None:
        """Re-run an episode's actions in the simulator from its recorded start state and seed."""
        from teleskill.errors import TeleskillError
        from teleskill.sim.replay import replay_episode

        try:
            res = replay_episode(_open(repo), episode, video=video)
        except TeleskillError as e:
            _fail(e)
        typer.echo(f"replayed {len(res.replayed_tcp)} steps; TCP vs recorded: mean {res.mean_error_m * 1e3:.1f} mm, "
                   f"max {res.max_error_m * 1e3:.1f} mm" + (f"; video {res.video} ({res.video_frames} frames)"
                                                           if res.video else ""))
        if res.defaults:
            typer.echo(f"note: the episode stores no {' / '.join(res.defaults)} config (recorded before they were "
                       "stored); the defaults were used, so the replay may differ from the recording")

    @data.command("export")
    def export(
        format: str = typer.Option(..., "--format", help="lerobot or robomimic."),
        out: Path = typer.Option(..., "--out", help="Output folder (robomimic: folder or .hdf5 file)."),
        repo: Path = _REPO,
        task: str | None = typer.Option(None, help="Only this task."),
        success_only: bool = typer.Option(False, help="Only successful episodes."),
    ) -> None:
        """Export the repository to the LeRobot v3.0 layout or a robomimic HDF5 file."""
        from teleskill.errors import DataError

        r = _open(repo)
        try:
            if format == "lerobot":
                from teleskill.data.export_lerobot import export_lerobot

                res = export_lerobot(r, out, task=task, success_only=success_only)
                typer.echo(f"wrote {res.episodes} episodes, {res.frames} frames at {res.fps} fps to {res.root}; "
                           f"videos decode to {res.video_frames}")
            elif format == "robomimic":
                from teleskill.data.export_robomimic import export_robomimic

                typer.echo(f"wrote {export_robomimic(r, out, task=task, success_only=success_only)}")
            else:
                raise typer.BadParameter("--format must be lerobot or robomimic")
        except DataError as e:
            _fail(e)

    @data.command("import")
    def import_(
        path: Path = typer.Argument(..., help="An aai4r .h5 file or a folder of them."),
        format: str = typer.Option("aai4r", "--format", help="Source format (aai4r)."),
        repo: Path = _REPO,
        task: str | None = typer.Option(None, help="Task name (default: the folder name)."),
        channel_order: str = typer.Option("bgr", help="Channel order of the source images: bgr or rgb."),
    ) -> None:
        """Import episodes recorded by the paper authors' code."""
        from teleskill.errors import DataError

        if format != "aai4r":
            raise typer.BadParameter("--format must be aai4r")
        from teleskill.data.import_aai4r import import_aai4r

        try:
            rep = import_aai4r(_open(repo, create=True), path, task=task, channel_order=channel_order)
        except DataError as e:
            _fail(e)
        typer.echo(f"imported {len(rep.imported)} episode(s) {rep.imported}; skipped {len(rep.skipped)} already "
                   f"imported; {len(rep.failed)} failed")
        for p, why in rep.failed:
            typer.secho(f"failed: {p}: {why}", fg="red")
        if rep.failed:
            raise typer.Exit(1)
