"""Commands about spec files: ``validate``, ``fmt``, ``schema`` and ``compile``."""

from __future__ import annotations

import dataclasses
import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table
from rich.text import Text

from gocmpc.errors import SpecError
from gocmpc.ir.goc import Goc
from gocmpc.problem.feasibility import check_feasibility
from gocmpc.spec.format import comment_lines, comments, to_goc, to_yaml
from gocmpc.spec.loader import syntax_of
from gocmpc.spec.schema import json_schema

from .common import (
    CliError,
    Debug,
    ExitCode,
    check_output_file,
    console,
    emit,
    err_console,
    handle_errors,
    load,
    load_goc,
    parse_seeds,
    print_findings,
    print_spec_error,
)


class SyntaxChoice(StrEnum):
    yaml = "yaml"
    goc = "goc"


Output = Annotated[Path | None, typer.Option(
    "--output", "-o", help="Write here (atomically) instead of to stdout.", dir_okay=False)]


# ---------------------------------------------------------------------- validate
def summary(goc: Goc) -> dict[str, Any]:
    """What ``validate`` reports about a compiled spec (also its ``--json`` form)."""
    kinds: dict[str, int] = {}
    for a, b in goc.graph.edges:
        kinds[goc.edge(a, b).kind] = kinds.get(goc.edge(a, b).kind, 0) + 1
    return {
        "task": goc.name,
        "agents": [{"name": a.name, "kind": a.kind} for a in goc.agents],
        "objects": [o.name for o in goc.objects],
        "nodes": goc.graph.number_of_nodes(),
        "edges": goc.graph.number_of_edges(),
        "edge_kinds": dict(sorted(kinds.items())),
        "subtasks": [{"id": s.id, "steps": list(s.steps), "eligible": list(s.eligible)}
                     for s in goc.subtasks],
        "distinct": [list(p) for p in goc.distinct],
        "synchronised": [n for n in goc.nodes if goc.node(n).synchronised],
        "reached_together": [list(g) for g in goc.synchronise],
        # each `=` of `order:` (a chain a = b = c is two): no edge of the graph, which only
        # points forward, but drawn and counted beside its edges
        "synchronisations": sum(len(g) - 1 for g in goc.synchronise),
        "grasp_intervals": [{"id": m.id, "agents": [str(a) for a in m.agents],
                             "keypoints": list(m.keypoints), "grasp": m.grasp,
                             "release": m.release} for m in goc.manipulations],
    }


def _finding(f) -> dict[str, Any]:
    where = {}
    if f.span is not None:
        where = {"file": f.span.file, "line": f.span.line, "column": f.span.column}
    return {"message": f.message(), **where, "node": f.node, "relation": f.label,
            "residual": f.residual, "static": f.static,
            "depends": [{"keypoint": d.key, "moved_by": d.mover, "how": d.how}
                        for d in f.depends]}


def _diagnostics(error: SpecError) -> list[dict[str, Any]]:
    out = []
    for d in error.diagnostics:
        where = {}
        if d.span is not None:
            where = {"file": d.span.file, "line": d.span.line, "column": d.span.column,
                     "end_line": d.span.end_line, "end_column": d.span.end_column}
        out.append({"message": d.message, **where, "hint": d.hint})
    return out


