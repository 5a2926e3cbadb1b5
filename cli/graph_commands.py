"""``gocmpc graph ...``: drawing the compiled Graph of Constraints."""

from __future__ import annotations

import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from gocmpc.viz.graph import RenderError, format_for_path, to_dot, to_mermaid, write_graph

from .common import CliError, Debug, check_output_file, console, handle_errors, load_goc

graph_app = typer.Typer(help="Draw the graph of constraints a spec compiles to.",
                        no_args_is_help=True)


class GraphFormat(StrEnum):
    dot = "dot"
    mmd = "mmd"
    svg = "svg"
    png = "png"


class EngineChoice(StrEnum):
    auto = "auto"
    graphviz = "graphviz"
    matplotlib = "matplotlib"


@graph_app.command("render")
@handle_errors
def render(
    spec: Annotated[Path, typer.Argument(metavar="SPEC", help="A spec file.", dir_okay=False)],
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", dir_okay=False,
        help="Output file; its suffix (.dot .mmd .svg .png) picks the format. "
             "Without it, DOT or Mermaid text goes to stdout.")] = None,
    format_: Annotated[GraphFormat | None, typer.Option(
        "--format", "-f", help="Format to write, whatever the suffix.")] = None,
    engine: Annotated[EngineChoice, typer.Option(
        help="Image renderer: Graphviz's dot when on PATH (auto), or matplotlib.")]
    = EngineChoice.auto,
    debug: Debug = False,
) -> None:
    """Render SPEC's graph as DOT, Mermaid, SVG or PNG."""
    fmt = format_.value if format_ is not None else None
    if fmt is None and output is not None:
        try:
            fmt = format_for_path(output)
        except RenderError as e:  # the user's file name, checked before compiling
            raise CliError(str(e), hint="use --format dot|mmd|svg|png to choose") from None
    fmt = fmt or "dot"
    if output is None and fmt in ("svg", "png"):
        raise typer.BadParameter(f"{fmt} images need --output FILE", param_hint="--format")
    check_output_file(output)
    _, goc = load_goc(spec)
    if output is None:
        sys.stdout.write(to_dot(goc) if fmt == "dot" else to_mermaid(goc))
        return
    try:
        made_by = write_graph(goc, output, fmt, engine.value)  # type: ignore[arg-type]
    except OSError as e:
        raise CliError(f"cannot write '{output}': {e.strerror or e}") from None
    console.print(Text(f"wrote {output} ({fmt}, {made_by})"), soft_wrap=True)
