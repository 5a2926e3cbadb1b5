"""``gocmpc sweep FILE.yaml``: a grid of trials (gocmpc.sweep.grid), serially or on Ray.

:func:`execute` is shared with ``gocmpc bench``: it runs trials with a progress bar and an
ETA and returns their records in trial order, whichever executor ran them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from gocmpc.sweep.executor import EXECUTORS, run_trials
from gocmpc.sweep.grid import load_sweep
from gocmpc.sweep.trial import Trial

from .common import CliError, Debug, ExitCode, console, handle_errors, write_output
from .tables import aggregate_table, print_collisions, print_failures, progress_bar, results_table

Executor = Annotated[str, typer.Option(
    help="serial (this process, the default) or ray (one worker process per trial).")]
Address = Annotated[str | None, typer.Option(
    help="Ray cluster address (e.g. ray://head:10001); default: start Ray locally.")]
Workers = Annotated[int | None, typer.Option(
    min=1, help="Local Ray: CPUs to use (default: all).")]
JsonOut = Annotated[Path | None, typer.Option(
    "--json", help="Write the trial records to this file ('-': print them instead of the "
                   "table).")]


def execute(trials: Sequence[Trial], executor: str, address: str | None,
            workers: int | None, show_progress: bool) -> list[dict[str, Any]]:
    """Run ``trials`` with a progress bar; records in trial order."""
    if executor not in EXECUTORS:
        raise CliError(f"unknown executor '{executor}'", hint=" or ".join(EXECUTORS),
                       code=ExitCode.USAGE)
    if address is not None and executor != "ray":
        raise CliError("--address is for --executor ray", code=ExitCode.USAGE)
    with progress_bar(len(trials), f"{len(trials)} trials ({executor})",
                      show_progress) as advance:
        def done(rec: dict[str, Any]) -> None:
            advance(f"{rec['spec']} seed {rec['seed']}: "
                    f"{'ok' if rec['success'] else 'FAIL'}")

        return run_trials(trials, executor, address, workers, done)


def emit_records(records: list[dict[str, Any]], json_out: Path | None) -> bool:
    """Write the records where ``--json`` says; True if they went to stdout (no table)."""
    if json_out is None:
        return False
    text = json.dumps(records, indent=2) + "\n"
    if str(json_out) == "-":
        console.file.write(text)
        return True
    write_output(json_out, text)
    return False


@handle_errors
def sweep(
    file: Annotated[Path, typer.Argument(help="Sweep file, e.g. benchmarks/scalability.yaml.")],
    executor: Executor = "serial",
    address: Address = None,
    workers: Workers = None,
    json_out: JsonOut = None,
    trials: Annotated[bool, typer.Option(
        "--trials", help="Also print one row per trial.")] = False,
    dry_run: Annotated[bool, typer.Option(
        help="List the trials and run none.")] = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
    debug: Debug = False,
) -> None:
    """Run every trial of a sweep file; print the paper's columns per configuration."""
    name, todo = load_sweep(file)
    if dry_run:
        for t in todo:
            console.print(f"{t.index:4d} {t.label} {t.variant} {t.planner} {t.world} "
                          f"seed {t.seed}", soft_wrap=True)
        console.print(f"{len(todo)} trials")
        return
    records = execute(todo, executor, address, workers, not quiet)
    if emit_records(records, json_out):
        return
    if trials:
        console.print(results_table(records, f"{name}: trials"))
    console.print(aggregate_table(records, f"{name}: {len(records)} trials"))
    print_failures(records)
    print_collisions(records)


def register(app: typer.Typer) -> None:
    app.command("sweep")(sweep)