def _summary_table(path: Path, info: dict[str, Any]) -> Table:
    table = Table(title=Text(f"{path}: {info['task']} is valid", style="bold green"),
                  show_header=False, title_justify="left", expand=False)
    table.add_column(style="bold")
    table.add_column()

    def row(name: str, value: str) -> None:
        table.add_row(name, Text(value))  # Text: spec names are never read as markup

    row("agents", ", ".join(f"{a['name']} ({a['kind']})" for a in info["agents"]))
    row("objects", ", ".join(info["objects"]) or "none")
    row("nodes", str(info["nodes"]))
    kinds = ", ".join(f"{n} {k}" for k, n in info["edge_kinds"].items())
    syncs = info["synchronisations"]
    row("edges", f"{info['edges']}" + (f" ({kinds})" if kinds else "")
        + (f"; {syncs} synchronisation{'s' if syncs > 1 else ''} (=)" if syncs else ""))
    subtasks = [f"<{s['id']}> -> {' | '.join(s['eligible'])}   ({', '.join(s['steps'])})"
                for s in info["subtasks"]]
    if info["distinct"]:
        subtasks.append("distinct: " + ", ".join(" != ".join(p) for p in info["distinct"]))
    row("assignable subtasks", "\n".join(subtasks) or "none")
    together = [" = ".join(g) for g in info["reached_together"]]
    row("synchronised nodes", ", ".join(info["synchronised"] + together) or "none")
    intervals = [f"{m['id']}: {', '.join(m['agents'])} holds {', '.join(m['keypoints'])}: "
                 f"{m['grasp']} -> {m['release'] or 'end'}" for m in info["grasp_intervals"]]
    row("grasp intervals", "\n".join(intervals) or "none")
    return table


@handle_errors
def validate(
    specs: Annotated[list[Path], typer.Argument(
        metavar="SPEC...", help="Spec files (.yaml, .yml or .goc).", dir_okay=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print a machine-readable result.")]
    = False,
    feasibility: Annotated[bool, typer.Option(
        "--feasibility", help="Also solve each node's constraints on their own from the start "
                              "scene and report those that cannot hold (exit 1).")] = False,
    seeds: Annotated[str, typer.Option(
        "--seeds", help="With --feasibility: the scenes to check (their seeds), e.g. 0-4; "
                        "randomised object positions differ between them.")] = "0",
    debug: Debug = False,
) -> None:
    """Compile each spec and report what it contains, or every problem found in it."""
    scene_seeds = parse_seeds(seeds)
    results: list[dict[str, Any]] = []
    failed = 0
    for path in specs:
        try:
            _, goc = load_goc(path)
        except SpecError as e:
            failed += 1
            if as_json:
                results.append({"file": str(path), "ok": False,
                                "diagnostics": _diagnostics(e)})
            else:
                print_spec_error(e)
            continue
        info = summary(goc)
        findings = _feasibility(goc, scene_seeds) if feasibility else []
        if findings:
            failed += 1
        if as_json:
            results.append({"file": str(path), "ok": not findings, **info,
                            **({"feasibility": [_finding(f) for f in findings]}
                               if feasibility else {})})
        else:
            console.print(_summary_table(path, info))
            if feasibility and not findings:
                console.print(Text(f"{path}: every node's constraints can hold from the start "
                                   f"scene ({'seed' if len(scene_seeds) == 1 else 'seeds'} "
                                   f"{seeds.strip()})", style="green"),
                              soft_wrap=True)
            print_findings(findings, path)
    if as_json:
        emit(json.dumps({"ok": not failed, "results": results}, indent=2) + "\n", None)
    elif failed and len(specs) > 1:
        err_console.print(Text(f"{failed} of {len(specs)} specs have errors", style="bold red"),
                          soft_wrap=True)
    if failed:
        raise typer.Exit(int(ExitCode.SPEC))


def _feasibility(goc: Goc, seeds: list[int]) -> list:
    """The findings of every seed's start scene, each once (the first seed that shows it)."""
    seen, out = set(), []
    for seed in seeds:
        for f in check_feasibility(goc, goc.sample_scene(seed)):
            key = (f.node, f.where, f.label)
            if key not in seen:
                seen.add(key)
                out.append(dataclasses.replace(f, origin=f"the start scene of seed {seed}")
                           if len(seeds) > 1 else f)
    return out


# ---------------------------------------------------------------------- fmt
@handle_errors
def fmt(
    spec: Annotated[Path, typer.Argument(metavar="SPEC", help="A spec file.", dir_okay=False)],
    to: Annotated[SyntaxChoice | None, typer.Option(
        "--to", help="Syntax to write (default: that of --output, else of SPEC).")] = None,
    output: Output = None,
    check: Annotated[bool, typer.Option(
        "--check", help="Only check: exit 1 if SPEC is not in canonical form.")] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Overwrite an --output file other than SPEC that has comments of "
                        "its own.")] = False,
    debug: Debug = False,
) -> None:
    """Print a spec in canonical form, or convert it between YAML and .goc. Comments are
    kept: each goes before the entry it preceded, or stays at the end of its line. An
    --output file other than SPEC that has comments is not overwritten without --force."""
    source = syntax_of(spec)
    target = to.value if to is not None else (syntax_of(output) if output else source)
    if output is not None and to is not None:
        try:
            implied = syntax_of(output)
        except SpecError:
            implied = target  # an unusual suffix: --to says what to write
        if implied != target:
            raise typer.BadParameter(f"--to {target} but '{output}' names a {implied} file",
                                     param_hint="--to")
    if check and (output is not None or target != source):
        raise typer.BadParameter("--check compares SPEC with its canonical form in its own "
                                 "syntax; it takes neither --to another syntax nor --output",
                                 param_hint="--check")
    check_output_file(output)
    parsed, text = load(spec)
    kept = comments(text, source)
    canonical = to_yaml(parsed, kept) if target == "yaml" else to_goc(parsed, kept)
    written = comment_lines(canonical, target)
    if len(written) < len({c.line for c in kept}):  # never silently: a bug of the writer
        raise CliError(f"{spec}: the canonical form would lose comments "
                       f"({len({c.line for c in kept}) - len(written)} of "
                       f"{len({c.line for c in kept})} lines): nothing written",
                       hint="please report it; --check and printing are unaffected")
    if check:
        if text != canonical:
            err_console.print(Text(f"{spec}: not in canonical form "
                                   f"(run 'gocmpc fmt {spec} -o {spec}')"), soft_wrap=True)
            raise typer.Exit(int(ExitCode.SPEC))
        console.print(Text(f"{spec}: canonical"), soft_wrap=True)
        return
    if output is not None and output.is_file() and not force and not _same(output, spec):
        lost = comment_lines(output.read_text(), target)
        if lost:
            raise CliError(f"{output} has comments of its own ({_lines(lost)}): not "
                           "overwritten",
                           hint="--force overwrites it anyway; without --output the "
                                "canonical form is printed")
    emit(canonical, output)


