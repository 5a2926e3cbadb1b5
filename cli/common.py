"""What every ``gocmpc`` command shares: consoles, exit codes, error handling, file output.

Commands stay thin: they parse options, call the library and print. The
:func:`handle_errors` decorator turns every failure into a message and an exit code, so a
user never sees a traceback unless they ask for one with ``--debug``:

=====  ==========================================================================
code   meaning
=====  ==========================================================================
0      success
1      the spec (or an input/output file) is wrong: diagnostics on stderr
2      usage error (bad option or argument; typer/click's own code)
3      a solver, robot or render tool failed, or an internal error
=====  ==========================================================================
"""

from __future__ import annotations

import functools
import sys
import traceback
from collections.abc import Callable
from enum import IntEnum
from pathlib import Path
from typing import Annotated, ParamSpec, TypeVar

import typer
from rich.console import Console
from rich.text import Text

from gocmpc.errors import (
    BackendError,
    Diagnostic,
    GocmpcError,
    SolverError,
    SpecError,
    UsageError,
)
from gocmpc.io import atomic_write
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.goc import Goc
from gocmpc.spec.ast import TaskSpec
from gocmpc.spec.loader import parse_spec_text, read_text, syntax_of

# rich resolves sys.stdout/sys.stderr when printing, so test runners can capture both
console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)


class ExitCode(IntEnum):
    OK = 0
    SPEC = 1
    USAGE = 2
    FAILURE = 3


class CliError(Exception):
    """A failure the CLI reports itself (an unknown output format, an unwritable file)."""

    def __init__(self, message: str, hint: str | None = None, code: ExitCode = ExitCode.SPEC):
        super().__init__(message)
        self.message = message
        self.hint = hint
        self.code = code


Debug = Annotated[bool, typer.Option(
    "--debug", envvar="GOCMPC_DEBUG", help="Show tracebacks for failures.")]

P = ParamSpec("P")
R = TypeVar("R")


def print_error(message: str, hint: str | None = None) -> None:
    """``error: message`` (+ hint) on stderr, red when stderr is a terminal."""
    text = Text("error: ", style="bold red") + Text(message)
    if hint:
        text += Text("\n  hint: ", style="cyan") + Text(hint)
    err_console.print(text, soft_wrap=True)


def print_spec_error(error: SpecError) -> None:
    """Every diagnostic as ``file:line:col: error: message``, the source line and a caret."""
    text = Text(error.render())
    text.highlight_regex(r"(?m)(?<=: )error:", "bold red")
    text.highlight_regex(r"(?m)^  hint:", "cyan")
    text.highlight_regex(r"(?m)^ +\^+$", "bold green")
    err_console.print(text, soft_wrap=True)  # soft wrap: never break a caret line


def handle_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Map failures to messages and exit codes (module docstring); ``debug`` shows traces.

    The wrapped command must take a ``debug`` keyword (use the :data:`Debug` option).
    """

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        debug = bool(kwargs.get("debug"))
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, typer.TyperException):
            raise  # typer's own exits and usage errors (exit 2) pass through
        except Exception as e:  # noqa: BLE001 - the last line of defence: no raw tracebacks
            code = report(e, debug)
            if debug:
                traceback.print_exception(e, file=sys.stderr)
            raise typer.Exit(int(code)) from None

    return wrapper


def report(error: Exception, debug: bool = False) -> ExitCode:
    """Print ``error`` for a user and return the exit code it means."""
    if isinstance(error, SpecError):
        print_spec_error(error)
        return ExitCode.SPEC
    if isinstance(error, CliError):
        print_error(error.message, error.hint)
        return error.code
    if isinstance(error, UsageError):
        print_error(str(error))
        return ExitCode.USAGE
    if isinstance(error, (SolverError, BackendError)):
        print_error(f"{type(error).__name__}: {error}")
        return ExitCode.FAILURE
    if isinstance(error, GocmpcError):
        print_error(str(error))
        return ExitCode.FAILURE
    print_error(f"internal error: {type(error).__name__}: {error}",
                None if debug else "rerun with --debug to see the traceback")
    return ExitCode.FAILURE


# ---------------------------------------------------------------------- specs
def with_source(error: SpecError, file: str, text: str) -> SpecError:
    """``error`` able to quote ``file`` (the loader's errors do not keep the source text)."""
    if file in error.sources:
        return error
    return SpecError(error.diagnostics, {**error.sources, file: text})


def load(path: Path) -> tuple[TaskSpec, str]:
    """Read and validate a spec; returns it with its text. Diagnostics quote the source."""
    file = str(path)
    syntax = syntax_of(path)
    text = read_text(path)
    try:
        return parse_spec_text(text, file, syntax), text
    except SpecError as e:
        raise with_source(e, file, text) from None


def load_goc(path: Path) -> tuple[TaskSpec, Goc]:
    """Read, validate and compile a spec; every :class:`SpecError` can quote the source."""
    spec, text = load(path)
    try:
        return spec, compile_spec(spec, sources={str(path): text})
    except SpecError as e:
        raise with_source(e, str(path), text) from None


def print_findings(findings, path: Path, warning: bool = False) -> None:
    """Feasibility findings as ``file:line:col: error: ...`` with the spec line and a caret
    (``warning:`` instead of ``error:`` when the run goes on regardless)."""
    try:
        source = path.read_text()
    except OSError:
        source = None
    for f in findings:
        text = Text(Diagnostic(f.message(), f.span).render(source))
        if warning:
            text = Text(text.plain.replace(": error: ", ": warning: ", 1))
        text.highlight_regex(r"(?m)(?<=: )(error|warning):", "bold red" if not warning
                             else "bold yellow")
        text.highlight_regex(r"(?m)^ +\^+$", "bold green")
        err_console.print(text, soft_wrap=True)


# ---------------------------------------------------------------------- output
def write_output(path: Path, data: str | bytes) -> None:
    """Write a file atomically (a temporary file beside it, then a rename)."""
    raw = data.encode() if isinstance(data, str) else data
    try:
        atomic_write(path, raw)
    except OSError as e:
        raise CliError(f"cannot write '{path}': {e.strerror or e}") from None


def emit(text: str, output: Path | None) -> None:
    """``text`` to ``output`` (atomically) or, without one, to stdout unchanged."""
    if output is None:
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        write_output(output, text)
