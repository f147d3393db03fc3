"""``teleskill sim``: snapshots of the simulated workcell and an interactive viewer."""

from __future__ import annotations

from pathlib import Path

import typer

sim_app = typer.Typer(help="The simulated workcell (MuJoCo UR3 + gripper, pouring / pick-and-place).", no_args_is_help=True, rich_markup_mode=None)


@sim_app.command("snapshot")
def snapshot(
    task: str = typer.Option("pouring", help="pouring | pick_place | multi_skill"),
    out: Path = typer.Option(Path("snapshots"), help="Output folder for one PNG per camera."),
    seed: int = typer.Option(0, help="Episode seed."),
    width: int = typer.Option(640, help="Image width [px]."),
    height: int = typer.Option(480, help="Image height [px]."),
) -> None:
    """Write a PNG from each camera (headless)."""
    from PIL import Image

    from teleskill.errors import TeleskillError
    from teleskill.sim.scene import CAMERA_NAMES
    from teleskill.sim.workcell import make_workcell

    try:
        wc = make_workcell(task, seed=seed)
    except TeleskillError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    out.mkdir(parents=True, exist_ok=True)
    try:
        for cam in CAMERA_NAMES:
            path = out / f"{wc.task_name}_{cam}_seed{seed}.png"
            Image.fromarray(wc.render(cam, height, width)).save(path)
            typer.echo(str(path))
    finally:
        wc.close()


@sim_app.command("view")
def view(
    task: str = typer.Option("pouring", help="pouring | pick_place | multi_skill"),
    seed: int = typer.Option(0, help="Episode seed."),
) -> None:
    """Open the interactive MuJoCo viewer (needs a display)."""
    import os

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        typer.echo(
            "error: no display found (DISPLAY is not set); the viewer needs a desktop session. "
            "Use `teleskill sim snapshot` for headless images.",
            err=True,
        )
        raise typer.Exit(1)
    os.environ["MUJOCO_GL"] = "glfw"
    import mujoco.viewer

    from teleskill.sim.workcell import make_workcell

    wc = make_workcell(task, seed=seed)
    try:
        mujoco.viewer.launch(wc.model, wc.data)
    except Exception as e:  # noqa: BLE001 - any viewer failure becomes a message, not a traceback
        typer.echo(f"error: the MuJoCo viewer could not open ({e}); use `teleskill sim snapshot` instead.", err=True)
        raise typer.Exit(1) from None
    finally:
        wc.close()


def register(app: typer.Typer) -> None:
    """Add the ``sim`` verbs to the ``teleskill`` command."""
    app.add_typer(sim_app, name="sim")