def _same(a: Path, b: Path) -> bool:
    try:
        return a.samefile(b)
    except OSError:
        return False


def _lines(numbers: list[int]) -> str:
    shown = ", ".join(map(str, numbers[:5])) + (", ..." if len(numbers) > 5 else "")
    return ("line " if len(numbers) == 1 else "lines ") + shown


# ---------------------------------------------------------------------- schema, compile
@handle_errors
def schema(output: Output = None, debug: Debug = False) -> None:
    """Print the JSON Schema of the YAML spec format (for editors and other tools)."""
    check_output_file(output)
    emit(json.dumps(json_schema(), indent=2) + "\n", output)


@handle_errors
def compile_command(
    spec: Annotated[Path, typer.Argument(metavar="SPEC", help="A spec file.", dir_okay=False)],
    emit_ir: Annotated[bool, typer.Option(
        "--emit-ir", help="Print the compiled graph (Goc.to_dict()) as JSON.")] = False,
    output: Output = None,
    debug: Debug = False,
) -> None:
    """Compile a spec; with --emit-ir, show what the compiler made."""
    if output is not None and not emit_ir:
        raise typer.BadParameter("--output needs --emit-ir", param_hint="--output")
    check_output_file(output)
    _, goc = load_goc(spec)
    if emit_ir:
        emit(json.dumps(goc.to_dict(), indent=2) + "\n", output)
        return
    console.print(Text(f"{spec}: compiled {goc.name}: {goc.graph.number_of_nodes()} nodes, "
                       f"{goc.graph.number_of_edges()} edges, structure {goc.structure_hash()}"),
                  soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the top-level app."""
    app.command("validate")(validate)
    app.command("fmt")(fmt)
    app.command("schema")(schema)
    app.command("compile")(compile_command)
