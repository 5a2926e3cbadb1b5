"""The ``gocmpc`` command line: a typer app with one sub-app per group of commands.

Commands live in their own modules and register themselves here; shared behaviour (exit
codes, error messages, ``--debug``, atomic output) is in :mod:`gocmpc_cli.common`. To add a
command group (``run``, ``bench``, ``check-robots``, ``import``), write a module with a
``register(app)`` function or a ``typer.Typer`` sub-app, and add it below.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Annotated

import typer

from . import (
    import_commands,
    robot_commands,
    run_commands,
    spec_commands,
    sweep_commands,
    viz_commands,
)
from .graph_commands import graph_app

app = typer.Typer(
    name="gocmpc",
    help="Graph-of-Constraints MPC: reactive multi-agent task and motion planning.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,  # handle_errors decides what users see
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        try:
            typer.echo(f"gocmpc {version('gocmpc')}")
        except PackageNotFoundError:
            from gocmpc import __version__

            typer.echo(f"gocmpc {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    show_version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="Print the version and exit.")]
    = False,
) -> None:
    """Graph-of-Constraints MPC: reactive multi-agent task and motion planning."""


spec_commands.register(app)
run_commands.register(app)
robot_commands.register(app)
import_commands.register(app)
sweep_commands.register(app)
viz_commands.register(app)
app.add_typer(graph_app, name="graph")


if __name__ == "__main__":  # pragma: no cover - `python -m gocmpc_cli.main`
    app()
