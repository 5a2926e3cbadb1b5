"""``gocmpc check-robots``: connect to each arm, read its state, move nothing."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from .common import Debug, ExitCode, console, handle_errors


@handle_errors
def check_robots(
    robots: Annotated[Path, typer.Argument(help="Lab file, e.g. robots/lab.yaml.")]
    = Path("robots/lab.yaml"),
    debug: Debug = False,
) -> None:
    """Read every arm's state (receive interface only) and print it; exit 3 if one is not ready.

    Set GOCMPC_FAKE_RTDE=1 to run against the built-in fake arms."""
    from gocmpc.backends.ur5e.check import check_robots as check
    from gocmpc.backends.ur5e.robots import load_robots

    rows = check(load_robots(robots))
    table = Table(title=f"arms in {robots}")
    for col in ("arm", "ip", "connected", "robot mode", "safety mode", "TCP (world, m)",
                "in workspace", "error"):
        table.add_column(col)
    for r in rows:
        tcp = ", ".join(f"{v:.3f}" for v in r.tcp_world[:3]) if r.tcp_world else "-"
        table.add_row(r.name, r.ip, "yes" if r.connected else "no", r.robot_mode or "-",
                      r.safety_mode or "-", tcp, str(r.inside_workspace), r.error or "")
    console.print(table)
    if not all(getattr(r, "ready", r.connected) for r in rows):
        raise typer.Exit(int(ExitCode.FAILURE))


def register(app: typer.Typer) -> None:
    app.command("check-robots")(check_robots)
