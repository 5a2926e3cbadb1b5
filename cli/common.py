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
3      a solver, robot or render tool failed, the task failed, or an internal error
=====  ==========================================================================

Arguments every command shares are checked here, the same way for all of them:
:func:`parse_seeds`/:func:`check_seed`, :func:`check_time_limit`, :func:`check_planner`,
:func:`check_world` (usage errors, exit 2), and the one rule for paths
(:func:`check_output_file`, :func:`check_output_dir`; exit 1): an output that exists must be
of the kind the command writes - a regular file, replaced atomically, or a directory whose
files are replaced - and a FIFO, a device, a socket or the wrong kind is refused before any
work is done; input files are read through :func:`gocmpc.spec.loader.read_text`, which refuses
the same.
"""

from __future__ import annotations

import functools
import math
import stat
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
from gocmpc.spec.library import library_source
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
        # a finding about a library action's relation (std's pick_place) is shown at the
        # plan step; one with no step to show points into the library, whose line drawn
        # from the spec file was whatever line of the spec had that number
        at, message = f.shown()
        here = source if at is None or at.file == str(path) else library_source(at.file)
        text = Text(Diagnostic(message, at).render(here))
        if warning:
            text = Text(text.plain.replace(": error: ", ": warning: ", 1))
        text.highlight_regex(r"(?m)(?<=: )(error|warning):", "bold red" if not warning
                             else "bold yellow")
        text.highlight_regex(r"(?m)^ +\^+$", "bold green")
        err_console.print(text, soft_wrap=True)


# ---------------------------------------------------------------------- output
def write_output(path: Path, data: str | bytes) -> None:
    """Write a file atomically (a temporary file beside it, then a rename); the path obeys
    :func:`check_output_file`."""
    raw = data.encode() if isinstance(data, str) else data
    check_output_file(path)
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


# ---------------------------------------------------------------------- shared arguments
#: seeds are numpy seeds of a scene; the range keeps them portable (uint32)
SEED_MAX = 2**32 - 1
#: seeds one command may run (a typo like 0-99999999999 would otherwise build a huge list)
MAX_SEEDS = 100_000
PLANNERS = ("goc", "sequence")


def check_seed(seed: int, option: str = "--seed") -> int:
    """``seed`` if it is in 0..SEED_MAX, else a usage error."""
    if not 0 <= seed <= SEED_MAX:
        raise CliError(f"{option} {seed} is out of range", hint=f"a seed is 0..{SEED_MAX}",
                       code=ExitCode.USAGE)
    return seed


def parse_seeds(text: str, option: str = "--seeds") -> list[int]:
    """``0-9``, ``0,3,5`` or ``0-4,7`` -> seeds; every malformed, reversed, out-of-range or
    oversized list is a usage error (never an empty run)."""
    hint = f"e.g. 0-9 or 0,3,5; seeds are 0..{SEED_MAX}, at most {MAX_SEEDS:,} of them"
    out: list[int] = []
    for part in text.split(","):
        lo, dash, hi = (x.strip() for x in part.partition("-"))
        if not lo.isdigit() or (dash and not hi.isdigit()) or len(lo) > 30 or len(hi) > 30:
            raise CliError(f"bad seed list '{text}'", hint=hint, code=ExitCode.USAGE)
        a, b = int(lo), int(hi) if dash else int(lo)
        if b < a:
            raise CliError(f"seed range '{part.strip()}' is reversed", hint=hint,
                           code=ExitCode.USAGE)
        check_seed(b, option)
        if len(out) + (b - a + 1) > MAX_SEEDS:
            raise CliError(f"{option} '{text}' has more than {MAX_SEEDS:,} seeds", hint=hint,
                           code=ExitCode.USAGE)
        out.extend(range(a, b + 1))
    return out


def check_time_limit(value: float | None, option: str = "--time-limit") -> float | None:
    """None (the spec's) or a finite number of seconds > 0, else a usage error."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise CliError(f"{option} must be a positive number of seconds, got {value}",
                       code=ExitCode.USAGE)
    return value


def check_planner(name: str | None, option: str = "--planner") -> str | None:
    if name is not None and name not in PLANNERS:
        raise CliError(f"unknown planner '{name}'", hint="planners: " + ", ".join(PLANNERS),
                       code=ExitCode.USAGE)
    return name


def check_world(name: str, worlds: tuple[str, ...], option: str = "--world") -> str:
    if name not in worlds:
        raise CliError(f"unknown world '{name}'", hint="worlds: " + ", ".join(worlds),
                       code=ExitCode.USAGE)
    return name


def _kind(mode: int) -> str | None:
    """What a non-regular, non-directory file is, for messages."""
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None


def check_output_file(path: Path | None) -> Path | None:
    """An output file path, checked before any work: it may not exist (it is created) or be
    a regular file (it is replaced atomically); a directory, FIFO, device or socket, or a
    missing parent directory, is an error (exit 1)."""
    if path is None:
        return None
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise CliError(f"cannot write '{path}': directory '{parent}' does not exist") \
                from None
        return path
    except OSError as e:
        raise CliError(f"cannot write '{path}': {e.strerror or e}") from None
    if stat.S_ISREG(mode):
        return path
    what = "a directory" if stat.S_ISDIR(mode) else (_kind(mode) or "not a regular file")
    raise CliError(f"cannot write '{path}': it is {what}",
                   hint="outputs are regular files, replaced atomically when they exist")


def check_output_dir(path: Path) -> Path:
    """An output directory: created if missing, reused (its files replaced) if it is one; a
    file, FIFO or device in its place is an error (exit 1)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return path
    except OSError as e:
        raise CliError(f"cannot use '{path}' as a directory: {e.strerror or e}") from None
    if not stat.S_ISDIR(mode):
        what = "a file" if stat.S_ISREG(mode) else (_kind(mode) or "not a directory")
        raise CliError(f"cannot use '{path}' as the run directory: it is {what}",
                       hint="--out names a directory; give a new or an existing directory")
    return path
