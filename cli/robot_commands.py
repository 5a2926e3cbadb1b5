"""``gocmpc check-robots``: connect to each arm, read its state, move nothing."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated

import typer

from .common import Debug, ExitCode, console, handle_errors
from .tables import robots_table


@handle_errors
def check_robots(
    robots: Annotated[Path, typer.Argument(help="Lab file, e.g. robots/lab.yaml.")]
    = Path("robots/lab.yaml"),
    as_json: Annotated[bool, typer.Option("--json", help="Print every arm's state as JSON.")]
    = False,
    debug: Debug = False,
) -> None:
    """Read every arm's state (receive interface only) and print it; exit 3 if one is not ready.

    Set GOCMPC_FAKE_RTDE=1 to run against the built-in fake arms."""
    from gocmpc.backends.ur5e.check import check_robots as check
    from gocmpc.backends.ur5e.robots import load_robots

    rows = check(load_robots(robots))
    if as_json:
        console.print_json(json.dumps([dataclasses.asdict(r) for r in rows]))
    else:
        console.print(robots_table(rows, f"arms in {robots}"))
    if not all(getattr(r, "ready", r.connected) for r in rows):
        raise typer.Exit(int(ExitCode.FAILURE))


def register(app: typer.Typer) -> None:
    app.command("check-robots")(check_robots)
