"""The ``teleskill`` command. Each verb lives beside the code it drives, in ``<package>/cli.py``
with a ``register(app)`` function; those modules import heavy libraries (torch, mujoco) only inside
the commands, so ``teleskill --help`` stays fast."""

from __future__ import annotations

import importlib

import typer

from teleskill import __version__

#: modules that add verbs, in the order they appear in ``--help``.
VERB_MODULES = (
    "teleskill.demo_cli",
    "teleskill.sim.cli",
    "teleskill.teleop.cli",
    "teleskill.data.cli",
    "teleskill.operator.cli",
    "teleskill.skills.cli",
    "teleskill.inference.cli",
    "teleskill.autonomy.cli",
    "teleskill.evaluation.cli",
    "teleskill.evaluation.diagnose_cli",
    "teleskill.console.cli",
    "teleskill.doctor",
)

app = typer.Typer(
    name="teleskill",
    help=(
        "Teach a UR3 manipulation skills by VR teleoperation, learn them with a hierarchical skill "
        "network, and run them with uncertainty-aware caution while a human supervises.\n\n"
        "Units: metres, radians (degrees only where a name says so), seconds; quaternions xyzw; "
        "poses in the robot base frame."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # unit brackets such as [s] or [px] in help texts are text, not markup
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"teleskill {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """teleskill command line."""


def _register_all() -> None:
    for name in VERB_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # the verb module does not exist (yet): nothing to register
                continue
            raise
        mod.register(app)


_register_all()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
